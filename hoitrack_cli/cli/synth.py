"""``hoitrack synth``, ``contact-sheet`` and ``learn-motion``: synthetic captures, a look at
captures, and Eq. 2's motion model learned from mocap.

Registered by :mod:`hoitrack_cli.cli.app`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Optional

import typer

from ..core.errors import InputError, ModelSpecError
from .common import check_output_location as _check_output_location
from .common import command as _command
from .common import parse_resolution as _parse_resolution
from .common import progress as _progress


@_command
def synth_command(
    scenario: str = typer.Argument(..., help="walk_stick, grasp or stick_trick (the paper's); motion (any mocap "
                                   "clip, --mocap CLIP); pick_up (the stick lifted from the floor and carried); or "
                                   "a monocular hand sequence hand_bend, hand_spread or hand_rotate.",
                                   show_default=False),
    output: Path = typer.Option(..., "--output", "-o", help="The capture folder to write.", show_default=False),
    seed: int = typer.Option(0, "--seed", help="Seeds the subject, the motion's sway and the mask noise."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Frames (default: 60 walk_stick, 120 pick_up, the "
                                         "clip's length motion, 41 otherwise)."),
    cameras: int = typer.Option(8, "--cameras", help="Cameras on the ring."),
    resolution: Optional[str] = typer.Option(None, "--resolution", help="WIDTHxHEIGHT of the written images "
                                             "(default 406x306: the 1624x1224 sensors / 4, keep that aspect; "
                                             "hand sequences 320x240)."),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate (the paper's rig: 15 or 30)."),
    noise: str = typer.Option("medium", "--noise", help="Segmentation noise: none, low, medium, high, or a factor "
                              "of medium."),
    layout_seed: Optional[int] = typer.Option(None, "--layout-seed", help="Seeds the camera layout (default: 0)."),
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="motion: the clip to perform (DeepMimic .txt/.json "
                                         "or BVH .bvh, required); walk_stick, pick_up: the DeepMimic walk (default: "
                                         "../shared/mocap/deepmimic/humanoid3d_walk.txt)."),
    stick: str = typer.Option("right", "--stick", help="motion: the stick rigid in the right hand (right), held "
                              "with both hands (both: the arms solved to hold it) or no object (none)."),
    subject: Optional[Path] = typer.Option(None, "--subject", help="YAML of the subject's dimensions {scale, "
                                           "lengths: {segment: mm}, radii: {segment: [r0, r1]}} (default: one "
                                           "drawn from the seed, differing from the tracker's defaults)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output folder: only a capture "
                                   "'hoitrack synth' wrote, or an empty folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
) -> None:
    """Write a synthetic capture with ground truth: one of the paper's three sequences (or a hand's)."""
    from ..synth.hand import HAND_SCENARIOS
    from ..synth.writer import check_output_folder

    _check_seed("--seed", seed)
    if layout_seed is not None:
        _check_seed("--layout-seed", layout_seed)
    check_output_folder(output, overwrite)
    _check_output_location(output, "-o")
    if scenario in HAND_SCENARIOS:
        _synth_hand(scenario, output, seed, frames, resolution or "320x240", noise, overwrite, quiet, as_json)
        return
    resolution = resolution or "406x306"
    from ..io.config import read_yaml_mapping
    from ..models.body import body_model
    from ..synth.masks import noise_from_level
    from ..synth.scenarios import check_sequence, make_sequence, synthetic_rig
    from ..synth.writer import write_synthetic_capture

    size = _parse_resolution(resolution)
    try:
        noise_config = noise_from_level(noise)
    except ValueError as exc:
        raise InputError(f"--noise: {exc}") from None
    rig = synthetic_rig(cameras, size, 0 if layout_seed is None else layout_seed)
    dimensions = None
    if subject is not None:
        dimensions = read_yaml_mapping(subject)
        try:
            body_model(dimensions)  # validates the keys and values, naming the bad one
        except ModelSpecError as exc:
            raise ModelSpecError(f"--subject {subject}: {exc}") from None
    if stick != "right" and scenario != "motion":
        raise InputError(f"--stick {stick}: only for the motion scenario")
    sequence = make_sequence(scenario, frames=frames, fps=fps, seed=seed, mocap=mocap, subject=dimensions,
                             stick=stick)
    checks = check_sequence(body_model(sequence.subject), sequence)
    command = ["hoitrack", "synth", scenario, "-o", output.name, "--seed", str(seed), "--cameras", str(cameras),
               "--resolution", f"{size[0]}x{size[1]}", "--fps", f"{fps:g}", "--noise", noise,
               "--frames", str(sequence.n_frames), "--layout-seed", str(0 if layout_seed is None else layout_seed)]
    if subject is not None:
        command += ["--subject", subject.name]
    if scenario == "motion":
        command += ["--mocap", mocap.name, "--stick", stick]
    attrs = {"scenario": scenario, "seed": seed, "noise": noise, "command": " ".join(command)}
    with _progress(sequence.n_frames, f"synth {scenario}", quiet or as_json) as bar:
        write_synthetic_capture(output, sequence, rig, noise_config, seed=seed, attrs=attrs, overwrite=overwrite,
                                progress=lambda done, total: bar.update(1))
    summary = {"capture": str(output), "scenario": scenario, "frames": sequence.n_frames, "views": rig.names,
               "size": list(size), "seed": seed, "noise": noise, **checks}
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet and not sequence.has_stick:
        typer.echo(f"wrote {output}: {sequence.n_frames} frames x {len(rig)} views at {size[0]}x{size[1]}; no object")
    elif not quiet:
        typer.echo(f"wrote {output}: {sequence.n_frames} frames x {len(rig)} views at {size[0]}x{size[1]}; "
                   f"contact within {max(checks['contact_surface_error_mm'].values()):.2f} mm of the stick surface, "
                   f"stick-body clearance >= {checks['min_clearance_mm']:.1f} mm")


_HAND_NOISE = {"none": 0.0, "low": 0.5, "medium": 1.0, "high": 2.0}


def _check_seed(option: str, seed: int) -> None:
    """A seed the ground truth's int64 attribute can hold (and numpy's SeedSequence accepts)."""
    from ..io.config import MAX_SEED

    if not 0 <= seed <= MAX_SEED:
        raise InputError(f"{option} {seed}: must be an integer from 0 to 2**63-1 ({MAX_SEED})")


def _synth_hand(scenario, output, seed, frames, resolution, noise, overwrite, quiet, as_json) -> None:
    """``hoitrack synth hand_*``: a monocular hand capture (the second paper's sequences)."""
    from ..synth.hand import HAND_DEFAULT_FRAMES, write_hand_capture

    size = _parse_resolution(resolution)
    try:
        level = _HAND_NOISE[noise] if noise in _HAND_NOISE else float(noise)
    except ValueError:
        raise InputError(f"--noise {noise!r}: expected none, low, medium, high or a factor >= 0") from None
    if not level >= 0:
        raise InputError(f"--noise {noise!r}: the factor must be >= 0")
    n = frames or HAND_DEFAULT_FRAMES
    root = write_hand_capture(output, scenario, seed, n, resolution=size, noise=level, overwrite=overwrite)
    summary = {"capture": str(root), "scenario": scenario, "frames": n, "views": ["cam0"], "size": list(size),
               "seed": seed, "noise": noise}
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        typer.echo(f"wrote {root}: {n} frames of {scenario} on one view at {size[0]}x{size[1]}")


@_command
def contact_sheet_command(
    captures: list[Path] = typer.Argument(..., help="Capture folders, one row each.", show_default=False),
    output: Path = typer.Option(..., "--output", "-o", help="The PNG to write.", show_default=False),
    views: Optional[str] = typer.Option(None, "--views", help="Comma-separated views (default: four spread "
                                        "over the rig)."),
    frame: Optional[int] = typer.Option(None, "--frame", help="Frame index (default: each capture's middle)."),
    tile_width: int = typer.Option(300, "--tile-width", help="Width of each tile in pixels."),
) -> None:
    """Draw one frame of each capture in several views (silhouette grey, object red) as a PNG."""
    from ..evaluation.plots import contact_sheet, write_png
    from ..io.capture import Capture

    if output.is_dir():
        raise InputError(f"{output}: is a folder; give the .png file to write")
    _check_output_location(output, "-o")
    opened = [Capture.open(path) for path in captures]
    names = [v.strip() for v in views.split(",")] if views else None
    write_png(output, contact_sheet(opened, names, frame, tile_width))
    typer.echo(f"wrote {output}")


@_command
def learn_motion_command(
    clips: list[Path] = typer.Argument(..., help="Motion-capture clips (DeepMimic .txt/.json, BVH .bvh).",
                                       show_default=False),
    output: Path = typer.Option(..., "--output", "-o", help="The motion-model YAML to write.", show_default=False),
    clip_format: str = typer.Option("auto", "--format", help="auto (by extension: .bvh = bvh, .txt/.json = "
                                    "deepmimic), deepmimic or bvh."),
    bvh_units: str = typer.Option("cm", "--bvh-units", help="Length unit of BVH files: cm, mm, m or in."),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate to learn at (the std is per frame of it)."),
    max_step_deg: Optional[float] = typer.Option(None, "--max-step-deg", help="Leave out angle increments larger "
                                                 "than this per frame: Euler-branch jumps of the retargeting, not "
                                                 "motion (45 for acrobatic clips; default: keep all)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
) -> None:
    """Learn the diagonal motion noise C of Eq. 2 (body40) from mocap clips and write it as YAML."""
    import shlex

    from ..io.mocap import (
        UNITS_MM,
        clip_format_from_extension,
        read_bvh,
        read_deepmimic,
        retarget_to_body40,
    )
    from ..io.motion_file import motion_model_to_dict, write_motion_model
    from ..tracking.motion import clip_increments, group_summary, learn_motion_model

    if clip_format not in ("auto", "deepmimic", "bvh"):
        raise InputError(f"--format {clip_format!r}: expected auto, deepmimic or bvh")
    if bvh_units not in UNITS_MM:
        raise InputError(f"--bvh-units {bvh_units!r}: expected one of {', '.join(UNITS_MM)}")
    if not fps > 0:
        raise InputError(f"--fps {fps:g}: must be > 0")
    if max_step_deg is not None and not max_step_deg > 0:
        raise InputError(f"--max-step-deg {max_step_deg:g}: must be > 0")
    if output.exists() and not overwrite:
        raise InputError(f"{output} exists: pass --overwrite to replace it")
    formats = []
    for path in clips:
        kind = clip_format
        if kind == "auto":
            kind = clip_format_from_extension(path)
            if kind is None:
                raise InputError(f"{path}: cannot tell the format from the extension {path.suffix!r}: pass "
                                 "--format deepmimic or --format bvh")
        formats.append(kind)
    poses_list, rates = [], []
    for path, kind in zip(clips, formats):
        clip = read_bvh(path, units=bvh_units) if kind == "bvh" else read_deepmimic(path)
        poses, report = retarget_to_body40(clip)
        if report.unmapped:
            logging.getLogger(__name__).info("%s: no source joint for %s (those DOFs do not move in it)",
                                             path, ", ".join(report.unmapped))  # fmt: skip
        try:
            clip_increments(poses, clip.fps, fps, str(path))  # checked here to name the file
        except ValueError as exc:
            raise InputError(str(exc)) from None
        poses_list.append(poses)
        rates.append(clip.fps)
    try:
        model = learn_motion_model(poses_list, rates, [p.stem for p in clips], target_fps=fps, max_step_deg=max_step_deg)
    except ValueError as exc:
        raise InputError(f"learn-motion: {exc}") from None

    command = ["hoitrack", "learn-motion", *map(str, clips), "-o", str(output)]
    if clip_format != "auto":
        command += ["--format", clip_format]
    if "bvh" in formats:
        command += ["--bvh-units", bvh_units]
    command += ["--fps", f"{fps:g}"]
    if max_step_deg is not None:
        command += ["--max-step-deg", f"{max_step_deg:g}"]
    command += ["--overwrite"] if overwrite else []
    header = (f"body40 motion model: Eq. 2 of Kjellstrom et al. 2010, alpha_t = alpha_(t-1) + nu, nu ~ N(0, C),\n"
              f"C diagonal. std: sqrt(C) per frame at fps, degrees (_deg) and mm (_mm); at another rate f it is\n"
              f"std * sqrt(fps / f). floored: parameters that move in no clip (their std is the floor rule's).\n"
              f"command: {shlex.join(command)}")  # fmt: skip
    write_motion_model(output, model, header=header, overwrite=overwrite)
    groups = group_summary(model)
    if as_json:
        typer.echo(json.dumps({"output": str(output), "fps": model.fps, "clips": motion_model_to_dict(model)["clips"],
                               "floored": list(model.floored), "groups": groups}, indent=2))  # fmt: skip
        return
    frames = sum(model.clip_frames)
    typer.echo(f"wrote {output}: {len(clips)} clip(s), {frames} frames, std per frame at {fps:g} fps")
    width = max(len(g["group"]) for g in groups)
    for g in groups:
        values = f"{g['min']:.2f}" if abs(g["max"] - g["min"]) < 5e-3 else f"{g['min']:.2f}-{g['max']:.2f}"
        floored = "  (floored)" if g["floored"] else ""
        typer.echo(f"  {g['group'].ljust(width)}  {values:>11} {g['unit']}{floored}")
