"""The ``vservo`` console script: one subcommand per module ``servo/app/cmd_<name>.py``.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` (exit code). Bad user input raises ``UserError`` (or ``ValueError`` from
the library's validation), which is printed as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from ._cliutil import EXIT_BAD_INPUT, UserError, setup_logging

COMMANDS = [
    "scenes",
    "snapshot",
    "features",
    "sim",
    "profile",
    "track",
    "teach",
    "demo",
    "replay",
    "sweep",
    "calibrate",
    "live",
    "target",
]


def _load(name: str):
    return importlib.import_module(f".cmd_{name}", __package__)


def build_parser(only: str | None | bool = True) -> tuple[argparse.ArgumentParser, dict]:
    """The parser and the command modules.

    ``only``: ``True`` (default) adds every command's arguments; a command name adds that
    command's only, and ``None`` none (the other subcommands are listed with their help line):
    ``add_arguments`` may import what its choices need (a registry, a library), which a start
    of ``vservo --help`` or of another command should not pay for.
    """
    parser = argparse.ArgumentParser(
        prog="vservo",
        description="Visual servoing for wheeled mobile robots: teach by showing, approach, servo.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name in COMMANDS:
        mod = _load(name)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        if only is True or only == name:
            mod.add_arguments(p)
        modules[name] = mod
    return parser, modules


def _command_in(argv) -> str | None:
    """The subcommand named in ``argv`` (the first word that is one), or None."""
    for word in sys.argv[1:] if argv is None else argv:
        if word in COMMANDS:
            return word
        if not word.startswith("-"):
            return None
    return None


def main(argv=None) -> int:
    parser, modules = build_parser(only=_command_in(argv))
    args = parser.parse_args(argv)
    setup_logging(getattr(args, "verbose", False))
    if not args.command:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return int(modules[args.command].run(args) or 0)
    except UserError as exc:
        print(f"vservo {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as exc:  # library validation: names the input, what was expected and got
        logging.getLogger("vservo").debug("bad input", exc_info=True)
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"vservo {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"vservo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
