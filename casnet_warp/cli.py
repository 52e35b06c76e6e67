"""The ``casnet-warp`` command line. Each subcommand lives in ``casnet_warp/commands/<name>.py``
and exposes ``add_parser(subparsers)``, which registers its parser with ``func=handler``.

Building the parser imports every command module, so those modules import the library (torch,
Warp, MuJoCo, the studies, the report) inside their handlers: ``casnet-warp --help`` and a
mistyped option answer at once."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from casnet_warp import __version__

# Subcommand modules, in the order `casnet-warp --help` lists them.
COMMANDS = ["quickstart", "train", "eval", "report", "robots", "identify", "experiment",
            "export", "render"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="casnet-warp",
        description="Train one policy for a whole robot family and transfer it zero-shot.",
    )
    parser.add_argument("--version", action="version", version=f"casnet-warp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"casnet_warp.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # argparse ends a nargs="*" positional at the first option, so ``eval RUN --episodes 1
        # ROBOT`` leaves ROBOT over; a subcommand that takes such a list names it here.
        dest = getattr(args, "trailing_positionals", None)
        if dest:
            setattr(args, dest, [*getattr(args, dest), *(x for x in extra if x[:1] != "-")])
            extra = [x for x in extra if x[:1] == "-"]
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from casnet_warp.safeio import keep_mujoco_log_out

    keep_mujoco_log_out()  # no MUJOCO_LOG.TXT in the user's current directory
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into `head` and the like
        # Point stdout at /dev/null so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, FileNotFoundError, KeyError) as exc:  # user errors: no traceback
        # KeyError's str() adds quotes around its message; show the message itself.
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"casnet-warp {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except OSError as exc:  # a folder that cannot be written: read-only, full, a file in the way
        where = f": {exc.filename}" if exc.filename else ""
        print(f"casnet-warp {args.command}: error: cannot write or read{where}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
