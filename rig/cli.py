"""The operator console: ``rig COMMAND ...``.

Each command lives in its own module under ``rig/commands/`` and exposes ``register(subparsers)``,
which adds its sub-parser and sets ``func`` (called with the parsed arguments, returning an exit
code). Commands are found by listing that package, so adding a command touches no other file.

Errors meant for a person (:class:`geometry.errors.LeafweaveError`) become one message on stderr
and the error's exit code; see the README for the table of exit codes.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import sys

from geometry.errors import LeafweaveError

from . import commands as _commands_pkg


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every command of ``rig/commands/`` registered."""
    parser = argparse.ArgumentParser(
        prog="rig",
        description="Leafweave station console: scan, mesh, foliate, lay out and cut woven strips.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(_commands_pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{_commands_pkg.__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the console; return (and, as a script, exit with) the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    _ignore_cut_signals()
    try:
        code = args.func(args)
    except LeafweaveError as exc:
        print(f"rig {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"rig {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0 if code is None else int(code)


def _ignore_cut_signals() -> None:
    """A pause or resume signal (``rig.aborting``: SIGUSR1, SIGUSR2) for a job that is not
    streaming yet must not end the process, as their default action would: ignored until the cut
    installs its handlers."""
    import signal

    from rig.cutting_job import PAUSE_SIGNAL, RESUME_SIGNAL

    for signum in (PAUSE_SIGNAL, RESUME_SIGNAL):
        signal.signal(signum, signal.SIG_IGN)


def run() -> None:
    """The ``rig`` console script: :func:`main`, then exit with its code.

    An interrupted run (exit 130) leaves at once after flushing its output: the job's records are
    committed by then, and Open3D's static destructors, if Open3D was being imported when the
    signal came, would otherwise replace the exit code with 1 on their way out.
    """
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
