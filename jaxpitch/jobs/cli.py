"""What the command-line jobs share: one-line errors and warnings, one exit status.

Every command (``sweep_balls``, ``import_capture``, ``robustness``) reports a bad argument
or a bad input file in ONE stderr line ``<name>: error: ...`` with exit status
:data:`EXIT_BAD_INPUT`, and every warning in one line ``<name>: warning: ...``.
"""

from __future__ import annotations

import argparse
import sys
import warnings

#: Exit status of bad arguments and bad input files, for every command.
EXIT_BAD_INPUT = 2
#: What counts as bad input (CaptureError is a ValueError; ImportError: an optional extra is missing).
BAD_INPUT = (ValueError, ImportError, OSError, KeyError)


def _name(prog: str) -> str:
    """``python -m experiments.sweep_balls`` -> ``sweep_balls``."""
    return prog.rsplit(".", 1)[-1]


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line, no usage dump."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{_name(self.prog)}: error: {message} (see --help)\n")


def one_line_warnings(name: str) -> None:
    """Print warnings as '<name>: warning: message' lines on stderr."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{name}: warning: {' '.join(str(message).split())}", file=sys.stderr)
    warnings.showwarning = show


def run_guarded(name: str, run, args) -> int:
    """``run(args)`` with one-line warnings; bad input becomes one error line and EXIT_BAD_INPUT."""
    one_line_warnings(name)
    try:
        return run(args)
    except BAD_INPUT as e:
        print(f"{name}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
