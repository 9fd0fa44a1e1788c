"""The temporal update model of the paper (Sec. 3.1, Eq. 2), learned from motion capture.

``alpha_t = alpha_{t-1} + nu``, ``nu ~ N(0, C)``, ``C`` diagonal: a zero-order random walk on the
40 body40 parameters. A :class:`MotionModel` holds ``sqrt(diag(C))``, the per-parameter standard
deviation of ``nu`` per frame at the frame rate it was learned at, and scales it to others
(:meth:`MotionModel.std_at`); :func:`hoitrack_cli.tracking.apf.anneal` takes that vector as its temporal
std. :func:`learn_motion_model` estimates it from retargeted clips
(:func:`hoitrack_cli.io.mocap.retarget_to_body40`).

Conventions
-----------
- Internally radians (angles) and millimetres (root translation) per frame, float64, in body40's
  parameter order (:data:`hoitrack_cli.models.body.BODY40_PARAM_NAMES`).
- In YAML, for people: one key per parameter with its unit, ``root_x_mm``, ``l_knee_flex_deg``
  (:func:`hoitrack_cli.io.motion_file.motion_model_to_dict`). Reading and writing those files is
  :mod:`hoitrack_cli.io.motion_file`'s; this module is pure.

Estimator (decisions)
---------------------
- **Second moment about zero, not the variance about the mean.** Eq. 2's noise has mean zero, so
  the maximum-likelihood estimate of ``C_dd`` from increments ``delta`` is ``mean(delta**2)``;
  the "std" stored is its square root (the RMS increment). For joint angles of cyclic motion the
  mean increment is ~0 and the two agree (the mocap README's figures, computed about the mean, are
  reproduced); for the root they do not: in the DeepMimic walks the root advances ~30 mm a frame (30 Hz)
  with a spread of only ~4 mm about that mean (:func:`frame_to_frame_std`),
  and a zero-mean walk with a 4 mm std could never follow it. Pooling is over increments (sums of squares over
  all clips divided by the total count), so no per-clip mean has to be chosen either.
- **Clips are never differenced across their boundaries**: each clip is resampled, unwrapped and
  differenced on its own; only the increments are pooled.
- **Frame rate.** Each clip is resampled to ``target_fps`` first (:func:`resample`,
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

Motion prediction (not in the paper; ``human.predict``, off by default)
-----------------------------------------------------------------------
A damped constant-velocity shift applied to the particle set before Eq. 2's diffusion
(:func:`velocity_shift`, :func:`shift_particles`, :func:`predicted_columns`): every particle, or
only its root (``root_velocity``), moves by ``damping x`` the step between the tracker's last two
estimates; the random walk then searches around the extrapolated pose instead of the last one.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..models.body import BODY40_PARAM_NAMES
from .apf import reflect_into_limits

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


def param_unit(name: str) -> str:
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
    max_step_deg: float | None = None,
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
    max_step_deg : float, optional
        Leave out every angle increment larger than this (degrees per frame at ``target_fps``):
        a jump of the *representation*, not motion (:func:`representation_jumps`). None (the
        default): every increment counts, as before.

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

    if max_step_deg is not None and not (np.isfinite(max_step_deg) and max_step_deg > 0):
        raise ValueError(f"max_step_deg must be > 0, got {max_step_deg!r}")
    sum_sq, count = np.zeros(dim), np.zeros(dim, dtype=np.int64)
    for poses, fps, name in zip(poses_list, fps_list, names):
        deltas = clip_increments(poses, fps, target_fps, name)
        n = deltas.shape[0]
        kept = np.full(dim, n, dtype=np.int64)
        if max_step_deg is not None:
            jumps = representation_jumps(deltas, max_step_deg)
            deltas = np.where(jumps, 0.0, deltas)  # a zero adds nothing to the sum of squares
            kept -= jumps.sum(axis=0)
            if jumps.any():
                _log.info("%s: left out %d increment(s) over %g deg/frame (%s)", name, int(jumps.sum()), max_step_deg,
                          ", ".join(param_names[d] for d in np.flatnonzero(jumps.any(axis=0))))  # fmt: skip
        moving = np.any(np.abs(deltas) > CONSTANT_TOL, axis=0)
        squares = np.sum(deltas**2, axis=0)
        if root_translation_rule == "horizontal":  # root_x and root_y: one pool of 2n increments
            moving[:2] = moving[:2].any()
            squares[:2] = squares[:2].sum()
            sum_sq[:2] += squares[:2] if moving[0] else 0.0
            count[:2] += 2 * n if moving[0] else 0
            moving[:2] = False
        sum_sq[moving] += squares[moving]
        count[moving] += kept[moving] if max_step_deg is not None else n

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


def representation_jumps(deltas: np.ndarray, max_step_deg: float) -> np.ndarray:
    """Which angle increments (F, D) exceed ``max_step_deg`` per frame, bool (F, D); never the root translation.

    The retargeting decomposes rotations into Euler angles; where a rotation passes near the
    gimbal singularity of its order (the root of a crawl, a roll or a spin; a shoulder raised
    overhead in a dance or a punch), the angles jump to the other branch in one frame (77-178
    degrees) while the body barely moves. No human joint turns that fast at 30 Hz (a backflip's
    root: about 24 degrees a frame), so such increments are the representation's, not motion.
    """
    deltas = np.asarray(deltas, dtype=np.float64)
    return (np.abs(deltas) > np.deg2rad(max_step_deg)) & angular_mask()[None, : deltas.shape[1]]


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
        unit = param_unit(params[0])
        values = std[idx] if unit == "mm" else np.rad2deg(std[idx])
        rows.append({"group": group, "unit": unit, "min": float(values.min()), "max": float(values.max()),
                     "floored": [p for p in params if p in model.floored]})  # fmt: skip
    return rows

# --------------------------------------------------------------------------------------------
# Motion statistics and resampling

def _angular_mask(n_cols: int, names, angular) -> np.ndarray:
    if angular is not None:
        mask = np.asarray(angular, dtype=bool)
        if mask.shape != (n_cols,):
            raise ValueError(f"angular must have shape ({n_cols},), got {mask.shape}")
        return mask
    if names is not None:
        return np.array([n not in TRANSLATION_NAMES for n in names])
    return np.arange(n_cols) >= 3


def frame_to_frame_std(poses, names, angular=None) -> dict:
    """Standard deviation of the per-frame change of each parameter (the paper's diagonal C).

    Parameters
    ----------
    poses : ndarray of shape (F, D), or a sequence of them
        Several clips are pooled: their frame-to-frame changes are concatenated (never a change
        across two clips).
    names : sequence of str, length D
    angular : ndarray of bool, shape (D,), optional
        Which columns are angles (unwrapped before differencing); default: all but ``root_x``,
        ``root_y``, ``root_z``.

    Returns
    -------
    dict
        name -> std of the change per frame (radians for angles, the column's unit otherwise).
    """
    if isinstance(poses, np.ndarray):
        clips = [np.asarray(poses, dtype=np.float64)]
    else:  # a sequence of clips
        clips = [np.asarray(p, dtype=np.float64) for p in poses]
    names = list(names)
    for p in clips:
        if p.ndim != 2 or p.shape[1] != len(names) or p.shape[0] < 2:
            raise ValueError(f"Invalid poses shape {p.shape}: expected (F >= 2, {len(names)}).")
    mask = _angular_mask(len(names), names, angular)
    diffs = []
    for p in clips:
        p = p.copy()
        p[:, mask] = np.unwrap(p[:, mask], axis=0)
        diffs.append(np.diff(p, axis=0))
    diffs = np.concatenate(diffs)
    return {n: float(s) for n, s in zip(names, diffs.std(axis=0))}


def resample(poses: np.ndarray, src_fps: float, dst_fps: float, angular=None) -> np.ndarray:
    """Linear resampling of a pose sequence to another frame rate.

    Angles are unwrapped before interpolating and left unwrapped (continuous) in the output.

    Parameters
    ----------
    poses : ndarray of shape (F, D)
    src_fps, dst_fps : float
        Frame rates; output frame k is at time ``k / dst_fps`` for every such time within the
        input's span ``(F - 1) / src_fps``.
    angular : ndarray of bool, shape (D,), optional
        Which columns are angles; default: all but the first three (root translation).

    Returns
    -------
    ndarray of shape (F', D)
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[0] < 1:
        raise ValueError(f"Invalid poses shape {poses.shape}: expected (F, D).")
    if not (src_fps > 0 and dst_fps > 0):
        raise ValueError(f"frame rates must be positive, got src_fps={src_fps!r}, dst_fps={dst_fps!r}")
    mask = _angular_mask(poses.shape[1], None, angular)
    data = poses.copy()
    data[:, mask] = np.unwrap(data[:, mask], axis=0)
    duration = (poses.shape[0] - 1) / src_fps
    n_out = int(np.floor(duration * dst_fps + 1e-9)) + 1
    t_src = np.arange(poses.shape[0]) / src_fps
    t_dst = np.arange(n_out) / dst_fps
    return np.stack([np.interp(t_dst, t_src, data[:, d]) for d in range(poses.shape[1])], axis=1)


# --------------------------------------------------------------------------------------------
# Motion prediction (``human.predict``): a damped constant-velocity shift before Eq. 2

PREDICTIONS = ("none", "velocity", "root_velocity")
"""``none``: the paper's Eq. 2, a zero-order random walk around each particle's last value;
``velocity``: every particle first moves by ``damping x (estimate_{t-1} - estimate_{t-2})``;
``root_velocity``: the same for the root's six parameters only (:func:`predicted_columns`)."""

ROOT_NAMES = ("root_x", "root_y", "root_z", "root_yaw", "root_pitch", "root_roll")


def predicted_columns(prediction: str, names: Sequence[str] = BODY40_PARAM_NAMES) -> np.ndarray:
    """Which parameters a prediction moves, shape (D,) of bool: none, all, or the root's.

    Why a root-only variant: the step between two estimates is the true motion plus the
    estimates' noise (twice its variance). A joint that stands still (an arm carried along a
    run) has only noise in its step, and extrapolating it feeds the noise back: an estimate
    jitter of d drifts by ``d damping / (1 - damping)`` where the silhouettes do not pull it back.
    The root is observed by every silhouette pixel at once, so its estimates are the least
    noisy and its motion (the ~110 mm a frame of a run) the largest next to Eq. 2's std."""
    if prediction not in PREDICTIONS:
        raise ValueError(f"prediction: expected one of {list(PREDICTIONS)}, got {prediction!r}")
    names = list(names)
    if prediction == "root_velocity":
        return np.array([n in ROOT_NAMES for n in names])
    return np.full(len(names), prediction == "velocity")

DEFAULT_PREDICT_DAMPING = 0.5
"""The fraction of the last step carried into the next (a damped constant-velocity model). Below
1 because the step is the difference of two noisy estimates (twice their variance) and a motion
that stops (the end of a squat, a foot planted) would otherwise be overshot by a whole step. An
estimate's jitter ``d`` that the silhouettes do not correct drifts by ``d x damping / (1 -
damping)``: 4 d at 0.8, d at 0.5. Measured (motion suite, seeds 0-1, 8 views, GT init, rig
configs), 0.5 against 0.8: median over walk/run/jump/kick/pick_up 28 against 29 mm, and on the
sample rigs walk_stick 27.5 against 77.6 mm (an arm drifted off at 0.8), grasp 29.5 against
35.9, stick_trick 52.4 against 116.7 (README, "Motion prediction")."""


def velocity_shift(previous: np.ndarray, last: np.ndarray, damping: float, periodic: np.ndarray) -> np.ndarray:
    """The shift of a constant-velocity prediction: ``damping x (last - previous)``, shape (D,).

    Parameters
    ----------
    previous, last : ndarray of shape (D,)
        The filter's estimates of frames t-2 and t-1.
    damping : float
        In [0, 1].
    periodic : ndarray of bool, shape (D,)
        Angles without limits (body40's root yaw, pitch, roll): their difference is wrapped into
        [-pi, pi), so two estimates that name one orientation 2 pi apart (a re-initialised pose)
        predict no spin. The particle filter never wraps its state (:mod:`hoitrack_cli.tracking.apf`),
        and no body turns half a revolution in a frame, so otherwise the wrap changes nothing.
    """
    previous = np.asarray(previous, dtype=np.float64)
    last = np.asarray(last, dtype=np.float64)
    periodic = np.asarray(periodic, dtype=bool)
    if previous.shape != last.shape or previous.ndim != 1 or periodic.shape != last.shape:
        raise ValueError(f"previous {previous.shape}, last {last.shape} and periodic {periodic.shape} "
                         "must be the same (D,)")
    if not 0.0 <= damping <= 1.0:
        raise ValueError(f"damping must be in [0, 1], got {damping!r}")
    step = last - previous
    step[periodic] = (step[periodic] + np.pi) % (2.0 * np.pi) - np.pi
    return damping * step


def shift_particles(particles: np.ndarray, shift: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Particles (P, D + K) with their first D columns moved by ``shift`` (D,) and reflected into
    ``limits`` (D, 2) as Eq. 2's diffusion is (:func:`hoitrack_cli.tracking.apf.reflect_into_limits`);
    the K columns after them (the contact coordinates lambda, rho) unchanged. A new array."""
    particles = np.asarray(particles, dtype=np.float64)
    shift = np.asarray(shift, dtype=np.float64)
    dim = shift.shape[0] if shift.ndim == 1 else -1
    if dim < 0 or particles.ndim != 2 or particles.shape[1] < dim or not np.isfinite(shift).all():
        raise ValueError(f"shift must be (D,) finite values for particles (P, D + K), got {shift.shape} "
                         f"and {particles.shape}")
    out = particles.copy()
    out[:, :dim] = reflect_into_limits(particles[:, :dim] + shift, limits)
    return out
