"""The ``postgrasp`` command: a thin layer over the library.

Every command parses its arguments, checks every output path (:class:`~postgrasp.cliutil.Outputs`),
calls the library, prints, and returns an exit code (:data:`EXIT_CODES`).  Any
:class:`~postgrasp.errors.PostgraspError`, any bad argument and any missing extra becomes one line on
stderr and exit code 2; output files are written only once everything they hold has been computed, all
of one command's at once.  The deliberate exceptions are written as they go: an MCAP log (``--log``),
so that a crash or a kill leaves a log readable up to the last completed step, and the trial store
(``DIR/trials.jsonl``), so that an interrupted study resumes.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .cliutil import missing_extra
from .errors import extra_message
from .errors import ConfigError, InputError, PostgraspError

#: The exit codes of every command (``postgrasp --help`` and the README show this table).
EXIT_CODES = """exit codes (every command):
  0    done: the command ran and, where it has one, reached its goal
  1    ran, but did not reach the goal: simulate or run stopped without reaching the
       threshold (step limit, plant failure); reproduce: a trial missed the threshold;
       track: no frame gave a pose
  2    bad input, nothing run or written: a bad argument, config value or output path,
       a missing file, a serial port in use by another process, or a missing extra
       (the line names the pip install)
  3    run: a safety stop (watchdog, servo error, deadline, the log could not be
       written); hand check: a problem found
  129  hangup (SIGHUP); 130 interrupted (Ctrl-C, SIGINT); 131 quit (SIGQUIT, Ctrl-\\);
       143 terminated (SIGTERM): run stops cleanly on each (stop record, torque policy)
  141  standard output closed (e.g. piped into head): the command stopped there; a
       file it had yet to write (e.g. --out) is not written
"""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="postgrasp",
        description="Post-grasp pose adjustment for tendon-driven underactuated hands: "
        "finite-action-set receding-horizon planning of motor references.",
        epilog="examples:\n  postgrasp reproduce\n  postgrasp simulate --preset paper-2d --target 15 -8\n"
        "  postgrasp config show paper-2d\n\n" + EXIT_CODES + "\nRun 'postgrasp COMMAND --help' for a command's options.",
        formatter_class=_Formatter,
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"postgrasp {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    # Every command lives in postgrasp.commands.<name>, whose ``register(sub, parser_class,
    # formatter_class)`` adds its subparser and sets ``func``; back-ends are imported lazily.
    import importlib

    for mod in COMMAND_MODULES:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name == mod:
                continue
            raise
        module.register(sub, _Parser, _Formatter)
    _add_exit_codes(sub)
    return p


def _add_exit_codes(sub) -> None:
    """Every command's --help ends with the exit-code table."""
    for parser in set(sub.choices.values()):
        parser.epilog = (parser.epilog or "").rstrip("\n") + "\n\n" + EXIT_CODES
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                _add_exit_codes(action)


#: The modules that add the commands, in the order ``postgrasp --help`` lists them (see ``build_parser``).
COMMAND_MODULES = (
    "postgrasp.commands.reproduce",
    "postgrasp.commands.simulate",
    "postgrasp.commands.config",
    "postgrasp.commands.study",
    "postgrasp.commands.model",
    "postgrasp.commands.calibrate",
    "postgrasp.commands.render",
    "postgrasp.commands.reach",
    "postgrasp.commands.hardware",
    "postgrasp.commands.vision",
    "postgrasp.commands.twin",
)




#: Library call parameters that commands pass on from a flag: an InputError naming one is
#: reported with the flag (library errors never name flags).
FLAGS = {"store": "--out", "executor": "--executor", "workers": "--workers", "log": "--log", "csv": "--csv"}
#: Phrases of library messages that refer to a call parameter, and the flag to say instead.
PHRASES = {"another folder, or fresh=True": "another --out, or --fresh", "the target argument": "--target",
           "another log, or fresh=True": "another --log, or --fresh"}


def as_flags(exc: PostgraspError) -> str:
    """The one-line message of ``exc``, with call parameters named by their flags."""
    text = str(exc)
    if isinstance(exc, InputError) and exc.field in FLAGS:
        text = str(ConfigError(FLAGS[exc.field], exc.value, exc.reason))
    for phrase, flag in PHRASES.items():
        text = text.replace(phrase, flag)
    return text


#: The attribute that holds each command's action (``config check``, ``log plot``, ...).
ACTIONS = ("action", "model_action", "log_action", "hand_action", "camera_action", "study")


def command_name(args) -> str:
    """``postgrasp config check``: the command and its action, as the error lines name them."""
    words = [args.command] + [str(getattr(args, a)) for a in ACTIONS if getattr(args, a, None)]
    return "postgrasp " + " ".join(words)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    args.argv = argv
    func = args.func
    try:
        code = func(args)
        sys.stdout.flush()  # a closed pipe is reported here, not by Python at exit
        return code
    except PostgraspError as exc:
        print(f"{command_name(args)}: error: {as_flags(exc)}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        extra = missing_extra(exc)
        if extra is None:
            raise
        print(f"{command_name(args)}: error: {extra_message(extra)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{command_name(args)}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error when Python flushes at exit
        print(f"{command_name(args)}: stopped: its standard output was closed; write the output to a file",
              file=sys.stderr)
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
