"""``hoitrack evaluate``, ``hoitrack render`` and ``hoitrack report``: looking at results files.

Plain command functions wrapped in :func:`hoitrack_cli.cli.common.command` (exit codes: 2 for a
bad, foreign or incomplete results file, a missing capture, a bad option); :mod:`hoitrack_cli.cli.app`
registers them::

    app.command("evaluate")(evaluate_command)
    app.command("render")(render_command)
    app.command("report")(report_command)

``evaluate --json`` prints one object (stable keys)::

    evaluations   list, one per file: Evaluation.summary() (hoitrack_cli.evaluation.evaluate): file, label,
                  complete, frames, first_frame, last_frame, capture, groundtruth, views, eq7_heldout, object,
                  runs: {object_context, baseline}: {eq7, joint_error_mm, contact_accuracy,
                  detection_lag_frames, contact_frames, flagged_frames, lost_frames, recovered_frames,
                  judged_lost_frames, lost_by_truth_frames, confidence}
    comparisons   list of {run, reference, ratios: {eq7.mean, eq7.mean_from_frame_20,
                  joint_error_mm.all.mean, joint_error_mm.arms.mean}}: run / reference
    plots         list of the PNG paths written (--plot), else []
    warnings      list of str (e.g. an incomplete file evaluated with --allow-incomplete)

With ``--reference FILE`` each evaluation also has ``reference`` (file, format, joints compared,
file_names, left_out, not_in_file, frames_compared, note) and each run ``reference_error_mm``
(all and limb groups) and ``reference_joint_error_mm`` (per joint), in mm.

Frames (``--frames a:b``) are capture frame indices, half-open like a Python slice: ``10:20``,
``10:``, ``:5``, or one frame ``12``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional

import cv2
import numpy as np
import typer

from ..core.errors import CaptureError, HoitrackError, InputError
from .common import check_output_location, command

RUN_OPTION_NAMES = {"main": "", "": "", "object_context": "", "human": "", "hand": "", "baseline": "baseline"}
"""``--run`` choices -> the run's name in the file: ``main`` (whatever the main run is) or a label
(``object_context``, ``human`` for a run without an object, ``hand``; checked against the
file's labels by :func:`check_run_label`), or ``baseline``."""
RUN_OPTION_HELP = "main (default), baseline, or the main run's label: object_context, human or hand."
RUN_TITLES = {"object_context": "object context", "baseline": "baseline (no object context)",
              "human": "human alone (no object)", "hand": "hand"}
"""Overlay captions by run label: a run without an object never reads "object context"."""
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


def _views(text: Optional[str]) -> Optional[list[str]]:
    if text is None:
        return None
    views = [v.strip() for v in text.split(",") if v.strip()]
    if not views:
        raise InputError("--views: give view names separated by commas, e.g. cam1,cam2")
    return views


def parse_frames(text: Optional[str], available: np.ndarray) -> np.ndarray:
    """Rows of ``available`` (capture frame indices) selected by ``a:b`` / ``a:`` / ``:b`` / ``a``."""
    available = np.asarray(available)
    if text is None:
        return np.arange(available.size)
    try:
        if ":" in text:
            first, last = text.split(":", 1)
            start = int(first) if first.strip() else None
            stop = int(last) if last.strip() else None
        else:
            start = int(text)
            stop = start + 1
    except ValueError:
        raise InputError(f"--frames {text!r}: expected A:B, A:, :B or one frame index") from None
    keep = np.ones(available.size, dtype=bool)
    if start is not None:
        keep &= available >= start
    if stop is not None:
        keep &= available < stop
    rows = np.flatnonzero(keep)
    if rows.size == 0:
        span = f"{int(available[0])} to {int(available[-1])}" if available.size else "none"
        raise InputError(f"--frames {text!r}: no frame of the results in that range (frames: {span})")
    return rows


def _warn(message: str) -> None:
    typer.echo(f"warning: {message}", err=True)


# --------------------------------------------------------------------------------------------
# evaluate


@command
def evaluate_command(
    results: list[Path] = typer.Argument(..., help="Results file(s) of 'hoitrack track'; several are compared.",
                                         show_default=False),
    capture: Optional[Path] = typer.Option(None, "--capture", help="The capture folder (default: the one in the "
                                           "file's stored config).", show_default=False),
    gt: Optional[Path] = typer.Option(None, "--gt", help="Ground-truth file (default: the capture's "
                                      "groundtruth.h5, if any).", show_default=False),
    views: Optional[str] = typer.Option(None, "--views", help="Views Eq. 7 averages, comma-separated (default: "
                                        "the file's held-out views).", show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write PNG plots into this folder.",
                                        show_default=False),
    allow_incomplete: bool = typer.Option(False, "--allow-incomplete", help="Evaluate the frames an "
                                          "interrupted run wrote."),
    reference: Optional[Path] = typer.Option(None, "--reference", help="Another tracker's 3D keypoints (Pose2Sim "
                                             ".trc, Anipose points_3d .csv, EasyMocap keypoints3d folder/.json): "
                                             "per-joint error of the run's joints against them.",
                                             show_default=False),
    reference_up: str = typer.Option("auto", "--reference-up", help="The reference's up axis: auto (y for TRC, "
                                     "z otherwise), y or z."),
    reference_units: str = typer.Option("auto", "--reference-units", help="The reference's units: auto (TRC's "
                                        "header, mm for Anipose, m for EasyMocap), mm, cm or m."),
    reference_person: Optional[int] = typer.Option(None, "--reference-person", help="EasyMocap person id "
                                                   "(default: the first).", show_default=False),
) -> None:
    """Recompute Eq. 7, compare with ground truth, and compare runs (object context vs baseline)."""
    from ..evaluation.evaluate import (
        REFERENCE_NOTE,
        comparisons,
        format_table,
        load_evaluation,
        reference_joint_table,
        summary_table,
    )
    from ..evaluation.plots import write_evaluation_plots

    chosen = _views(views)
    if plot is not None:
        _check_output(plot, overwrite=True, as_video=False, option="--plot")
    labels = _labels(results)
    evaluations, warnings = [], []
    for path, label in zip(results, labels):
        ev = load_evaluation(path, capture=capture, groundtruth=gt, views=chosen,
                             allow_incomplete=allow_incomplete, label=label, reference=reference,
                             reference_up=reference_up, reference_units=reference_units,
                             reference_person=reference_person)
        if not ev.complete:
            warnings.append(f"{path}: incomplete run; evaluating the {ev.frames.size} frames written "
                            "(--allow-incomplete)")
        for name, run in ev.runs.items():
            diff = run.summary(ev.frames)["eq7"]["max_abs_diff"]
            if diff is not None and diff > 1e-9:
                warnings.append(f"{path}: {name}: recomputed Eq. 7 differs from the stored by up to {diff:.3g} "
                                "(another capture, subject or renderer than the run's?)")
        evaluations.append(ev)
    for w in warnings:
        _warn(w)
    summaries = [ev.summary() for ev in evaluations]
    written = [str(p) for p in write_evaluation_plots(evaluations, plot)] if plot is not None else []
    if as_json:
        typer.echo(json.dumps({"evaluations": summaries, "comparisons": comparisons(summaries), "plots": written,
                               "warnings": warnings}, indent=2))
        return
    for s in summaries:
        typer.echo(_describe(s))
    typer.echo("")
    header, rows = summary_table(summaries)
    typer.echo(format_table(header, rows))
    if any("reference" in s for s in summaries):
        ref = next(s["reference"] for s in summaries if "reference" in s)
        typer.echo("")
        typer.echo(f"reference {ref['file']} ({ref['format']}): {len(ref['joints'])} joints compared "
                   f"({', '.join(ref['joints'])}) over {ref['frames_compared']} frames")
        typer.echo(f"  not compared, from the file: {', '.join(ref['left_out']) or 'none'}")
        typer.echo(f"  not compared, from the run: {', '.join(ref['not_in_file']) or 'none'}")
        typer.echo(f"  note: {REFERENCE_NOTE}")
        typer.echo("")
        typer.echo(format_table(*reference_joint_table(summaries)))
    if written:
        typer.echo("")
        typer.echo("plots: " + ", ".join(written))


def _labels(paths: list[Path]) -> list[str]:
    stems = [p.stem for p in paths]
    if len(set(stems)) == len(stems):
        return stems
    return [str(p) for p in paths]


def _describe(summary: dict) -> str:
    state = "" if summary["complete"] else "  (INCOMPLETE: frames written only)"
    lines = [
        f"{summary['label']}: {summary['file']}{state}",
        f"  frames {summary['frames']} ({summary['first_frame']} to {summary['last_frame']}), "
        f"Eq. 7 over {', '.join(summary['views']) or 'no views'}"
        + ("" if summary.get("eq7_heldout", True) else " (NOT HELD OUT: tracking views)"),
        f"  capture {summary['capture']}; ground truth {summary['groundtruth'] or 'none'}",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# render


def _run_name(text: str) -> str:
    if text not in RUN_OPTION_NAMES:
        raise InputError(f"--run {text!r}: expected {', '.join(t for t in RUN_OPTION_NAMES if t)}")
    return RUN_OPTION_NAMES[text]


def check_run_label(data, text: str, name: str) -> None:
    """Refuse ``--run TEXT`` when the file lacks the run or labels it otherwise (InputError, exit 2).

    ``--run object_context`` on a run without an object is refused: its main run is ``human``.
    Files from before the labels call their main run ``object_context``, so the old name reads."""
    labels = ", ".join(data.label(r) for r in data.runs)
    if name not in data.runs:
        raise InputError(f"--run {text}: {data.path} has no such run (runs: {labels})")
    if text not in ("main", "") and data.label(name) != text:
        raise InputError(f"--run {text}: the main run of {data.path} is {data.label(name)!r} (runs: {labels})")


def _frame_source(root: Path, view: str):
    """A function frame -> BGR image from ``<view>/frames/`` or ``<view>.mp4``; None if neither."""
    folder = root / view / "frames"
    if folder.is_dir():
        def read(frame: int) -> np.ndarray:
            for suffix in IMAGE_SUFFIXES:
                path = folder / f"{frame:06d}{suffix}"
                if path.is_file():
                    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
                    if image is None:
                        raise CaptureError(f"{path}: cannot be decoded as an image")
                    return image
            raise CaptureError(f"{folder}: no image for frame {frame} ({frame:06d}.png)")
        return read
    videos = [root / f"{view}{s}" for s in VIDEO_SUFFIXES if (root / f"{view}{s}").is_file()]
    if videos:
        reader = cv2.VideoCapture(str(videos[0]))

        def read_video(frame: int) -> np.ndarray:
            reader.set(cv2.CAP_PROP_POS_FRAMES, frame)
            ok, image = reader.read()
            if not ok:
                raise CaptureError(f"{videos[0]}: cannot decode frame {frame}")
            return image
        return read_video
    return None


class _Drawer:
    """What drawing one view of one run needs, resolved once."""

    def __init__(self, results, capture, view: str, run: str, background: str, style: str, alpha: float):
        from ..evaluation.evaluate import tracking_models

        if view not in capture.views:
            raise InputError(f"--view {view!r}: no such view in {capture.root} (views: {', '.join(capture.views)})")
        if background not in ("auto", "masks", "images"):
            raise InputError(f"--background {background!r}: expected auto, masks or images")
        if style not in ("fill", "outline"):
            raise InputError(f"--style {style!r}: expected fill or outline")
        if not 0.0 <= alpha <= 1.0:
            raise InputError(f"--alpha {alpha}: expected a value in [0, 1]")
        try:
            self.model, self.stick_cones = tracking_models(capture, results)
        except ValueError as exc:
            raise CaptureError(f"{results.path}: {exc}") from None
        self.results, self.capture, self.view, self.style, self.alpha = results, capture, view, style, alpha
        self.run = results.run(run)
        self.run_title = RUN_TITLES.get(results.label(run), results.label(run))
        self.images = None if background == "masks" else _frame_source(capture.root, view)
        if background == "images" and self.images is None:
            raise CaptureError(f"{capture.root}: view {view} has no frames/ folder and no video; "
                               "use --background masks")
        self.column = results.views.index(view) if view in results.views else None

    def draw(self, row: int, *, legend: bool = True, labels: bool = True) -> np.ndarray:
        from ..evaluation.overlay import draw_model, mask_background

        frame = int(self.results.frames[row])
        if self.images is not None:
            background = self.images(frame)
        else:
            objects = self.capture.object_mask(self.view, frame) if self.view in self.capture.object_files else None
            background = mask_background(self.capture.silhouette(self.view, frame), objects)
        stick = None if self.results.object_matrix is None else self.results.object_matrix[row]
        image = draw_model(background, self.capture.camera(self.view), self.model, self.run.pose[row], stick,
                           self.stick_cones, style=self.style, alpha=self.alpha)
        return self.label(image, row, legend=legend) if labels else image

    def label(self, image: np.ndarray, row: int, *, legend: bool = True) -> np.ndarray:
        from ..evaluation.overlay import put_label, put_legend

        frame = int(self.results.frames[row])
        lines = [f"{self.view}  frame {frame}", self.run_title]
        if self.column is not None and np.isfinite(self.run.error_per_view[row, self.column]):
            role = "held out" if self.view in self.results.heldout_views else "tracking view"
            lines.append(f"1 - IoU {self.run.error_per_view[row, self.column]:.3f} ({role})")
        image = put_label(image, lines)
        if not legend:
            return image
        # no stick drawn, no "object" key: a run without an object has none
        groups = ("object", "torso", "left", "right") if self.results.object_matrix is not None else (
            "torso", "left", "right")
        return put_legend(image, groups)


def _check_output(path: Path, overwrite: bool, as_video: bool, option: str = "-o") -> None:
    """Refuse, before any work, an output file (``as_video``) or folder that may not or cannot be
    written (exit 2, naming ``option``, the path and why)."""
    if as_video:
        if path.exists() and not overwrite:
            raise InputError(f"{path}: exists; pass --overwrite to replace it")
        if path.exists() and not path.is_file():
            raise InputError(f"{path}: exists and is not a file")
    elif path.exists():
        if not path.is_dir():
            raise InputError(f"{path}: exists and is not a folder (give a folder, or a .mp4 file)")
        if any(path.iterdir()) and not overwrite:
            raise InputError(f"{path}: folder is not empty; pass --overwrite to write into it")
    check_output_location(path, option, folder=not as_video)


@command
def render_command(
    results: Path = typer.Argument(..., help="A results file of 'hoitrack track'.", show_default=False),
    view: str = typer.Option(..., "--view", help="The view to draw on.", show_default=False),
    output: Path = typer.Option(..., "--output", "-o", help="A .mp4 (or .avi) video, or a folder for PNG "
                                "frames (NNNNNN.png, capture frame indices).", show_default=False),
    frames: Optional[str] = typer.Option(None, "--frames", help="Capture frames A:B (half-open), A:, :B or A "
                                         "(default: all).", show_default=False),
    run: str = typer.Option("main", "--run", help=RUN_OPTION_HELP),
    style: str = typer.Option("fill", "--style", help="fill (semi-transparent parts with outlines) or outline."),
    alpha: float = typer.Option(0.5, "--alpha", help="Opacity of the filled parts."),
    background: str = typer.Option("auto", "--background", help="auto (the view's images if the capture has "
                                   "them, else its masks), images or masks."),
    capture: Optional[Path] = typer.Option(None, "--capture", help="The capture folder (default: the one in "
                                           "the file's stored config).", show_default=False),
    fps: Optional[float] = typer.Option(None, "--fps", help="Video frame rate (default: the capture's, else 30).",
                                        show_default=False),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing video / write into a non-empty "
                                   "folder."),
    allow_incomplete: bool = typer.Option(False, "--allow-incomplete", help="Draw the frames an interrupted run "
                                          "wrote."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary line."),
) -> None:
    """Draw the projected model and stick over a view's masks or images: PNG frames or an mp4."""
    from ..evaluation.evaluate import open_results
    from .common import progress

    as_video = output.suffix.lower() in VIDEO_SUFFIXES
    name = _run_name(run)
    _check_output(output, overwrite, as_video)
    data, cap = open_results(results, capture=capture, allow_incomplete=allow_incomplete)
    if not data.complete:
        _warn(f"{results}: incomplete run; drawing the {data.n_frames} frames written (--allow-incomplete)")
    check_run_label(data, run, name)
    rows = parse_frames(frames, data.frames)
    if fps is not None and fps <= 0:
        raise InputError(f"--fps {fps}: must be positive")
    drawer = _Drawer(data, cap, view, name, background, style, alpha)
    writer = None
    if as_video:
        camera = cap.camera(view)
        rate = fps or cap.meta.fps or 30.0
        temporary = output.with_name(f".{output.stem}.partial{output.suffix}")
        _make_folder(output.parent)
        writer = cv2.VideoWriter(str(temporary), cv2.VideoWriter_fourcc(*"mp4v"), float(rate),
                                 (camera.width, camera.height))
        if not writer.isOpened():
            raise InputError(f"{output}: OpenCV cannot write this video (mp4v); give a folder for PNG frames")
    else:
        _make_folder(output)
    try:
        with progress(len(rows), f"render {view}", quiet) as bar:
            for row in rows:
                image = drawer.draw(int(row))
                if writer is not None:
                    writer.write(image)
                elif not cv2.imwrite(str(output / f"{int(data.frames[row]):06d}.png"), image):
                    raise HoitrackError(f"{output}: could not write PNG frames there")
                bar.update(1)
    finally:
        if writer is not None:
            writer.release()
    if writer is not None:
        try:
            os.replace(temporary, output)
        except OSError as exc:
            raise HoitrackError(f"{output}: cannot move the finished video {temporary} into place "
                                f"({exc.strerror or exc})") from None
    if not quiet:
        typer.echo(f"wrote {len(rows)} frame{'s' * (len(rows) != 1)} of {view} ({run}) to {output}")


def _make_folder(folder: Path) -> None:
    """``mkdir -p`` for an output checked by :func:`_check_output`; HoitrackError (exit 1) if it
    fails all the same (the disk changed while the command worked)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HoitrackError(f"{folder}: cannot create the folder ({exc.strerror or exc})") from None


# --------------------------------------------------------------------------------------------
# report


def overlay_panels(evaluation, capture, rows, views, scale: int = 2) -> list[tuple[str, bytes]]:
    """Overlay images for the report: per chosen frame, one PNG with a row per view and a column
    per run (the main run, then the baseline), as the paper's Fig. 3-5 (a, b). Each view is cropped
    to the subject (the observed silhouette and every run's drawing, plus a margin) and enlarged
    ``scale`` times, so the parts stay readable."""
    runs = list(evaluation.results.runs)
    drawers = {(v, r): _Drawer(evaluation.results, capture, v, r, "masks", "fill", 0.5) for v in views for r in runs}
    out = []
    for row in rows:
        grid = []
        for v in views:
            plain = [drawers[(v, r)].draw(int(row), labels=False) for r in runs]
            top, bottom, left, right = _subject_box(np.stack(plain), margin=40)
            tiles = []
            for r, image in zip(runs, plain):
                crop = image[top:bottom, left:right]
                crop = cv2.resize(crop, (crop.shape[1] * scale, crop.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
                tiles.append(drawers[(v, r)].label(crop, int(row), legend=(r == runs[-1])))
            grid.append(np.hstack([np.pad(t, ((0, 2), (0, 2), (0, 0)), constant_values=255) for t in tiles]))
        width = max(g.shape[1] for g in grid)
        image = np.vstack([np.pad(g, ((0, 0), (0, width - g.shape[1]), (0, 0)), constant_values=255) for g in grid])
        ok, png = cv2.imencode(".png", image)
        if not ok:
            raise InputError("could not encode an overlay image")
        frame = int(evaluation.frames[row])
        titles = " | ".join(RUN_TITLES.get(evaluation.results.label(r), evaluation.results.label(r)) for r in runs)
        out.append((f"Frame {frame} ({titles}); views {', '.join(views)}", png.tobytes()))
    return out


def _subject_box(images: np.ndarray, margin: int) -> tuple[int, int, int, int]:
    """Rows and columns ``(top, bottom, left, right)`` around every non-black pixel of the (N, H, W, 3)
    images, ignoring specks: the largest connected blob of their union, plus ``margin``; at least
    a third of the image each way, whole image when empty."""
    height, width = images.shape[1:3]
    any_ink = (images.max(axis=(0, 3)) > 0).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(cv2.dilate(any_ink, np.ones((9, 9), np.uint8)))
    if count <= 1:
        return 0, height, 0, width
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = (int(stats[big, k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                  cv2.CC_STAT_HEIGHT))

    def span(start: int, size: int, limit: int) -> tuple[int, int]:
        centre = start + size / 2.0
        wanted = min(limit, max(size + 2 * margin, limit // 3))
        low = int(np.clip(round(centre - wanted / 2.0), 0, limit - wanted))
        return low, low + wanted

    top, bottom = span(y, h, height)
    left, right = span(x, w, width)
    return top, bottom, left, right


@command
def report_command(
    results: Path = typer.Argument(..., help="A results file of 'hoitrack track'.", show_default=False),
    output: Path = typer.Option(..., "--output", "-o", help="The HTML file to write.", show_default=False),
    capture: Optional[Path] = typer.Option(None, "--capture", help="The capture folder (default: the one in "
                                           "the file's stored config).", show_default=False),
    gt: Optional[Path] = typer.Option(None, "--gt", help="Ground-truth file (default: the capture's).",
                                      show_default=False),
    views: Optional[str] = typer.Option(None, "--views", help="Views Eq. 7 averages (default: held-out views).",
                                        show_default=False),
    frames: Optional[str] = typer.Option(None, "--frames", help="Comma-separated capture frames for the overlays "
                                         "(default: three spread over the run).", show_default=False),
    overlay_views: Optional[str] = typer.Option(None, "--overlay-views", help="Views of the overlays (default: "
                                                "the tracking view and one held-out view).", show_default=False),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing report."),
    allow_incomplete: bool = typer.Option(False, "--allow-incomplete", help="Report the frames an interrupted run "
                                          "wrote."),
) -> None:
    """Write one self-contained HTML page: summary table, plots and overlay frames."""
    from ..evaluation.evaluate import load_evaluation
    from ..evaluation.plots import evaluation_figures, figure_png
    from ..evaluation.report import build_report
    from ..io.capture import Capture

    if output.exists() and not overwrite:
        raise InputError(f"{output}: exists; pass --overwrite to replace it")
    if output.is_dir():
        raise InputError(f"{output}: is a folder; give the .html file to write")
    check_output_location(output, "-o")
    ev = load_evaluation(results, capture=capture, groundtruth=gt, views=_views(views),
                         allow_incomplete=allow_incomplete)
    if not ev.complete:
        _warn(f"{results}: incomplete run; reporting the {ev.frames.size} frames written (--allow-incomplete)")
    figures = {name: figure_png(fig) for name, fig in evaluation_figures([ev], ev.label).items()}
    rows = _overlay_rows(frames, ev.frames)
    cap = Capture.open(ev.capture)
    chosen_views = _views(overlay_views) or _default_overlay_views(ev.results)
    overlays = overlay_panels(ev, cap, rows, chosen_views)
    page = build_report(ev.summary(), figures, overlays, results_attrs=ev.results.attrs)
    _make_folder(output.parent)
    temporary = output.with_name(f".{output.name}.partial")
    try:
        temporary.write_text(page, encoding="utf-8")
        os.replace(temporary, output)
    except OSError as exc:
        temporary.unlink(missing_ok=True)
        raise HoitrackError(f"{output}: cannot write the report ({exc.strerror or exc})") from None
    typer.echo(f"wrote {output} ({len(page) // 1024} KiB: {len(figures)} plots, {len(overlays)} overlay frames)")


def _overlay_rows(text: Optional[str], available: np.ndarray) -> np.ndarray:
    if text is None:
        n = available.size
        return np.unique(np.linspace(0, n - 1, min(3, n)).round().astype(int)) if n else np.zeros(0, int)
    rows = []
    for part in text.split(","):
        try:
            frame = int(part)
        except ValueError:
            raise InputError(f"--frames {text!r}: expected comma-separated frame indices") from None
        found = np.flatnonzero(available == frame)
        if found.size == 0:
            raise InputError(f"--frames: frame {frame} is not in the results "
                             f"({int(available[0])} to {int(available[-1])})")
        rows.append(int(found[0]))
    return np.array(rows)


def _default_overlay_views(results) -> list[str]:
    config_views = [v for v in results.views if v not in results.heldout_views]
    first = config_views[:1] or list(results.views[:1])
    heldout = [v for v in results.heldout_views if v not in first]
    if heldout:
        first.append(heldout[len(heldout) // 2])
    return first


__all__ = ["evaluate_command", "render_command", "report_command", "parse_frames", "overlay_panels"]
