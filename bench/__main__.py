"""``python -m bench NAME [args]`` runs ``bench.NAME.main(args)``; ``python -m bench all``
runs every benchmark in :data:`ALL` that exists, each with no arguments."""

from __future__ import annotations

import importlib
import importlib.util
import sys

ALL = ("astar", "plan", "quality", "scale", "footprint", "zones", "simulate", "service")


def _run(name: str, argv: list[str]) -> int:
    module = importlib.import_module(f"bench.{name}")
    return int(module.main(argv))


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: python -m bench {{{','.join(ALL)},all}} [args]")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name != "all":
        if name == "baseline" or importlib.util.find_spec(f"bench.{name}") is None:
            print(f"bench: no benchmark named {name!r} (have: {', '.join(ALL)})",
                  file=sys.stderr)
            return 2
        return _run(name, rest)
    if rest:
        print("bench: 'all' runs each benchmark with its defaults and takes no arguments",
              file=sys.stderr)
        return 2
    status = 0
    for bench_name in ALL:
        if importlib.util.find_spec(f"bench.{bench_name}") is None:
            print(f"\n<!-- bench.{bench_name} does not exist yet: skipped -->")
            continue
        print(f"\n## {bench_name}\n", flush=True)
        status = max(status, _run(bench_name, []))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
