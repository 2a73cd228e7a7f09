"""Benchmarks (not tests): ``python -m bench NAME`` prints a markdown table of measurements.

Modules: ``astar`` (the compiled search beside a heapq baseline), ``scale`` (plans through
10 to 1000 key points: time and peak memory), and ``plan``, ``simulate``, ``service`` where
present. ``python -m bench all`` runs every one of them.
"""
