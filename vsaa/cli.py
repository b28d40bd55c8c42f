"""The ``vsaa`` command line: one entry point, one subcommand per task.

Each subcommand lives in its own module, which exposes ``register(subparsers, parents)``: it adds its
parser with ``parents=parents`` (the shared options below) and sets ``func`` to a callable taking the
parsed ``argparse.Namespace`` and returning an exit code.

Shared options, identical in every subcommand: ``--seed``, ``--out``, ``-v/--verbose``, ``-q/--quiet``.
"""

from __future__ import annotations

import signal
import sys


def _interrupted_while_starting(signum, frame):  # Ctrl-C before main() runs: one line, no traceback
    sys.stderr.write("vsaa: interrupted while starting; nothing was done\n")
    sys.stderr.flush()
    import os
    os._exit(130)


if __name__ == "__main__":  # only the command line (an importer keeps its own SIGINT handling)
    signal.signal(signal.SIGINT, _interrupted_while_starting)

import argparse
import importlib
import logging

# Modules that provide subcommands, in the order ``vsaa --help`` lists them.
SUBCOMMAND_MODULES = [
    "vsaa.commands",
    "vsaa.demo",
    "vsaa.export.cli",
    "render.cli",
    "evaluation.cli",
    "labeltool.cli",
]

log = logging.getLogger("vsaa")


class UsageError(Exception):
    """A bad argument or input file: printed as one line, exit code 2."""


def common_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("shared options")
    g.add_argument("--seed", type=int, default=None,
                   help="random seed (default: the scenario's seed, or 0)")
    g.add_argument("--out", default=None, help="output file or folder (each subcommand says which)")
    g.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    g.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vsaa", description="Visual sense-and-avoid workbench: scenarios, Blender renders, evaluation.")
    from . import __version__
    parser.add_argument("--version", action="version", version=f"vsaa {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    parents = [common_parser()]
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # part not installed in this checkout
                continue
            raise
        module.register(sub, parents)
    return parser


def _setup_logging(args) -> None:
    level = logging.WARNING if getattr(args, "quiet", False) else (
        logging.INFO if getattr(args, "verbose", 0) <= 1 else logging.DEBUG)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def _one_line(exc: BaseException) -> str:
    """An error message on one line (a multi-line one is joined: one error, one line)."""
    return " ".join(str(exc).split("\n")).strip() or type(exc).__name__


def main(argv=None) -> int:
    try:
        parser = build_parser()  # imports every subcommand: seconds, and Ctrl-C may come meanwhile
    except KeyboardInterrupt:
        print("vsaa: interrupted while starting; nothing was done", file=sys.stderr)
        return 130
    if signal.getsignal(signal.SIGINT) is _interrupted_while_starting:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # from here on: KeyboardInterrupt, handled
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    _setup_logging(args)
    try:
        return int(args.func(args) or 0)
    except (UsageError, ValueError, FileNotFoundError) as exc:
        print(f"vsaa {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # unwritable --out, a folder where a file belongs, ...: name the path, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"vsaa {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vsaa {args.command}: interrupted; finished work is kept, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
