"""The ``benchcal`` command line (typer): parses arguments, calls the library, prints or writes results.

This module imports nothing heavy, so that the console script can set the process up
(:func:`pipeline.process.apply_process_defaults`) before numpy is loaded; the application itself is
:mod:`pipeline.cli.app`, its commands one group to a module beside it.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Run the command line on ``argv`` (default: ``sys.argv[1:]``) in this process; returns the exit code."""
    from pipeline.cli.app import main as run_app

    return run_app(argv)


def run() -> None:
    """The ``benchcal`` console script: the process defaults, then :func:`main`, exiting with its code."""
    from pipeline.process import apply_process_defaults

    apply_process_defaults()
    sys.exit(main())
