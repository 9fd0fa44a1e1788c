"""The ``hoitrack`` command line: typer parses, one library call does the work, the CLI prints.

Exit codes and error handling are :mod:`hoitrack_cli.cli.common`'s (0 success, 1 a run that
failed while working, 2 bad input found before work, 130 interrupted).

Each command is a function wrapped in :func:`hoitrack_cli.cli.common.command`, in the module
of its group (:mod:`.track`: inspect, track; :mod:`.synth`: synth, contact-sheet, learn-motion;
:mod:`.evaluate`: evaluate, render, report; :mod:`.batch`; :mod:`.calib`; :mod:`.masks`); this
module makes the typer app, registers them and is the entry point.
"""

from __future__ import annotations

import logging
import signal
import sys
from typing import NoReturn, Optional


def _interrupted_at_start_up() -> NoReturn:
    """Ctrl-C while the modules below import (a second or two): exit 130 without a traceback."""
    sys.stderr.write("interrupted\n")
    raise SystemExit(130)


from ..core.threads import apply_thread_policy

# Before any module below imports numba: its OpenMP workers must not spin (core/threads.py);
# batch's spawned workers inherit the variables. A user's own setting is kept.
apply_thread_policy()

try:
    import typer

    from .. import __version__
    from .common import EXIT_INTERRUPTED, EXIT_OK, interrupted_text, terminate_as_interrupt
except KeyboardInterrupt:
    _interrupted_at_start_up()

app = typer.Typer(
    name="hoitrack",
    help="Track a person interacting with a held stick in calibrated multi-camera captures.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"hoitrack {__version__}")
        raise typer.Exit(EXIT_OK)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More log messages on stderr (-vv: debug)."),
) -> None:
    """Track a person interacting with a held stick in calibrated multi-camera captures."""
    level = {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)


# Commands live in one module per group; registered here in the order --help lists them.
try:  # Ctrl-C during these imports: see _interrupted_at_start_up
    from .batch import batch_command  # noqa: E402
    from .calib import calib_app  # noqa: E402
    from .evaluate import evaluate_command, render_command, report_command  # noqa: E402
    from .export import export_command  # noqa: E402
    from .masks import masks_command  # noqa: E402
    from .synth import contact_sheet_command, learn_motion_command, synth_command  # noqa: E402
    from .track import inspect_command, track_command  # noqa: E402
except KeyboardInterrupt:
    _interrupted_at_start_up()

app.command("inspect")(inspect_command)
app.command("track")(track_command)
app.command("synth")(synth_command)
app.command("contact-sheet")(contact_sheet_command)
app.command("learn-motion")(learn_motion_command)
app.command("evaluate")(evaluate_command)
app.command("render")(render_command)
app.command("report")(report_command)
app.command("export")(export_command)
app.command("batch")(batch_command)
app.add_typer(calib_app, name="calib")
app.command("masks")(masks_command)


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def main(argv: Optional[list[str]] = None) -> None:
    """The console entry point ``hoitrack`` (and ``python -m hoitrack_cli``).

    SIGTERM (a scheduler's or a service manager's stop) is handled as Ctrl-C for the whole
    command: a run stops after its current frame, its file stays valid, and the exit code is 130.
    """
    previous = terminate_as_interrupt()
    try:
        app(args=argv, prog_name="hoitrack")
    except KeyboardInterrupt as exc:
        typer.echo(interrupted_text(exc), err=True)
        sys.exit(EXIT_INTERRUPTED)
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
