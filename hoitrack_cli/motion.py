"""The temporal update model of the paper (Sec. 3.1, Eq. 2), learned from motion capture.

``alpha_t = alpha_{t-1} + nu``, ``nu ~ N(0, C)``, ``C`` diagonal: a zero-order random walk on the
40 body40 parameters. A :class:`MotionModel` holds ``sqrt(diag(C))``, the per-parameter standard
deviation of ``nu`` per frame at the frame rate it was learned at, and scales it to others
(:meth:`MotionModel.std_at`); :func:`hoitrack_cli.apf.anneal` takes that vector as its temporal
std. :func:`learn_motion_model` estimates it from retargeted clips
(:func:`hoitrack_cli.mocap.retarget_to_body40`).

Conventions
-----------
- Internally radians (angles) and millimetres (root translation) per frame, float64, in body40's
  parameter order (:data:`hoitrack_cli.models.body.BODY40_PARAM_NAMES`).
- In YAML, for people: one key per parameter with its unit, ``root_x_mm``, ``l_knee_flex_deg``
  (:func:`motion_model_to_dict`). This module reads and writes files only in
  :func:`read_motion_model` and :func:`write_motion_model`, at the bottom; everything else is pure.

Estimator (decisions)
---------------------
- **Second moment about zero, not the variance about the mean.** Eq. 2's noise has mean zero, so
  the maximum-likelihood estimate of ``C_dd`` from increments ``delta`` is ``mean(delta**2)``;
  the "std" stored is its square root (the RMS increment). For joint angles of cyclic motion the
  mean increment is ~0 and the two agree (the mocap README's figures, computed about the mean, are
  reproduced); for the root they do not: in the DeepMimic walks the root advances ~30 mm a frame (30 Hz)
  with a spread of only ~4 mm about that mean (:func:`hoitrack_cli.mocap.frame_to_frame_std`),
  and a zero-mean walk with a 4 mm std could never follow it. Pooling is over increments (sums of squares over
  all clips divided by the total count), so no per-clip mean has to be chosen either.
- **Clips are never differenced across their boundaries**: each clip is resampled, unwrapped and
  differenced on its own; only the increments are pooled.
- **Frame rate.** Each clip is resampled to ``target_fps`` first (:func:`hoitrack_cli.mocap.resample`,
  linear; a clip at an integer multiple of the target is exactly subsampled; one within 0.1 % of
  the target, such as DeepMimic's dt = 0.0333 s for 30 Hz, is used as it is), so increments are
  measured over the tracker's own frame interval rather than scaled from another one.
- **Angles are unwrapped** (``numpy.unwrap``) per clip before differencing: a root yaw crossing
  +-pi moves by its small true step, not 2 pi.
- **Root translation** (``root_translation_rule``): ``"horizontal"`` (default) gives ``root_x``
  and ``root_y`` one common std, the RMS over both axes' increments, because the heading of a
  clip in the world is arbitrary (a walk along x would otherwise give a large x std and a tiny y
  std, and the tracker would lose the same walk along y); ``root_z`` keeps its own.
  ``"per_axis"``: each axis its own RMS, as the data give it.
- **Unobserved parameters and the floor.** A parameter that does not move at all in a clip
  (every increment within :data:`CONSTANT_TOL`: a DOF the source skeleton lacks, e.g. DeepMimic's
  clavicles, forearm twist and wrists, or the head of ``humanoid3d_walk``) carries no information
  in that clip and is left out of that clip's pool: its zeros are not evidence of stillness. A
  parameter left out of every clip is *floored*: its std is ``floor_fraction`` (default 0.5) times
  the median std of the joint angles that were observed (a "typical joint", halved because the
  DOFs that sources omit -- clavicles, wrists, forearm twist -- move less than the limbs), and
  every angle's std is at least ``min_std_deg`` (default 0.1 deg/frame). A zero std would freeze
  a DOF forever, which the tracker must never do for a DOF it can observe. Floored parameters are
  listed in :attr:`MotionModel.floored`; their values are a rule, not data. A root axis that
  moves in no clip (a perfectly level root) gets ``floor_fraction`` times the median std of the
  root axes that do; a root that moves in no clip at all is an error (an in-place animation).

Frame-rate scaling (:meth:`MotionModel.std_at`)
------------------------------------------------
``std_at(f) = std * sqrt(fps / f)``: Eq. 2 is a random walk, whose variance adds up over frames,
so ``k`` frames at ``f * k`` Hz must spread as one frame at ``f`` Hz (variance proportional to the
frame interval). Real motion is smoother than a random walk: over short intervals its increments
grow almost like the interval itself (velocity times dt). Measured on the four DeepMimic walks
(median over the observed parameters), the std learned at 15 Hz is 1.90 times the 30 Hz one and
at 10 Hz 2.71 times (exponent ~0.9 of the interval), where the rule says 1.41 and 1.73. So for a
rate *above* the learned one the rule is wide (conservative), and *below* it narrow: learn at the
tracking rate when it differs (``hoitrack learn-motion --fps 15`` for the paper's 15 Hz rig).
"""

from __future__ import annotations

import difflib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from .config import read_yaml_mapping
from .errors import ConfigError, InputError
from .mocap import resample
from .models.body import BODY40_PARAM_NAMES

MODEL_NAME = "body40"
"""The body model a motion model is for (the only one so far)."""

TRANSLATION_NAMES = ("root_x", "root_y", "root_z")
"""The parameters in mm; every other body40 parameter is an angle (radians)."""

CONSTANT_TOL = 1e-9
"""A parameter whose every increment in a clip is within this (rad or mm) does not move in it."""

DEFAULT_FLOOR_FRACTION = 0.5
DEFAULT_MIN_STD_DEG = 0.1
ROOT_TRANSLATION_RULES = ("horizontal", "per_axis")

_FPS_TOL = 1e-3  # relative: a clip this close to the target rate (a rounded dt, 0.0333 s) is used as it is

# Groups of parameters for summaries (the mocap README's joint groups, plus the DOFs it lacks).
MOTION_GROUPS: dict[str, tuple[str, ...]] = {
    "root_xy": ("root_x", "root_y"),
    "root_z": ("root_z",),
    "root_rotation": ("root_yaw", "root_pitch", "root_roll"),
    "torso": ("torso_flex", "torso_lateral", "torso_twist"),
    "head": ("head_flex", "head_lateral", "head_twist"),
    "clavicles": ("l_clavicle_elev", "l_clavicle_protract", "r_clavicle_elev", "r_clavicle_protract"),
    "shoulders": ("l_shoulder_flex", "l_shoulder_abd", "l_shoulder_twist",
                  "r_shoulder_flex", "r_shoulder_abd", "r_shoulder_twist"),
    "elbows": ("l_elbow_flex", "r_elbow_flex"),
    "forearm_twist": ("l_forearm_twist", "r_forearm_twist"),
    "wrists": ("l_wrist_flex", "r_wrist_flex"),
    "hips": ("l_hip_flex", "l_hip_abd", "l_hip_twist", "r_hip_flex", "r_hip_abd", "r_hip_twist"),
    "knees": ("l_knee_flex", "r_knee_flex"),
    "ankles": ("l_ankle_flex", "l_ankle_adduct", "r_ankle_flex", "r_ankle_adduct"),
}  # fmt: skip

_log = logging.getLogger(__name__)


def angular_mask(names: Sequence[str] = BODY40_PARAM_NAMES) -> np.ndarray:
    """Which parameters are angles (radians), shape (D,); the others are mm."""
    return np.array([n not in TRANSLATION_NAMES for n in names])


def _unit(name: str) -> str:
    return "mm" if name in TRANSLATION_NAMES else "deg"


@dataclass(frozen=True, eq=False)
class MotionModel:
    """Diagonal Eq. 2 noise of body40: per-parameter std per frame at ``fps``.

    Attributes
    ----------
    std : ndarray of shape (D,)
        Standard deviation of ``nu`` per frame at ``fps``: radians for angles, mm for
        ``root_x``, ``root_y``, ``root_z``; every entry > 0. Read-only.
    fps : float
        The frame rate the std is per frame of.
    names : tuple of str, length D
        Parameter names, body40's in state order.
    model : str
        The body model, ``"body40"``.
    clips : tuple of str
        Names of the clips it was learned from (empty for a hand-written model).
    clip_frames : tuple of int
        Their frame counts at their own rates.
    clip_fps : tuple of float
        Their own frame rates.
    floored : tuple of str
        Parameters that moved in no clip: their std is the floor rule's, not data.
    root_translation_rule : str
        ``"horizontal"`` or ``"per_axis"`` (module docstring).
    floor_fraction, min_std_deg : float
        The floor rule's settings (module docstring).
    """

    std: np.ndarray
    fps: float
    names: tuple[str, ...] = BODY40_PARAM_NAMES
    model: str = MODEL_NAME
    clips: tuple[str, ...] = ()
    clip_frames: tuple[int, ...] = ()
    clip_fps: tuple[float, ...] = ()
    floored: tuple[str, ...] = ()
    root_translation_rule: str = "horizontal"
    floor_fraction: float = DEFAULT_FLOOR_FRACTION
    min_std_deg: float = DEFAULT_MIN_STD_DEG

    def __post_init__(self) -> None:
        std = np.array(self.std, dtype=np.float64)
        std.setflags(write=False)
        object.__setattr__(self, "std", std)
        object.__setattr__(self, "names", tuple(self.names))
        for key in ("clips", "clip_frames", "clip_fps", "floored"):
            object.__setattr__(self, key, tuple(getattr(self, key)))
        if self.model != MODEL_NAME:
            raise ValueError(f"model must be {MODEL_NAME!r}, got {self.model!r}")
        if self.names != BODY40_PARAM_NAMES:
            raise ValueError("names must be body40's 40 parameter names in state order")
        if std.shape != (len(self.names),):
            raise ValueError(f"Invalid std shape {std.shape}: expected ({len(self.names)},).")
        bad = [n for n, s in zip(self.names, std) if not (np.isfinite(s) and s > 0)]
        if bad:
            raise ValueError(f"std must be finite and > 0, not for {', '.join(bad)}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be > 0, got {self.fps!r}")
        if not len(self.clips) == len(self.clip_frames) == len(self.clip_fps):
            raise ValueError("clips, clip_frames and clip_fps must have the same length")
        unknown = sorted(set(self.floored) - set(self.names))
        if unknown:
            raise ValueError(f"floored: unknown parameter(s) {unknown}")
        if self.root_translation_rule not in ROOT_TRANSLATION_RULES:
            raise ValueError(f"root_translation_rule must be one of {ROOT_TRANSLATION_RULES}, "
                             f"got {self.root_translation_rule!r}")  # fmt: skip

    def std_at(self, fps: float) -> np.ndarray:
        """Per-frame std at another frame rate, ``std * sqrt(self.fps / fps)``, shape (D,).

        The random-walk rule (module docstring): the variance is proportional to the frame interval.
        """
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be > 0, got {fps!r}")
        return self.std * np.sqrt(self.fps / fps)

    def covariance_at(self, fps: float) -> np.ndarray:
        """The diagonal ``C`` of Eq. 2 at ``fps``, shape (D, D)."""
        return np.diag(self.std_at(fps) ** 2)

    def std_of(self, name: str, fps: float | None = None) -> float:
        """One parameter's std per frame (at ``fps``, default the model's), rad or mm."""
        return float(self.std_at(self.fps if fps is None else fps)[self.names.index(name)])


# --------------------------------------------------------------------------------------------
# Learning


def learn_motion_model(
    poses_list: Sequence[np.ndarray],
    fps_list: Sequence[float],
    names: Sequence[str] | None = None,
    target_fps: float = 30.0,
    floor_fraction: float = DEFAULT_FLOOR_FRACTION,
    min_std_deg: float = DEFAULT_MIN_STD_DEG,
    root_translation_rule: str = "horizontal",
) -> MotionModel:
    """Learn the diagonal Eq. 2 noise from body40 pose sequences (see the module docstring).

    Parameters
    ----------
    poses_list : sequence of ndarray, each of shape (F_i, D)
        One body40 pose sequence per clip, at its own frame rate (radians, mm).
    fps_list : sequence of float
        Each clip's frame rate.
    names : sequence of str, optional
        Clip names (default ``clip0``, ``clip1``, ...).
    target_fps : float
        The rate the std is learned at: clips are resampled to it before differencing.
    floor_fraction : float
        A parameter that moves in no clip gets this fraction of the median std of the observed
        joint angles (>= 0).
    min_std_deg : float
        Lower bound of every angle's std, degrees per frame at ``target_fps`` (> 0).
    root_translation_rule : {'horizontal', 'per_axis'}

    Returns
    -------
    MotionModel

    Raises
    ------
    ValueError
        Bad shapes or settings, a clip with fewer than two frames at ``target_fps``, or a root
        translation that moves in no clip; the message names the clip or parameter.
    """
    poses_list = [np.asarray(p, dtype=np.float64) for p in poses_list]
    fps_list = [float(f) for f in fps_list]
    names = [f"clip{i}" for i in range(len(poses_list))] if names is None else [str(n) for n in names]
    if not poses_list:
        raise ValueError("poses_list: needs at least one clip")
    if not len(poses_list) == len(fps_list) == len(names):
        raise ValueError(f"poses_list, fps_list and names differ in length: "
                         f"{len(poses_list)}, {len(fps_list)}, {len(names)}")  # fmt: skip
    if not (np.isfinite(target_fps) and target_fps > 0):
        raise ValueError(f"target_fps must be > 0, got {target_fps!r}")
    if not (np.isfinite(floor_fraction) and floor_fraction >= 0):
        raise ValueError(f"floor_fraction must be >= 0, got {floor_fraction!r}")
    if not (np.isfinite(min_std_deg) and min_std_deg > 0):
        raise ValueError(f"min_std_deg must be > 0, got {min_std_deg!r}")
    if root_translation_rule not in ROOT_TRANSLATION_RULES:
        raise ValueError(f"root_translation_rule must be one of {ROOT_TRANSLATION_RULES}, "
                         f"got {root_translation_rule!r}")  # fmt: skip
    param_names = BODY40_PARAM_NAMES
    dim = len(param_names)
    angular = angular_mask(param_names)

    sum_sq, count = np.zeros(dim), np.zeros(dim, dtype=np.int64)
    for poses, fps, name in zip(poses_list, fps_list, names):
        deltas = clip_increments(poses, fps, target_fps, name)
        moving = np.any(np.abs(deltas) > CONSTANT_TOL, axis=0)
        squares = np.sum(deltas**2, axis=0)
        n = deltas.shape[0]
        if root_translation_rule == "horizontal":  # root_x and root_y: one pool of 2n increments
            moving[:2] = moving[:2].any()
            squares[:2] = squares[:2].sum()
            sum_sq[:2] += squares[:2] if moving[0] else 0.0
            count[:2] += 2 * n if moving[0] else 0
            moving[:2] = False
        sum_sq[moving] += squares[moving]
        count[moving] += n

    observed = count > 0
    std = np.zeros(dim)
    std[observed] = np.sqrt(sum_sq[observed] / count[observed])
    translation = ~angular
    if not np.any(observed & translation):
        raise ValueError("the root translation moves in no clip: cannot learn it (in-place clips?)")
    std[translation & ~observed] = floor_fraction * float(np.median(std[translation & observed]))
    if np.any(std[translation] <= 0):
        raise ValueError(f"floor_fraction 0 leaves the unobserved root axis std at 0: "
                         f"{', '.join(param_names[d] for d in np.flatnonzero(translation & ~observed))}")
    min_std = np.deg2rad(min_std_deg)
    joints = angular & observed
    joints[:6] = False  # the root rotation is not a joint
    floor = floor_fraction * float(np.median(std[joints])) if joints.any() else 0.0
    std[angular & ~observed] = floor
    std[angular] = np.maximum(std[angular], min_std)
    floored = tuple(param_names[d] for d in np.flatnonzero(~observed))
    if floored:
        _log.info("floored (moving in no clip): %s at %.3g deg/frame", ", ".join(floored),
                  np.rad2deg(max(floor, min_std)))  # fmt: skip
    return MotionModel(
        std=std,
        fps=float(target_fps),
        clips=tuple(names),
        clip_frames=tuple(int(p.shape[0]) for p in poses_list),
        clip_fps=tuple(fps_list),
        floored=floored,
        root_translation_rule=root_translation_rule,
        floor_fraction=float(floor_fraction),
        min_std_deg=float(min_std_deg),
    )


def clip_increments(poses: np.ndarray, fps: float, target_fps: float, name: str = "clip") -> np.ndarray:
    """Frame-to-frame increments of one clip at ``target_fps``, angles unwrapped.

    Parameters
    ----------
    poses : ndarray of shape (F, D)
        body40 poses at ``fps``.
    fps, target_fps : float
    name : str
        For error messages.

    Returns
    -------
    ndarray of shape (F' - 1, D)
        ``F'`` the frame count at ``target_fps``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    dim = len(BODY40_PARAM_NAMES)
    if poses.ndim != 2 or poses.shape[1] != dim:
        raise ValueError(f"{name}: Invalid poses shape {poses.shape}: expected (F, {dim}).")
    if not np.all(np.isfinite(poses)):
        raise ValueError(f"{name}: poses contain NaN or infinite values")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{name}: fps must be > 0, got {fps!r}")
    angular = angular_mask()
    if abs(fps - target_fps) <= _FPS_TOL * target_fps:
        data = poses.copy()
        data[:, angular] = np.unwrap(data[:, angular], axis=0)
    else:
        if fps < target_fps:
            _log.info("%s: %.4g fps is below the target %.4g fps: linear interpolation", name, fps, target_fps)
        data = resample(poses, fps, target_fps, angular=angular)  # unwraps the angles
    if data.shape[0] < 2:
        raise ValueError(f"{name}: too short: {poses.shape[0]} frame(s) at {fps:g} fps give fewer than two at "
                         f"{target_fps:g} fps")  # fmt: skip
    return np.diff(data, axis=0)


def group_summary(model: MotionModel, fps: float | None = None) -> list[dict]:
    """Per joint group (:data:`MOTION_GROUPS`) the std range, in degrees or mm per frame.

    Returns
    -------
    list of dict
        ``{"group", "unit", "min", "max", "floored"}`` (floored: the group's floored parameters),
        at ``fps`` (default the model's).
    """
    std = model.std_at(model.fps if fps is None else fps)
    rows = []
    for group, params in MOTION_GROUPS.items():
        idx = [model.names.index(p) for p in params]
        unit = _unit(params[0])
        values = std[idx] if unit == "mm" else np.rad2deg(std[idx])
        rows.append({"group": group, "unit": unit, "min": float(values.min()), "max": float(values.max()),
                     "floored": [p for p in params if p in model.floored]})  # fmt: skip
    return rows


# --------------------------------------------------------------------------------------------
# YAML form

_TOP_KEYS = ("model", "fps", "std", "clips", "floored", "learned_with")
_REQUIRED = ("model", "fps", "std")
_CLIP_KEYS = ("name", "frames", "fps")
_LEARNED_KEYS = ("root_translation_rule", "floor_fraction", "min_std_deg")


def std_key(name: str) -> str:
    """The YAML key of a parameter's std: ``root_x_mm``, ``l_knee_flex_deg``."""
    return f"{name}_{_unit(name)}"


def motion_model_to_dict(model: MotionModel) -> dict:
    """Plain YAML-ready values: std in degrees (``_deg`` keys) and mm (``_mm`` keys) per frame."""
    std = {}
    for name, value in zip(model.names, model.std):
        std[std_key(name)] = float(value) if name in TRANSLATION_NAMES else float(np.rad2deg(value))
    return {
        "model": model.model,
        "fps": float(model.fps),
        "std": std,
        "clips": [{"name": n, "frames": int(f), "fps": float(r)}
                  for n, f, r in zip(model.clips, model.clip_frames, model.clip_fps)],  # fmt: skip
        "floored": list(model.floored),
        "learned_with": {
            "root_translation_rule": model.root_translation_rule,
            "floor_fraction": float(model.floor_fraction),
            "min_std_deg": float(model.min_std_deg),
        },
    }


def motion_model_from_dict(data: dict, source: str = "motion model") -> MotionModel:
    """The inverse of :func:`motion_model_to_dict`, validated.

    ``model``, ``fps`` and ``std`` (all 40 keys) are required; ``clips``, ``floored`` and
    ``learned_with`` are optional.

    Raises
    ------
    ConfigError
        Naming ``source`` and the key at fault: unknown or missing keys, a std key that is not a
        body40 parameter with its unit suffix, a std that is not a number > 0, ...
    """

    def fail(key: str, message: str):
        raise ConfigError(f"{source}: {key}: {message}")

    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping, got {type(data).__name__}")
    _check_keys(data, _TOP_KEYS, "", source)
    for key in _REQUIRED:
        if key not in data:
            fail(key, "missing")
    if data["model"] != MODEL_NAME:
        fail("model", f"must be {MODEL_NAME!r}, got {data['model']!r}")
    fps = _number(data["fps"], "fps", source)
    if not fps > 0:
        fail("fps", f"must be > 0, got {data['fps']!r}")

    raw_std = data["std"]
    if not isinstance(raw_std, dict):
        fail("std", "must be a mapping of <parameter>_deg / <parameter>_mm keys")
    expected = [std_key(n) for n in BODY40_PARAM_NAMES]
    _check_keys(raw_std, expected, "std", source)
    missing = [k for k in expected if k not in raw_std]
    if missing:
        fail("std", f"missing {', '.join(missing)}")
    std = np.empty(len(BODY40_PARAM_NAMES))
    for d, (name, key) in enumerate(zip(BODY40_PARAM_NAMES, expected)):
        value = _number(raw_std[key], f"std.{key}", source)
        if not value > 0:
            fail(f"std.{key}", f"must be > 0, got {raw_std[key]!r}")
        std[d] = value if name in TRANSLATION_NAMES else _deg_to_rad(value)

    clips = data.get("clips") or []
    if not isinstance(clips, list):
        fail("clips", "must be a list of {name, frames, fps}")
    names, frames, rates = [], [], []
    for i, clip in enumerate(clips):
        where = f"clips[{i}]"
        if not isinstance(clip, dict):
            fail(where, "must be a mapping {name, frames, fps}")
        _check_keys(clip, _CLIP_KEYS, where, source)
        for key in _CLIP_KEYS:
            if key not in clip:
                fail(f"{where}.{key}", "missing")
        frame_count = clip["frames"]
        if isinstance(frame_count, bool) or not isinstance(frame_count, int) or frame_count < 1:
            fail(f"{where}.frames", f"must be a positive integer, got {frame_count!r}")
        rate = _number(clip["fps"], f"{where}.fps", source)
        if not rate > 0:
            fail(f"{where}.fps", f"must be > 0, got {clip['fps']!r}")
        names.append(str(clip["name"]))
        frames.append(frame_count)
        rates.append(rate)

    floored = data.get("floored") or []
    if not isinstance(floored, list) or not all(isinstance(n, str) for n in floored):
        fail("floored", "must be a list of parameter names")
    unknown = [n for n in floored if n not in BODY40_PARAM_NAMES]
    if unknown:
        fail("floored", f"unknown parameter(s) {', '.join(unknown)}")

    learned = data.get("learned_with") or {}
    if not isinstance(learned, dict):
        fail("learned_with", "must be a mapping")
    _check_keys(learned, _LEARNED_KEYS, "learned_with", source)
    rule = learned.get("root_translation_rule", "horizontal")
    if rule not in ROOT_TRANSLATION_RULES:
        fail("learned_with.root_translation_rule", f"must be one of {', '.join(ROOT_TRANSLATION_RULES)}, got {rule!r}")
    floor_fraction = _number(learned.get("floor_fraction", DEFAULT_FLOOR_FRACTION),
                             "learned_with.floor_fraction", source)  # fmt: skip
    min_std_deg = _number(learned.get("min_std_deg", DEFAULT_MIN_STD_DEG), "learned_with.min_std_deg", source)
    return MotionModel(std=std, fps=fps, clips=tuple(names), clip_frames=tuple(frames), clip_fps=tuple(rates),
                       floored=tuple(floored), root_translation_rule=rule, floor_fraction=floor_fraction,
                       min_std_deg=min_std_deg)  # fmt: skip


def _deg_to_rad(deg: float) -> float:
    """Radians whose ``np.rad2deg`` is exactly ``deg`` where one exists (it does for all but odd
    cases: the radian grid is finer than the degree grid), so that a file read and written again
    is unchanged; otherwise the nearest, ``np.deg2rad(deg)``."""
    rad = float(np.deg2rad(deg))
    candidate = rad
    for direction in (np.inf, -np.inf):
        candidate = rad
        for _ in range(4):
            if float(np.rad2deg(candidate)) == deg:
                return candidate
            candidate = float(np.nextafter(candidate, direction))
    return rad


def _check_keys(data: dict, known: Sequence[str], where: str, source: str) -> None:
    for key in data:
        if key not in known:
            close = difflib.get_close_matches(str(key), list(known), n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            path = f"{where}.{key}" if where else str(key)
            if where == "std":
                hint = hint or " (expected body40 parameter names with _deg, or _mm for root_x/y/z)"
            raise ConfigError(f"{source}: {path}: unknown key{hint}")


def _number(value, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ConfigError(f"{source}: {key}: must be a finite number, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------------------------
# Files


def read_motion_model(path: str | Path) -> MotionModel:
    """Read a motion-model YAML file (:func:`motion_model_from_dict`).

    Raises
    ------
    ConfigError
        Naming the file and the key at fault.
    """
    path = Path(path)
    return motion_model_from_dict(read_yaml_mapping(path, allow_empty=False), source=str(path))


def motion_model_to_yaml(model: MotionModel, header: str | None = None) -> str:
    """YAML text of a motion model, each line of ``header`` first as a ``#`` comment.

    Floats are written in full (``repr``) so that the file reads back to the same values.
    """
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines()) if header else ""
    return comment + yaml.safe_dump(motion_model_to_dict(model), sort_keys=False, default_flow_style=False)


def write_motion_model(path: str | Path, model: MotionModel, header: str | None = None,
                       overwrite: bool = False) -> None:  # fmt: skip
    """Write a motion model as YAML (:func:`motion_model_to_yaml`).

    Raises
    ------
    InputError
        The file exists and ``overwrite`` is false, or it cannot be written.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError(f"{path} exists: pass --overwrite to replace it")
    text = motion_model_to_yaml(model, header)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror or exc})") from None
