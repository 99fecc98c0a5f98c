"""The ``msm`` command line.

Each sub-command lives in its own module ``msm.cli.<name>`` with two
functions: ``add_parser(subparsers)`` (argparse only, no heavy imports) and
``run(args) -> int``.  ``msm --help`` therefore imports no numba, rerun or
cv2 and compiles nothing.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ["demo", "drop", "fit", "capture", "replay", "study", "sweep"]


class UserError(Exception):
    """An error the user can fix; printed without a traceback."""


def _modules():
    for name in COMMANDS:
        try:
            yield name, importlib.import_module(f"msm.cli.{name}")
        except ModuleNotFoundError as exc:  # a command not built yet
            if exc.name != f"msm.cli.{name}":
                raise


def build_parser() -> argparse.ArgumentParser:
    from msm import __version__

    parser = argparse.ArgumentParser(
        prog="msm",
        description="Fruit shape capture, multi-sphere fitting and DEM drop simulation.")
    parser.add_argument("--version", action="version", version=f"msm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in _modules():
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except (UserError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"msm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and closed
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"msm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
