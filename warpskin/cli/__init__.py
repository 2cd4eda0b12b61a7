"""The ``warpskin`` command line.

Each subcommand lives in its own module of this package and defines ``register(subparsers)``,
which adds its parser and sets ``func(args) -> int``; modules are discovered automatically and
listed in the order of their ``ORDER`` constant. Errors a user can cause (bad files, bad
options) are :class:`~warpskin.errors.WarpskinError`: they print one line and exit with 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings

from ..devices import init_warp_quietly
from ..errors import WarpskinError
from ..report import show_warning

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="warpskin",
        description="Deform and animate triangle meshes with Warp; export time-sampled USD.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules = []
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            modules.append(importlib.import_module(f"{__name__}.{info.name}"))
    for module in sorted(modules, key=lambda m: (getattr(m, "ORDER", 100), m.__name__)):
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = show_warning
    import warp as wp

    # stdout carries only the command's own output: no Warp banner or module-load lines.
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    init_warp_quietly()
    from ..atomic import Terminated, raise_on_sigterm

    previous = raise_on_sigterm()  # kill cleans up like Ctrl-C: no temporary files left
    try:
        return int(args.func(args) or EXIT_OK)
    except WarpskinError as exc:
        print(f"warpskin: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Terminated:
        print("warpskin: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("warpskin: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
