"""Benchmarks (not tests): ``python -m bench NAME`` prints a markdown table of measurements.

Modules: ``astar`` (the compiled search beside a heapq baseline), and ``plan``, ``simulate``,
``service`` where present. ``python -m bench all`` runs every one of them.
"""
