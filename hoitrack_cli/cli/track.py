"""``hoitrack inspect`` and ``hoitrack track``: a capture's report, and a run over a capture.

Registered by :mod:`hoitrack_cli.cli.app`; the work is :func:`hoitrack_cli.io.capture.inspect_capture`
and :func:`hoitrack_cli.pipeline.run_plan`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ..core.errors import InputError
from ..io.capture import inspect_capture
from .common import EXIT_BAD_INPUT
from .common import command as _command
from .common import interrupted_run
from .common import progress as _progress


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


@_command
def track_command(
    config: Path = typer.Argument(..., help="The run config (YAML).", show_default=False),
    overrides: list[str] = typer.Option([], "--set", help="Override a config key: --set human.particles=200 "
                                        "(repeatable; the value is YAML).", show_default=False),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="The results file (default: the config's "
                                          "output, else runs/<capture>.h5).", show_default=False),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing results file."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in the results file."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary line."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    threads: Optional[int] = typer.Option(None, "--threads", help="Threads of the compiled likelihood kernel "
                                          "(default: all cores, and the next frame's object filter on a worker "
                                          "thread; 1: one core, frame after frame, faster when other work "
                                          "shares the cores)."),
) -> None:
    """Track the stick on its views, then the human on one view with contact constraints; write HDF5."""
    from ..io.config import load_config
    from ..pipeline import _check_output, plan_run, run_plan

    _set_threads(threads)
    cfg = load_config(config, overrides)
    plan = plan_run(cfg, output=output)
    _check_output(plan, overwrite=overwrite, resume=resume, config_path=config)
    with _progress(len(plan.frames), f"track {plan.capture.root.name}", quiet or as_json) as bar:
        def report(step) -> None:
            if bar.n == 0 and step.done > 1:  # a resumed run starts part-way
                bar.update(step.done - 1)
            postfix = {"frame": step.frame, "err": f"{step.error:.3f}"}
            if step.baseline_error is not None:
                postfix["base"] = f"{step.baseline_error:.3f}"
            if plan.has_object:
                postfix["contact"] = "".join("LR"[k] if p > 0.5 else "-" for k, p in enumerate(step.contact_prob))
            if step.status:
                postfix["status"] = step.status
            bar.set_postfix(postfix, refresh=False)
            bar.update(1)

        try:
            summary = run_plan(plan, overwrite=overwrite, resume=resume, progress=report)
        except KeyboardInterrupt:  # say which file keeps the frames (run_plan closed it validly)
            raise interrupted_run(plan.output) from None
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        typer.echo(format_track_summary(summary))


def _set_threads(threads: int | None) -> None:
    if threads is None:
        return
    import numba

    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise InputError(f"--threads {threads}: expected 1 to {numba.config.NUMBA_NUM_THREADS} (the cores numba sees)")
    numba.set_num_threads(threads)


def format_track_summary(summary: dict) -> str:
    """The text form of :func:`hoitrack_cli.pipeline.run_plan`'s summary."""
    lines = [f"wrote {summary['output']}: {summary['frames']} frames of {summary['capture']}"
             + (f" ({summary['tracked_frames']} tracked at {summary['frames_per_s']:.2f} frames/s)"
                if summary["frames_per_s"] else "")]
    for name, run in summary["runs"].items():
        error = run["mean_error"]
        label = "" if summary.get("eq7_heldout", True) else " (not held out: the tracking views)"
        lines.append(f"  {name}: mean Eq. 7 error{label} {error:.4f}" if error is not None
                     else f"  {name}: no held-out views")
        if run["flagged_frames"]:
            lines[-1] += f", {run['flagged_frames']} frames flagged (see /human/status)"
    if summary.get("error_ratio_from_frame_20") is not None:
        main = next(iter(summary["runs"]))  # the main run comes first, then the baseline
        lines.append(f"  {main} / baseline, frames >= 20: {summary['error_ratio_from_frame_20']:.3f}")
    if summary.get("init_views"):
        lines.append(f"  first pose: {summary['init']}")
    if (summary.get("subject") or "capture.yaml") != "capture.yaml":
        lines.append(f"  body: {summary['subject']}")
    return "\n".join(lines)


def format_capture_report(report: dict) -> str:
    """The text form of :func:`hoitrack_cli.io.capture.inspect_capture`'s report."""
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
    warnings = report.get("warnings") or []
    if warnings:  # findings that need not be wrong: shown, but they do not fail inspect
        lines.append(f"warnings ({len(warnings)}):")
        lines += [f"  {_relative(Path(w['path']), root)}: {w['message']}" for w in warnings]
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
