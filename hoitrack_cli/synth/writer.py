"""Writing capture folders (the layout of DESIGN.md); :mod:`hoitrack_cli.io.capture` reads them.

A folder is written under a temporary sibling name and renamed into place only when complete, so
an interrupted ``hoitrack synth`` never leaves a capture that looks finished. Every file's bytes
depend only on its content (PNG at a fixed compression level, HDF5 without timestamps), so the
same command and seed regenerate a capture byte for byte.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import yaml

from .. import __version__
from ..core.errors import HoitrackError, InputError
from ..io.calib.native import write_calibration
from ..io.capture import write_mask
from ..io.results import write_groundtruth
from ..models.body import body_model
from .masks import NoiseConfig
from .scenarios import SynthSequence, groundtruth_arrays, render_frame

SILHOUETTE_DIR = "silhouette"
OBJECT_DIR = "object"
# What every capture of this command records in its groundtruth.h5 ``command`` attribute.
SYNTH_COMMAND = "hoitrack synth"


def frame_name(frame: int) -> str:
    """``000123.png``: the six-digit frame file name of the capture layout."""
    return f"{frame:06d}.png"


def write_synthetic_capture(
    root: str | Path,
    sequence: SynthSequence,
    rig,
    noise: NoiseConfig,
    *,
    seed: int,
    attrs: dict,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write a synthetic capture: calibration, capture.yaml, masks of every view, groundtruth.h5.

    Parameters
    ----------
    root : path
        The capture folder to create.
    sequence : SynthSequence
    rig : Rig
    noise : NoiseConfig
    seed : int
        Seeds the mask noise (frame ``f`` uses ``default_rng([seed, f])``).
    attrs : dict
        Extra root attributes of ``groundtruth.h5`` (scenario, command line, ...). Its
        ``command``, starting with :data:`SYNTH_COMMAND`, is what lets ``--overwrite`` replace
        the folder later (:func:`check_output_folder`).
    overwrite : bool
        Replace an existing folder; without it an existing folder is an error.
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Raises
    ------
    InputError
        Before any work, for an output that may not be written or replaced.
    HoitrackError
        When a file cannot be written while working (the folder stays ``<root>.partial``).
    """
    root = Path(root)
    check_output_folder(root, overwrite)
    partial = start_partial(root)
    try:
        write_calibration(rig, partial / "calibration.yaml")
        (partial / "capture.yaml").write_text(yaml.safe_dump(capture_meta(sequence), sort_keys=False),
                                              encoding="utf-8")
        model = body_model(sequence.subject)
        for frame in range(sequence.n_frames):
            for view, masks in render_frame(sequence, rig, frame, noise, seed, model).items():
                write_mask(partial / view / SILHOUETTE_DIR / frame_name(frame), masks.silhouette)
                if sequence.has_stick:  # a scene without an object has no object masks
                    write_mask(partial / view / OBJECT_DIR / frame_name(frame), masks.object_mask)
            if progress is not None:
                progress(frame + 1, sequence.n_frames)
        subject_yaml = yaml.safe_dump(sequence.subject, sort_keys=True)
        stick = {"stick_length_mm": sequence.stick_length, "stick_radius_mm": sequence.stick_radius}
        write_groundtruth(partial / "groundtruth.h5", **groundtruth_arrays(sequence),
                          attrs={"hoitrack_version": __version__, "subject": subject_yaml, "fps": sequence.fps,
                                 **(stick if sequence.has_stick else {}), **attrs})
    except OSError as exc:
        raise HoitrackError(f"{root}: writing {partial} failed ({exc.strerror or exc})") from None
    return finish_partial(partial, root)


def check_output_folder(root: Path, overwrite: bool) -> None:
    """Refuse, before any work, an output folder this command may not write or replace.

    ``--overwrite`` replaces only an empty folder or a capture that ``hoitrack synth`` wrote
    (its ``groundtruth.h5`` records the command, :data:`SYNTH_COMMAND`): it deletes the folder,
    and a mistyped ``-o`` must not delete someone's work.

    Raises
    ------
    InputError
        Naming the folder and why it is not replaced.
    """
    if not (root.exists() or root.is_symlink()):
        return
    if root.is_symlink() or not root.is_dir():
        raise InputError(f"{root}: exists and is not a folder; give a new folder for the capture")
    if not overwrite:
        raise InputError(f"{root} exists: pass --overwrite to replace it")
    reason = _not_a_synth_capture(root)
    if reason is not None:
        raise InputError(f"{root}: not replaced: {reason}; --overwrite replaces only an empty folder or a "
                         f"capture that '{SYNTH_COMMAND}' wrote")


def _not_a_synth_capture(root: Path) -> str | None:
    """Why ``root`` (an existing folder) is not a capture of ``hoitrack synth``; None if it is one or empty."""
    if not any(root.iterdir()):
        return None
    truth = root / "groundtruth.h5"
    if not truth.is_file():
        return "it has no groundtruth.h5"
    try:
        with h5py.File(truth, "r") as f:
            command = f.attrs.get("command")
    except OSError as exc:
        return f"its groundtruth.h5 cannot be read as HDF5 ({exc})"
    if isinstance(command, bytes):
        command = command.decode("utf-8", "replace")
    if not isinstance(command, str) or not command.startswith(SYNTH_COMMAND + " "):
        return f"its groundtruth.h5 has no 'command' attribute starting with '{SYNTH_COMMAND}'"
    return None


def start_partial(root: Path) -> Path:
    """Create the empty ``<root>.partial`` folder a capture is written into (a leftover one is
    this writer's own, from an interrupted run, and is removed).

    Raises
    ------
    InputError
        When the folder cannot be made (a file in the way, no permission), naming it and why.
    """
    partial = root.with_name(root.name + ".partial")
    try:
        if partial.is_dir() and not partial.is_symlink():
            shutil.rmtree(partial)
        partial.mkdir(parents=True)
    except OSError as exc:
        raise InputError(f"{root}: cannot create {partial} ({exc.strerror or exc})") from None
    return partial


def finish_partial(partial: Path, root: Path) -> Path:
    """Put the complete ``partial`` folder in ``root``'s place (replacing what
    :func:`check_output_folder` allowed); HoitrackError naming both when that fails."""
    try:
        if root.exists():
            shutil.rmtree(root)
        partial.rename(root)
    except OSError as exc:
        raise HoitrackError(f"{root}: cannot move the finished capture {partial} into place "
                            f"({exc.strerror or exc})") from None
    return root


def capture_meta(sequence: SynthSequence) -> dict:
    """``capture.yaml`` of a synthetic capture.

    The subject entry holds only the stature scale a lab would measure (the subject's true
    per-part dimensions, which differ from the tracker's defaults, stay in groundtruth.h5). A
    scene without a stick has no ``object`` entry.
    """
    meta = {"fps": float(sequence.fps)}
    if sequence.has_stick:
        meta["object"] = {"type": "stick", "length_mm": float(sequence.stick_length),
                          "radius_mm": float(sequence.stick_radius)}
    meta["subject"] = {"scale": float(sequence.subject.get("scale", 1.0))}
    return meta
