"""The ``warpskin`` command line.

Each subcommand lives in its own module of this package and defines ``register(subparsers)``,
which adds its parser and sets ``func(args) -> int``; modules are discovered automatically and
listed in the order of their ``ORDER`` constant. Errors a user can cause (bad files, bad
options) are :class:`~warpskin.errors.WarpskinError`: they print one line and exit with 2.
Anything else is a bug: one line ``warpskin: internal error: <type>: <message>`` and exit 1;
``warpskin --debug COMMAND ...`` prints the traceback instead. Ctrl-C exits 130, SIGTERM 143.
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
    parser.add_argument("--debug", action="store_true",
                        help="print the traceback of an internal error (a bug) instead of one line")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules = []
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            modules.append(importlib.import_module(f"{__name__}.{info.name}"))
    for module in sorted(modules, key=lambda m: (getattr(m, "ORDER", 100), m.__name__)):
        module.register(subparsers)
    return parser


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """``<type>: <message>`` of ``exc`` on one line, at most ``limit`` characters."""
    try:
        message = " ".join(str(exc).split())
    except Exception:  # noqa: BLE001 - a message that cannot even be printed
        message = ""
    text = f"{type(exc).__name__}: {message}" if message else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = show_warning
    import warp as wp

    # stdout carries only the command's own output: no Warp banner or module-load lines.
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    init_warp_quietly()
    from ..atomic import Terminated, raise_on_interrupts

    previous = raise_on_interrupts()  # kill cleans up like Ctrl-C: no temporary files left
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
    except Exception as exc:  # noqa: BLE001 - the net: a bug is one line, never a traceback
        if args.debug:
            import traceback

            traceback.print_exc()
        else:
            print(f"warpskin: internal error: {_one_line(exc)} (a bug; rerun as "
                  "'warpskin --debug ...' for the traceback)", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        import signal

        for signum, handler in previous.items():
            signal.signal(signum, handler)


if __name__ == "__main__":
    sys.exit(main())
