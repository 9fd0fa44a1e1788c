"""The ``hoitrack`` command line: typer parses, one library call does the work, the CLI prints.

Exit codes (DESIGN.md): 0 success, 1 a run that failed while working, 2 bad input found before
work (config, capture, calibration: :class:`~hoitrack_cli.errors.InputError`), 130 interrupted.
Library errors become exit codes here and only here, as one ``error: ...`` message on stderr.

Commands are added one function each, below the "Commands" line, wrapped in :func:`_command`.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
from pathlib import Path
from typing import Any, Callable, Optional

import typer

from . import __version__
from .capture import inspect_capture
from .errors import HoitrackError, InputError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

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


def _command(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn library errors and Ctrl-C into the documented exit codes, without a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except HoitrackError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT if isinstance(exc, InputError) else EXIT_FAILED) from None
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper


# --------------------------------------------------------------------------------------------
# Commands (track, evaluate, synth, ... are added here, one function each)
# --------------------------------------------------------------------------------------------


@app.command("inspect")
@_command
def inspect_command(
    capture: Path = typer.Argument(..., help="The capture folder.", show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    deep: bool = typer.Option(False, "--deep", help="Decode every image instead of reading PNG headers."),
) -> None:
    """Summarise a capture folder and list every problem; exit 2 if there is any."""
    report = inspect_capture(capture, deep=deep)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        typer.echo(format_capture_report(report))
    if not report["ok"]:
        raise typer.Exit(EXIT_BAD_INPUT)


# --------------------------------------------------------------------------------------------
# Text formatting
# --------------------------------------------------------------------------------------------


def format_capture_report(report: dict) -> str:
    """The text form of :func:`hoitrack_cli.capture.inspect_capture`'s report."""
    root = Path(report["capture"])
    lines = [f"capture: {root}"]
    if report["views"]:
        frames = report["frame_count"]
        lines.append(f"frames: {frames if frames is not None else 'views disagree'}")
        lines += _format_meta(report)
        lines += _format_views(report["views"])
    problems = report["problems"]
    if problems:
        lines.append(f"problems ({len(problems)}):")
        lines += [f"  {_relative(Path(p['path']), root)}: {p['message']}" for p in problems]
    else:
        lines.append("problems: none")
    return "\n".join(lines)


def _format_meta(report: dict) -> list[str]:
    obj = report["object"]
    fps = report["fps"]
    subject = report["subject"]
    return [
        f"fps: {fps:g}" if fps is not None else "fps: not given (no capture.yaml fps)",
        f"object: {obj['type']}, length {obj['length_mm']:g} mm, radius {obj['radius_mm']:g} mm"
        if obj
        else "object: not described (no capture.yaml object)",
        f"subject: {_format_subject(subject)}" if subject else "subject: default dimensions",
        f"groundtruth: {'yes' if report['groundtruth'] else 'no'}",
    ]


def _format_subject(subject: dict) -> str:
    return ", ".join(f"{k} {v:g}" if isinstance(v, (int, float)) else f"{k} {v}" for k, v in subject.items())


def _format_views(views: list[dict]) -> list[str]:
    rows = [("view", "frames", "size", "centre (mm, world)", "direction", "object masks")]
    for v in views:
        rows.append(
            (
                v["name"],
                "-" if v["frames"] is None else str(v["frames"]),
                "-" if v["size"] is None else f"{v['size'][0]}x{v['size'][1]}",
                _format_vector(v["center_mm"], 1),
                _format_vector(v["direction"], 3),
                "yes" if v["object_masks"] else "no",
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return ["views:"] + ["  " + "  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]


def _format_vector(values: list[float] | None, decimals: int) -> str:
    if values is None:
        return "- (not in calibration)"
    # round first and add 0.0 so that -1e-13 prints as 0.0, not -0.0
    return "(" + ", ".join(f"{round(v, decimals) + 0.0:.{decimals}f}" for v in values) + ")"


def _relative(path: Path, root: Path) -> str:
    if path == root:
        return str(path)
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def main(argv: Optional[list[str]] = None) -> None:
    """The console entry point ``hoitrack`` (and ``python -m hoitrack_cli``)."""
    try:
        app(args=argv, prog_name="hoitrack")
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(EXIT_INTERRUPTED)
