"""``warpskin scenes``: list the bundled scenes, one line each."""

from __future__ import annotations

import argparse

ORDER = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("scenes", help="list the bundled scenes")
    parser.add_argument("--paths", action="store_true", help="also print each scene's file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..scenes import SCENES_DIR, list_scenes

    scenes = list_scenes()
    if not scenes:
        print(f"no scenes found in {SCENES_DIR}")
        return 1
    width = max(len(info.name) for info in scenes)
    for info in scenes:
        line = f"{info.name:<{width}}  {info.summary}"
        if args.paths:
            line += f"  ({info.path})"
        print(line)
    return 0
