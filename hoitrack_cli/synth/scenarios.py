"""Synthetic captures with known truth: the three sequences of the CVPR paper's Section 5.

No public copy of the paper's data exists, so the project makes captures whose truth is known:

- ``walk_stick``: a person walks carrying the stick in the right hand (Section 5.1). The body
  motion is a real motion-capture walk (DeepMimic clips, retargeted exactly to body40 by
  :mod:`hoitrack_cli.io.mocap`), looped to the requested length; the right arm is bent to carry the
  stick, which is rigid in the right hand.
- ``grasp``: holding the stick in the right hand at frame 1, the left hand grasps it at frame 11,
  then the stick moves to the right by frame 31 (Section 5.2). Frames here are 0-based: the
  paper's frame 11 is index 10.
- ``stick_trick``: both hands on the stick, palms forward; the stick behind the back (frame 1),
  lifted behind the back (11), forward above the head (21), lowered in front (31); the upper arms
  end twisted about 120 degrees inwards and the forearms (wrists) about 60 degrees more
  (Section 5.3).

Beyond the paper (:mod:`hoitrack_cli.synth.motion`): ``motion`` performs any mocap clip as it
is retargeted (``--mocap CLIP``, the stick in the right hand, in both or absent), and ``pick_up``
walks up to a stick lying on the floor, squats, lifts it with both hands, carries it and puts it
down.

In ``grasp`` and ``stick_trick`` the stick follows a scripted path and the arms reach it by
inverse kinematics (:func:`solve_grip`): the palm touches the stick's surface at the contact point
with the stick along the hand's grip axis (see :mod:`hoitrack_cli.tracking.contact`), so a hand in contact
is within a fraction of a millimetre of the stick surface, and the stick never passes through
the body (checked by :func:`check_sequence`). The trunk and head sway slightly and smoothly, as
a standing person does.

The subject's dimensions differ from the tracker's defaults (:func:`default_subject`); the
capture's ``capture.yaml`` carries only a stature scale, as a lab would measure. The rig is eight
cameras on a ring around the capture volume (:func:`synthetic_rig`), 1624x1224 sensors with mild
barrel distortion, written at a reduced resolution.

Pure computation (numpy); the CLI writes the folder through :mod:`hoitrack_cli.io.capture`,
:mod:`hoitrack_cli.io.calib` and :mod:`hoitrack_cli.io.results`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.camera import Rig, camera_looking_at
from ..core.errors import InputError, SynthesisError
from ..core.geometry import euler_to_matrix, matrix_to_euler
from ..models.body import body_model, standing_height
from ..models.kinematic import KinematicModel, clamp_to_limits, forward_kinematics, joint_positions
from ..models.stick import STICK_PARAM_NAMES, stick_model, stick_pose_from_axis, stick_pose_to_matrix
from ..tracking.contact import hand_contact_points, palm_geometry, stick_axis_points, stick_body_clearance
from ..tracking.optimise import levenberg_marquardt
from .masks import ComposedMasks, NoiseConfig, compose_masks

SCENARIOS = ("walk_stick", "grasp", "stick_trick", "motion", "pick_up")
DEFAULT_FRAMES = {"walk_stick": 60, "grasp": 41, "stick_trick": 41, "pick_up": 120}
"""Frames of each scenario by default; ``motion``'s default is its clip's length at the rate."""
NATIVE_RESOLUTION = (1624, 1224)
DEFAULT_RESOLUTION = (406, 306)
VOLUME_CENTRE = np.array([0.0, 0.0, 1000.0])
# A grip solution closer than this to its target is accepted without trying other starts.
GRIP_TOLERANCE_MM = 0.5
# A sequence whose hands in contact end farther than this from the stick surface is refused.
CONTACT_TOLERANCE_MM = 3.0
ARM_DOFS = ("shoulder_flex", "shoulder_abd", "shoulder_twist", "elbow_flex", "forearm_twist", "wrist_flex",
            "clavicle_elev", "clavicle_protract")
DEFAULT_WALK_CLIP = "humanoid3d_walk.txt"


@dataclass(frozen=True)
class SynthSequence:
    """The truth of a synthetic sequence.

    Attributes
    ----------
    scenario : str
    fps : float
    subject : dict
        The subject's dimensions (``scale``, ``lengths``, ``radii``) for :func:`body_model`.
    body_poses : ndarray of shape (F, 40)
    stick_poses : ndarray of shape (F, 6), or None
        None: no object in the scene (``motion --stick none``).
    contact : ndarray of shape (F, 2)
        lambda (left hand), rho (right hand): contact coordinate along the stick axis in mm,
        NaN when that hand is not in contact.
    stick_length, stick_radius : float
        mm.
    """

    scenario: str
    fps: float
    subject: dict
    body_poses: np.ndarray
    stick_poses: np.ndarray | None
    contact: np.ndarray
    stick_length: float = 1200.0
    stick_radius: float = 15.0
    notes: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.body_poses.shape[0]

    @property
    def has_stick(self) -> bool:
        return self.stick_poses is not None


# --------------------------------------------------------------------------------------------
# The rig and the subject


def synthetic_rig(
    n_cameras: int = 8,
    resolution: tuple[int, int] = DEFAULT_RESOLUTION,
    layout_seed: int = 0,
    native_resolution: tuple[int, int] = NATIVE_RESOLUTION,
) -> Rig:
    """Cameras ``cam0..`` on a ring around the capture volume, all aimed at its centre.

    Azimuths are evenly spaced with up to 12 degrees of jitter, radii 3.6-4.4 m, heights
    0.9-2.6 m, focal length for a ~60 degree horizontal field of view on the 1624x1224 sensor,
    mild barrel distortion (k1 in [-0.12, -0.04]), then scaled to ``resolution`` (same aspect).
    """
    if n_cameras < 2:
        raise InputError(f"--cameras must be at least 2, got {n_cameras}")
    rng = np.random.default_rng(layout_seed)
    width, height = native_resolution
    scale = resolution[0] / width
    if abs(resolution[1] - round(height * scale)) > 1:
        raise InputError(f"--resolution {resolution[0]}x{resolution[1]} must keep the sensor's aspect {width}x{height}")
    cameras = {}
    for i in range(n_cameras):
        azimuth = 2.0 * np.pi * i / n_cameras + np.deg2rad(rng.uniform(-12.0, 12.0))
        radius = rng.uniform(3600.0, 4400.0)
        centre = np.array([radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(900.0, 2600.0)])
        target = VOLUME_CENTRE + rng.uniform(-100.0, 100.0, 3)
        focal = rng.uniform(1350.0, 1450.0)
        dist = (rng.uniform(-0.12, -0.04), rng.uniform(0.0, 0.06), rng.normal(0, 5e-4), rng.normal(0, 5e-4), 0.0)
        native = camera_looking_at(f"cam{i}", native_resolution, focal, centre, target, dist)
        cameras[native.name] = native.scaled(scale) if scale != 1.0 else native
    return Rig(cameras)


def default_subject(rng: np.random.Generator) -> dict:
    """A subject that differs from the tracker's defaults: 3 % taller, limbs and girths varied.

    Lengths vary by up to 5 % and radii by up to 12 %, symmetrically between the sides.
    """
    model = body_model()
    lengths, radii = {}, {}
    for name in model.segment_names:
        if name.startswith("r_"):
            continue
        length_factor = 1.0 + rng.uniform(-0.05, 0.05)
        radius_factor = 1.0 + rng.uniform(-0.12, 0.12)
        j = model.segment_index(name)
        for seg in (name, "r_" + name[2:]) if name.startswith("l_") else (name,):
            lengths[seg] = round(float(model.lengths[j] * length_factor), 1)
            if np.isfinite(model.cones[j, 2]):
                radii[seg] = [round(float(r * radius_factor), 1) for r in model.cones[j, 2:]]
    return {"scale": 1.03, "lengths": lengths, "radii": radii}


# --------------------------------------------------------------------------------------------
# Inverse kinematics for a hand holding the stick


def solve_grip(
    model: KinematicModel,
    pose: np.ndarray,
    side: str,
    target: np.ndarray,
    direction: np.ndarray,
    stick_radius: float,
    preferred: dict[str, float] | None = None,
    stick: tuple[np.ndarray, float] | None = None,
    palm_towards: np.ndarray | None = None,
    iterations: int = 80,
) -> tuple[np.ndarray, float]:
    """Arm angles that put the hand's stick-axis point on ``target`` with the stick along the palm.

    Damped least squares (Levenberg-Marquardt) over the arm's DOFs (:data:`ARM_DOFS`: shoulder,
    elbow, forearm twist, wrist and the clavicle's two) of one side, with numerical
    Jacobians from batched forward kinematics and the joint limits enforced by clipping. The
    residual is the position error (mm); ``200 mm x (palm normal . direction)``, which keeps the
    stick in the palm's tangent plane (so it touches the hand cone instead of cutting through it;
    the paper's contact leaves the orientation free otherwise); and a weak pull towards
    ``preferred`` angles (radians) and, optionally, towards a palm facing ``palm_towards`` (a
    world direction), which fix the arm's redundant swivel. Given ``stick``
    (its 4x4 transform and length), the upper arm and forearm are also pushed out of the stick
    (a penalty on clearance below 5 mm). It starts from ``pose`` and from a few canonical arm
    poses, and keeps the best solution.

    Returns
    -------
    pose : ndarray of shape (D,)
    error : float
        Remaining position error, mm.
    """
    preferred = preferred or {}
    dofs = np.array([model.param_index(f"{side}_{name}") for name in ARM_DOFS])
    pref_idx = np.array([model.param_index(name) for name in preferred], dtype=np.int64)
    pref_val = np.array(list(preferred.values()), dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    segment, _, normal = palm_geometry(model, side)

    arm = np.array([model.segment_index(f"{side}_{name}") for name in ("upperarm", "forearm")])

    def residuals(poses: np.ndarray, preference: float = 30.0) -> np.ndarray:
        transforms = forward_kinematics(model, poses)
        points, _ = hand_contact_points(model, transforms, side, stick_radius)
        palm_normal = transforms[:, segment, :3, :3] @ normal
        res = [points - target, 200.0 * (palm_normal @ direction)[:, None]]
        if pref_idx.size:  # mm per radian: a soft preference, dropped in the final polish
            res.append(preference * (poses[:, pref_idx] - pref_val))
        if palm_towards is not None:
            res.append(preference * 2.0 * (1.0 - palm_normal @ palm_towards)[:, None])
        if stick is not None:
            matrices = np.broadcast_to(stick[0], (poses.shape[0], 4, 4))
            gap = stick_body_clearance(transforms[:, arm], model.cones[arm], matrices, stick[1], stick_radius)
            res.append(3.0 * np.maximum(0.0, 5.0 - gap))
        return np.concatenate(res, axis=1)

    def exact(poses: np.ndarray) -> np.ndarray:
        return residuals(poses, preference=0.0)

    best, best_error = pose, np.inf
    for start in _grip_starts(model, pose, dofs):
        # The preference chooses the swivel; a polish without it makes the grip itself exact.
        candidate, _ = _levenberg_marquardt(model, start, dofs, residuals, iterations)
        candidate, _ = _levenberg_marquardt(model, candidate, dofs, exact, iterations)
        error = float(np.linalg.norm(exact(candidate[None])[0, :3]))
        if error < best_error:
            best, best_error = candidate, error
        if best_error < GRIP_TOLERANCE_MM:
            break
    return best, best_error


# Canonical arm starts (degrees: shoulder flex, abd, twist, elbow flex, forearm twist, wrist flex;
# the clavicle at rest) tried when continuing from the previous frame does not reach the target.
_ARM_STARTS = ((30, 10, 0, 60, 0, 0), (-40, 30, 40, 30, 30, 0), (150, 30, 60, 30, 30, 0),
               (90, 60, 90, 40, 60, 0), (20, 60, 100, 30, 60, 20))


def _grip_starts(model: KinematicModel, pose: np.ndarray, dofs: np.ndarray):
    yield clamp_to_limits(model, np.asarray(pose, dtype=np.float64)[None])[0]
    for angles in _ARM_STARTS:
        start = np.array(pose, dtype=np.float64)
        start[dofs[:len(angles)]] = np.deg2rad(angles)
        start[dofs[len(angles):]] = 0.0
        yield clamp_to_limits(model, start[None])[0]


def _levenberg_marquardt(model, pose, dofs, residuals, iterations) -> tuple[np.ndarray, float]:
    # The plain clipped step (no active set): the sequences in sample_data/ were made with it.
    result = levenberg_marquardt(residuals, pose, dofs, model.limits[:, 0], model.limits[:, 1], iterations,
                                 active_set=False)
    return result.x, result.cost


# --------------------------------------------------------------------------------------------
# The scenarios


def _smooth_noise(rng: np.random.Generator, n: int, scale: float, smoothness: float = 8.0) -> np.ndarray:
    """Smooth zero-mean noise of standard deviation ``scale`` over ``n`` frames (Gaussian filtered).

    Normalised by the filter's own gain (the std of filtered unit white noise), not by the sample's
    spread, so it is well defined for any ``n``, one frame included.
    """
    raw = rng.normal(0.0, 1.0, n + 40)
    kernel = np.exp(-0.5 * (np.arange(-20, 21) / smoothness) ** 2)
    kernel /= np.sqrt(np.sum(kernel**2))  # unit gain for white noise
    return scale * np.convolve(raw, kernel, mode="same")[20:20 + n]


def standing_sway(model: KinematicModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """A person standing still: the root at the volume centre facing +x, trunk and head swaying.

    Returns
    -------
    ndarray of shape (F, D)
    """
    poses = np.zeros((n, model.n_params))
    poses[:, model.root_translation[2]] = standing_height(model)
    for name, scale in (("torso_flex", 0.02), ("torso_lateral", 0.015), ("torso_twist", 0.02),
                        ("head_flex", 0.03), ("head_twist", 0.04), ("root_yaw", 0.015)):
        poses[:, model.param_index(name)] += _smooth_noise(rng, n, scale)
    for side in "lr":  # a relaxed stance: feet slightly apart, knees soft
        poses[:, model.param_index(f"{side}_hip_abd")] = 0.05
        poses[:, model.param_index(f"{side}_ankle_flex")] = 0.02
        poses[:, model.param_index(f"{side}_knee_flex")] = 0.04
        poses[:, model.param_index(f"{side}_hip_flex")] = 0.02
    return poses


def _minimum_jerk(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def _keyframe_path(keys: dict[int, np.ndarray], n: int) -> np.ndarray:
    """Smooth interpolation through keyframes (Catmull-Rom in the frame index), shape (n, 3)."""
    frames = np.array(sorted(keys))
    values = np.array([keys[f] for f in frames], dtype=np.float64)
    out = np.empty((n, values.shape[1]))
    for i in range(n):
        k = int(np.clip(np.searchsorted(frames, i, side="right") - 1, 0, len(frames) - 2))
        f0, f1 = frames[k], frames[k + 1]
        u = np.clip((i - f0) / (f1 - f0), 0.0, 1.0)
        p0 = values[max(k - 1, 0)]
        p1, p2 = values[k], values[k + 1]
        p3 = values[min(k + 2, len(frames) - 1)]
        out[i] = 0.5 * ((2 * p1) + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2 + (-p0 + 3 * p1 - 3 * p2 + p3) * u**3)
    return out


def follow_stick(
    model: KinematicModel,
    poses: np.ndarray,
    matrices: np.ndarray,
    contact: np.ndarray,
    stick_length: float,
    stick_radius: float,
    reach: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    preferred=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve both arms frame by frame so the hands in contact hold the stick.

    Parameters
    ----------
    poses : ndarray of shape (F, D)
        Body poses; the arm angles are the starting guesses of the first frame.
    matrices : ndarray of shape (F, 4, 4)
        Stick transforms.
    contact : ndarray of shape (F, 2)
        lambda, rho (mm) or NaN.
    reach : dict, optional
        side -> (targets (F, 3), directions (F, 3)): where a hand *not* in contact reaches
        (NaN rows: the arm keeps its angles).
    preferred : callable, optional
        ``preferred(frame, side) -> dict`` of soft angle preferences for :func:`solve_grip`
        (radians by parameter name), plus optionally ``"palm_towards"``: a world direction.

    Returns
    -------
    poses : ndarray of shape (F, D)
    errors : ndarray of shape (F, 2)
        Remaining position error of each constrained hand (mm; NaN where unconstrained).
    """
    poses = poses.copy()
    errors = np.full((poses.shape[0], 2), np.nan)
    reach = reach or {}
    for f in range(poses.shape[0]):
        if f > 0:  # start from the previous frame's arms: smooth motion, fast convergence
            for side in "lr":
                arm = [model.param_index(f"{side}_{name}") for name in ARM_DOFS]
                poses[f, arm] = poses[f - 1, arm]
        for k, side in enumerate("lr"):
            if np.isfinite(contact[f, k]):
                target = stick_axis_points(matrices[f:f + 1], contact[f:f + 1, k])[0]
                direction = matrices[f, :3, 2]
            elif side in reach and np.all(np.isfinite(reach[side][0][f])):
                target, direction = reach[side][0][f], reach[side][1][f]
            else:
                continue
            prefs = dict(preferred(f, side)) if preferred else {}
            palm = prefs.pop("palm_towards", None)
            poses[f], errors[f, k] = solve_grip(model, poses[f], side, target, direction, stick_radius, prefs,
                                                stick=(matrices[f], stick_length), palm_towards=palm)
    return poses, errors


def _set_arms(model: KinematicModel, poses: np.ndarray, side: str, **angles_deg: float) -> None:
    for name, value in angles_deg.items():
        poses[:, model.param_index(f"{side}_{name}")] = np.deg2rad(value)


def grasp(model: KinematicModel, n: int, rng: np.random.Generator, stick_length: float, stick_radius: float,
          grasp_frame: int = 10, moved_by: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right hand holds the stick; the left reaches and grasps at ``grasp_frame``; the stick moves right.

    Returns body poses (F, D), stick poses (F, 6) and contact (F, 2).
    """
    poses = standing_sway(model, n, rng)
    _set_arms(model, poses, "r", shoulder_flex=25, elbow_flex=70, shoulder_abd=8)
    _set_arms(model, poses, "l", shoulder_abd=6, elbow_flex=10)
    # The stick horizontal in front of the belly along the subject's left-right axis; from the
    # grasp on it moves to the subject's right (-y), turning a little, and the trunk turns with
    # it (as a person does, which keeps the left hand within reach for any subject).
    travel = _minimum_jerk((np.arange(n) - grasp_frame) / (moved_by - grasp_frame))
    poses[:, model.param_index("torso_twist")] += np.deg2rad(-10.0) * travel
    start, end = np.array([400.0, 40.0, 1000.0]), np.array([390.0, -260.0, 1050.0])
    centres = start + travel[:, None] * (end - start)
    yaw = np.deg2rad(-15.0) * travel
    directions = np.stack([-np.sin(yaw), np.cos(yaw), np.full(n, 0.05)], axis=1)
    stick = np.array([stick_pose_from_axis(c, d) for c, d in zip(centres, directions)])
    matrices = stick_pose_to_matrix(stick)
    contact = np.full((n, 2), np.nan)
    contact[:, 1] = -230.0  # rho: the right hand on the right part of the stick
    contact[grasp_frame:, 0] = 230.0  # lambda: the left hand from the grasp on
    # Before the grasp the left hand travels from where it hangs to its grip (minimum jerk).
    reach_start = max(0, grasp_frame - 8)
    hang, hang_axis = hand_contact_points(model, forward_kinematics(model, poses[:1]), "l", stick_radius)
    grip = stick_axis_points(matrices[grasp_frame:grasp_frame + 1], np.array([230.0]))[0]
    u = _minimum_jerk((np.arange(n) - reach_start) / (grasp_frame - reach_start))[:, None]
    targets = hang + u * (grip - hang)
    axes = hang_axis + u * (matrices[grasp_frame, :3, 2] - hang_axis)
    targets[:reach_start] = np.nan
    poses, _ = follow_stick(model, poses, matrices, contact, stick_length, stick_radius, reach={"l": (targets, axes)})
    return poses, stick, contact


def stick_trick(model: KinematicModel, n: int, rng: np.random.Generator, stick_length: float,
                stick_radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both hands on the stick: behind the back (0), lifted (10), above the head (20), in front (30)."""
    poses = standing_sway(model, n, rng)
    _set_arms(model, poses, "l", shoulder_flex=-35, shoulder_abd=25, elbow_flex=10)
    _set_arms(model, poses, "r", shoulder_flex=-35, shoulder_abd=25, elbow_flex=10)
    keys = {
        0: np.array([-200.0, 0.0, 960.0]),
        10: np.array([-330.0, 0.0, 1250.0]),
        15: np.array([-260.0, 0.0, 1720.0]),
        20: np.array([20.0, 0.0, 1950.0]),
        25: np.array([330.0, 0.0, 1650.0]),
        30: np.array([420.0, 0.0, 1150.0]),
        max(n - 1, 31): np.array([400.0, 0.0, 1000.0]),
    }
    centres = _keyframe_path(keys, n)
    stick = np.array([stick_pose_from_axis(c, [0.0, 1.0, 0.0]) for c in centres])
    matrices = stick_pose_to_matrix(stick)
    contact = np.full((n, 2), np.nan)
    contact[:, 0], contact[:, 1] = 430.0, -430.0  # a wide grip, one hand each side

    # The twist the paper describes, built up towards the end: upper arms ~120 deg inwards,
    # forearms ~60 deg more (a soft preference; the grip constraint decides the rest).
    # Palms forward while the stick is behind the back (the grip from behind).
    def twist(frame: int, side: str) -> dict:
        u = float(_minimum_jerk(np.array((frame - 12) / 18.0)))
        prefs = {f"{side}_shoulder_twist": np.deg2rad(120.0) * u, f"{side}_forearm_twist": np.deg2rad(60.0) * u}
        if frame <= 10:
            prefs["palm_towards"] = np.array([1.0, 0.0, 0.0])
        return prefs

    poses, _ = follow_stick(model, poses, matrices, contact, stick_length, stick_radius, preferred=twist)
    return poses, stick, contact


def walk_stick(model: KinematicModel, n: int, rng: np.random.Generator, stick_length: float,
               stick_radius: float, clip_path: Path, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A motion-capture walk carrying the stick in the right hand (rigidly held)."""
    from ..io.mocap import read_deepmimic, retarget_to_body40
    from ..tracking.motion import resample

    clip = read_deepmimic(clip_path)
    cycle, _ = retarget_to_body40(clip, model)
    # Resample only for a real change of rate: the clips' 30.0012 fps is 30 fps with timing
    # jitter, and resampling it would drop a frame from every cycle.
    if clip.fps and abs(clip.fps - fps) > 0.01 * fps:
        cycle = resample(cycle, clip.fps, fps)
    poses = loop_walk(model, cycle, n)
    # Carry the stick: the right elbow bent, the arm a little out from the side, the swing damped.
    flex = model.param_index("r_shoulder_flex")
    poses[:, flex] = 0.4 * poses[:, flex] + np.deg2rad(8.0)
    poses[:, model.param_index("r_shoulder_abd")] += np.deg2rad(12.0)
    poses[:, model.param_index("r_elbow_flex")] += np.deg2rad(55.0)
    poses[:, model.param_index("r_wrist_flex")] = np.deg2rad(-20.0)
    poses = clamp_to_limits(model, poses)
    # The stick rides in the right hand along the grip axis, the hand 350 mm from its rear end.
    rho = -(stick_length / 2.0 - 350.0)
    points, axes = hand_contact_points(model, forward_kinematics(model, poses), "r", stick_radius)
    centres = points - rho * axes
    stick = np.array([stick_pose_from_axis(c, d) for c, d in zip(centres, axes)])
    contact = np.full((n, 2), np.nan)
    contact[:, 1] = rho
    return poses, stick, contact


def loop_walk(model: KinematicModel, cycle: np.ndarray, n: int) -> np.ndarray:
    """Repeat a walk cycle to ``n`` frames, carrying the root on, and centre the path on the volume.

    The clip's last frame repeats its first (DeepMimic's looping clips), so each cycle adds the
    displacement and heading change from first to last frame.
    """
    step = cycle[:-1]
    start_rot = euler_to_matrix(cycle[0, 3:6], model.root_order)
    end_rot = euler_to_matrix(cycle[-1, 3:6], model.root_order)
    turn = end_rot @ start_rot.T  # heading change per cycle, applied about the cycle's start
    shift = cycle[-1, :3] - cycle[0, :3]
    frames, rotation, offset = [], np.eye(3), np.zeros(3)
    while sum(len(f) for f in frames) < n:
        block = step.copy()
        block[:, :3] = (block[:, :3] - cycle[0, :3]) @ rotation.T + cycle[0, :3] + offset
        rots = rotation @ euler_to_matrix(step[:, 3:6], model.root_order)
        block[:, 3:6] = matrix_to_euler(rots, model.root_order)
        frames.append(block)
        offset = offset + rotation @ shift
        rotation = turn @ rotation
    poses = np.concatenate(frames)[:n]
    # Walk through the middle of the volume: the path's midpoint at the centre's x, y.
    middle = (poses[0, :2] + poses[-1, :2]) / 2.0
    poses[:, :2] += VOLUME_CENTRE[:2] - middle
    return poses


# --------------------------------------------------------------------------------------------
# Checks


def check_sequence(model: KinematicModel, sequence: SynthSequence) -> dict:
    """Contact and interpenetration figures of a sequence (the tests' and the CLI's sanity check).

    Returns
    -------
    dict
        ``contact_surface_error_mm``: per hand the largest distance, over frames in contact,
        between the palm centre and the stick surface; ``min_clearance_mm``: the smallest
        stick-body clearance over frames, hands in contact excluded (they touch by design);
        without a stick ``{}`` and None.
    """
    transforms = forward_kinematics(model, sequence.body_poses)
    if not sequence.has_stick:
        return {"contact_surface_error_mm": {}, "min_clearance_mm": None}
    matrices = stick_pose_to_matrix(sequence.stick_poses)
    rendered = model.rendered
    clearance = stick_body_clearance(transforms[:, rendered], model.cones[rendered], matrices,
                                     sequence.stick_length, sequence.stick_radius)
    out = {"contact_surface_error_mm": {}, "min_clearance_mm": np.inf}
    excluded = np.zeros(clearance.shape, dtype=bool)
    for k, side in enumerate("lr"):
        in_contact = np.isfinite(sequence.contact[:, k])
        points, _ = hand_contact_points(model, transforms, side, sequence.stick_radius)
        target = stick_axis_points(matrices, np.nan_to_num(sequence.contact[:, k]))
        error = np.linalg.norm(points - target, axis=1)
        out["contact_surface_error_mm"][side] = float(error[in_contact].max()) if in_contact.any() else 0.0
        hand = list(rendered).index(model.segment_index(f"{side}_hand"))
        excluded[in_contact, hand] = True
    out["min_clearance_mm"] = float(np.min(np.where(excluded, np.inf, clearance)))
    return out


# --------------------------------------------------------------------------------------------
# Putting a sequence together


def find_walk_clip(explicit: str | Path | None = None) -> Path:
    """The motion-capture walk that drives ``walk_stick``.

    ``explicit`` if given; otherwise ``shared/mocap/deepmimic/humanoid3d_walk.txt`` beside the
    working directory or beside this source tree (the project's shared folder). Never a silent
    substitute: without a clip ``walk_stick`` is refused with a message naming ``--mocap``.
    """
    if explicit is not None:
        path = Path(explicit)
        if not path.is_file():
            raise InputError(f"--mocap {path}: no such file")
        return path
    candidates = [Path.cwd() / ".." / "shared", Path.cwd() / "shared", Path(__file__).resolve().parents[2] / "shared"]
    for root in candidates:
        path = root / "mocap" / "deepmimic" / DEFAULT_WALK_CLIP
        if path.is_file():
            return path.resolve()
    raise InputError(
        f"walk_stick needs a motion-capture walk clip (DeepMimic format); none found at "
        f"../shared/mocap/deepmimic/{DEFAULT_WALK_CLIP}: pass --mocap PATH"
    )


def make_sequence(
    scenario: str,
    *,
    frames: int | None = None,
    fps: float = 30.0,
    seed: int = 0,
    subject: dict | None = None,
    stick_length: float = 1200.0,
    stick_radius: float = 15.0,
    mocap: str | Path | None = None,
    stick: str = "right",
) -> SynthSequence:
    """Generate the truth of one scenario.

    Parameters
    ----------
    scenario : one of SCENARIOS
    frames : int, optional
        Defaults to :data:`DEFAULT_FRAMES`; ``grasp`` needs at least 31, ``stick_trick`` 31,
        ``walk_stick`` 2.
    fps : float
        15 or 30 like the paper's rig (any positive rate works); scripted motions keep their
        frame timing (the paper's frames 11, 21, 31), the walk is resampled to real time.
    seed : int
        Seeds the subject (unless given), the sway, and nothing else here.
    mocap : path, optional
        The clip: ``walk_stick``'s and ``pick_up``'s walk (default: :func:`find_walk_clip`);
        ``motion``'s clip (required).
    stick : {'right', 'both', 'none'}
        ``motion`` only: how the stick is held (:mod:`hoitrack_cli.synth.motion`).
    """
    if scenario not in SCENARIOS:
        raise InputError(f"unknown scenario {scenario!r}: choose from {', '.join(SCENARIOS)}")
    if scenario == "motion" and mocap is None:
        raise InputError("motion: give the clip to perform with --mocap CLIP (DeepMimic .txt/.json or BVH .bvh)")
    n = (None if scenario == "motion" else DEFAULT_FRAMES[scenario]) if frames is None else int(frames)
    minimum = {"walk_stick": 2, "grasp": 31, "stick_trick": 31, "motion": 2, "pick_up": 40}[scenario]
    if n is not None and n < minimum:
        raise InputError(f"--frames {n}: {scenario} needs at least {minimum} frames")
    if not fps > 0:
        raise InputError(f"--fps must be positive, got {fps}")
    rng = np.random.default_rng(seed)
    subject = default_subject(rng) if subject is None else subject
    model = body_model(subject)
    if scenario in ("motion", "pick_up"):
        from .motion import motion, pick_up

    if scenario == "walk_stick":
        poses, stick_poses, contact = walk_stick(model, n, rng, stick_length, stick_radius, find_walk_clip(mocap), fps)
    elif scenario == "grasp":
        poses, stick_poses, contact = grasp(model, n, rng, stick_length, stick_radius)
    elif scenario == "stick_trick":
        poses, stick_poses, contact = stick_trick(model, n, rng, stick_length, stick_radius)
    elif scenario == "pick_up":
        poses, stick_poses, contact = pick_up(model, n, rng, stick_length, stick_radius, find_walk_clip(mocap), fps)
    else:
        poses, stick_poses, contact = motion(model, n, Path(mocap), fps, stick, stick_length, stick_radius)
    sequence = SynthSequence(scenario, float(fps), subject, poses, stick_poses, contact, stick_length, stick_radius)
    _require_valid(model, sequence)
    return sequence


def _require_valid(model: KinematicModel, sequence: SynthSequence) -> None:
    """Refuse a sequence whose hands do not hold the stick or whose stick cuts the body."""
    if not sequence.has_stick:
        return
    checks = check_sequence(model, sequence)
    worst = max(checks["contact_surface_error_mm"].items(), key=lambda item: item[1])
    if worst[1] > CONTACT_TOLERANCE_MM:
        raise SynthesisError(
            f"{sequence.scenario}: the {'left' if worst[0] == 'l' else 'right'} hand ends {worst[1]:.1f} mm from "
            f"the stick surface (tolerance {CONTACT_TOLERANCE_MM} mm): the subject cannot reach the scripted "
            f"stick; try another --seed or --subject"
        )
    if checks["min_clearance_mm"] < 0.0:
        hint = "; try --stick both or --stick none" if sequence.scenario == "motion" else ""
        raise SynthesisError(f"{sequence.scenario}: the stick passes {-checks['min_clearance_mm']:.1f} mm into the "
                             f"body{hint}")


# --------------------------------------------------------------------------------------------
# Masks and ground truth of a sequence


def render_frame(
    sequence: SynthSequence,
    rig: Rig,
    frame: int,
    noise: NoiseConfig,
    seed: int,
    model: KinematicModel | None = None,
) -> dict[str, ComposedMasks]:
    """The masks of every view of one frame, ray-cast exactly and then degraded by ``noise``.

    The random stream of frame ``f`` is ``default_rng([seed, f])``: frames are independent, so a
    capture is reproducible frame by frame whatever order they are made in.
    """
    model = model or body_model(sequence.subject)
    transforms = forward_kinematics(model, sequence.body_poses[frame:frame + 1])
    body = transforms[0, model.rendered]
    points = joint_positions(model, transforms)[0]
    feet = np.array([(points[model.point_index(f"{s}_ankle")] + points[model.point_index(f"{s}_toe")])[:2] / 2.0
                     for s in "lr"])
    if sequence.has_stick:
        matrix = stick_pose_to_matrix(sequence.stick_poses[frame])[None]
        cones = stick_model(sequence.stick_length, sequence.stick_radius).cones
    else:
        matrix, cones = np.zeros((0, 4, 4)), np.zeros((0, 4))
    rng = np.random.default_rng([seed, frame])
    return {
        camera.name: compose_masks(camera, body, model.cones[model.rendered], matrix, cones, feet, noise, rng)
        for camera in rig
    }


def groundtruth_arrays(sequence: SynthSequence) -> dict:
    """Keyword arguments of :func:`hoitrack_cli.io.results.write_groundtruth` for a sequence."""
    model = body_model(sequence.subject)
    transforms = forward_kinematics(model, sequence.body_poses)
    stick = sequence.has_stick
    return {
        "frames": np.arange(sequence.n_frames),
        "human_pose": sequence.body_poses,
        "param_names": model.param_names,
        "joints": joint_positions(model, transforms),
        "joint_names": model.point_names,
        "object_pose": sequence.stick_poses,
        "object_param_names": STICK_PARAM_NAMES if stick else None,
        "object_matrix": stick_pose_to_matrix(sequence.stick_poses) if stick else None,
        "contact": sequence.contact,
    }
