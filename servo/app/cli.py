"""The ``vservo`` console script: one subcommand per module ``servo/app/cmd_<name>.py``.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` (exit code). The exit codes are those of ``shared/CLI.md``:

- 0 success, 1 the task ran but failed (the command returns it);
- 2 bad input of any kind: an argparse error, a ``UserError``, a ``ValueError`` from the
  library's validation, an ``OSError`` on a path the user gave;
- 3 an internal error (anything else);
- 130 / 143 interrupted by SIGINT / SIGTERM.

An error is one line on standard error naming the input (``--debug`` adds the traceback); with
``--json`` it is also one object on standard output: ``{"error": {"code", "message", "input"}}``.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import re
import signal
import sys
import traceback

from ._cliutil import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    UserError,
    clean_message,
    input_of,
    setup_logging,
)
from ._signals import Interrupted, Interrupts, exit_code_of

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

#: errno values of an OSError that are the user's path at fault (exit 2), not ours
_PATH_ERRNOS = {
    errno.ENOENT,
    errno.EACCES,
    errno.EPERM,
    errno.EISDIR,
    errno.ENOTDIR,
    errno.EROFS,
    errno.EEXIST,
    errno.ENAMETOOLONG,
    errno.ELOOP,
}

#: a value that starts with "-" and is a number or a comma-separated list of numbers
#: ("-0.3,0.5,29", "-1", "-1e-3", "-inf"): taken as the option's value, not as an option
_NEGATIVE_VALUE = re.compile(r"^-(?:\d|\.\d|inf|nan)[\w.+\-]*(?:,[\w.+\-]*)*$", re.IGNORECASE)


class ArgumentError(Exception):
    """An argparse error (unknown option, missing or malformed value): exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse calls this and expects it not to return
        raise ArgumentError(message)


def _load(name: str):
    return importlib.import_module(f".cmd_{name}", __package__)


def build_parser(only: str | None | bool = True) -> tuple[argparse.ArgumentParser, dict]:
    """The parser and the command modules.

    ``only``: ``True`` (default) adds every command's arguments (all modules loaded); a command
    name adds that command's only and loads no other command module (the others are bare
    subparsers, so the name still parses); ``None`` loads every module for its help line and adds
    no arguments: ``add_arguments`` may import what its choices need (a registry, a library),
    which a start of ``vservo --help`` or of another command should not pay for. The modules
    dict holds the loaded modules.
    """
    parser = _Parser(
        prog="vservo",
        description="Visual servoing for wheeled mobile robots: teach by showing, approach, servo.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name in COMMANDS:
        if only is True or only is None or only == name:
            mod = _load(name)
            p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
            if only is True or only == name:
                mod.add_arguments(p)
            modules[name] = mod
        else:  # another command is named: this one's module (and what it imports) is not loaded
            p = sub.add_parser(name)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of an error")
    return parser, modules


def _command_in(argv) -> str | None:
    """The subcommand named in ``argv`` (the first word that is one), or None."""
    for word in argv:
        if word in COMMANDS:
            return word
        if not word.startswith("-"):
            return None
    return None


def _subparser(parser: argparse.ArgumentParser, command: str | None):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and command in action.choices:
            return action.choices[command]
    return None


def join_negative_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``["--start", "-0.3,0.5,29"]`` -> ``["--start=-0.3,0.5,29"]`` for options that take a value.

    argparse takes any token that starts with ``-`` and is not a plain negative number for an
    option, so a pose ``-0.3,0.5,29`` (the README's syntax) would be "expected one argument".
    """
    sub = _subparser(parser, _command_in(argv))
    takes_value: set[str] = set()
    for p in (parser, sub):
        if p is None:
            continue
        for action in p._actions:
            flag = isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction, argparse._StoreFalseAction))
            if action.option_strings and action.nargs is None and action.const is None and not flag:
                takes_value.update(action.option_strings)
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            out.extend(argv[i:])
            break
        if a in takes_value and i + 1 < len(argv) and _NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def classify(exc: BaseException) -> tuple[int, str, str | None]:
    """``(exit code, one-line message, input)`` of an exception that ended a command."""
    from vservo.control import InfeasibleProfile

    from ._cliutil import EXIT_FAILED

    if isinstance(exc, KeyboardInterrupt):
        signum = getattr(exc, "signum", 2)
        code = EXIT_SIGTERM if signum == 15 else EXIT_SIGINT
        return code, f"interrupted ({'SIGTERM' if code == EXIT_SIGTERM else 'SIGINT'})", None
    if isinstance(exc, ArgumentError):
        msg = clean_message(exc)
        return EXIT_BAD_INPUT, msg, input_of(msg)
    if isinstance(exc, InfeasibleProfile):  # the task ran and cannot be done: "did not succeed"
        return EXIT_FAILED, f"infeasible: {clean_message(exc)}", None
    if isinstance(exc, UserError):
        return EXIT_BAD_INPUT, clean_message(exc), exc.input
    if isinstance(exc, UnicodeDecodeError):  # a binary file read as text somewhere we did not check
        return EXIT_BAD_INPUT, f"expected a text file, got binary data ({clean_message(exc)})", None
    if isinstance(exc, ValueError):  # library validation: names the input, what was expected and got
        msg = clean_message(exc) or type(exc).__name__
        return EXIT_BAD_INPUT, msg, input_of(msg)
    if isinstance(exc, OSError) and exc.errno in _PATH_ERRNOS and exc.filename is not None:
        name = str(exc.filename)
        return EXIT_BAD_INPUT, f"{name}: {exc.strerror or exc}", name
    if isinstance(exc, MemoryError):
        return EXIT_INTERNAL, "internal error: out of memory (a limit we do not check yet)", None
    msg = clean_message(exc)
    return EXIT_INTERNAL, f"internal error: {type(exc).__name__}{': ' + msg if msg else ''}", None


def report_error(command: str | None, code: int, msg: str, inp: str | None, as_json: bool) -> None:
    """The error line on stderr; with ``as_json`` also one JSON object on stdout."""
    prog = f"vservo {command}" if command else "vservo"
    hint = ""
    if code == EXIT_INTERNAL:
        hint = " (run with --debug for the traceback)"
    elif code == EXIT_BAD_INPUT and msg.startswith(("argument ", "the following arguments", "unrecognized")):
        hint = f" (see '{prog} --help')"
    print(f"{prog}: error: {msg}{hint}" if code < 128 else f"{prog}: {msg}", file=sys.stderr)
    if as_json:
        sys.stdout.write(json.dumps({"error": {"code": code, "message": msg, "input": inp}}) + "\n")
        sys.stdout.flush()


def main(argv=None) -> int:
    argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    command = _command_in(argv)
    parser, modules = build_parser(only=command)
    argv = join_negative_values(parser, argv)
    as_json = "--json" in argv
    debug = "--debug" in argv
    try:
        args = parser.parse_args(argv)
    except ArgumentError as exc:
        code, msg, inp = classify(exc)
        report_error(command, code, msg, inp, as_json)
        return code
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_INPUT
    setup_logging(getattr(args, "verbose", False))
    if not args.command:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    as_json = bool(getattr(args, "json", False))
    guard = Interrupts()
    try:
        with guard:
            rc = int(modules[args.command].run(args) or 0)
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 - every way out gets its exit code and one line
        if isinstance(exc, KeyboardInterrupt) and guard.signum is not None:
            exc = Interrupted(guard.signum)  # the signal that came first names the exit code
        code, msg, inp = classify(exc)
        if debug or getattr(args, "debug", False):
            traceback.print_exc(file=sys.stderr)
        report_error(args.command, code, msg, inp, as_json)
        return code
    if guard.signum is not None:  # the command finished its cleanup after a signal: interrupted
        if rc != exit_code_of(guard.signum):
            print(f"vservo {args.command}: interrupted ({signal.Signals(guard.signum).name})", file=sys.stderr)
        return exit_code_of(guard.signum)
    return rc


if __name__ == "__main__":
    sys.exit(main())
