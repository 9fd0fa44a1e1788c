"""Synthetic sequences driven by any motion-capture clip: ``motion`` and ``pick_up``.

- ``motion``: the body performs a mocap clip exactly as :func:`hoitrack_cli.io.mocap.retarget_to_body40`
  retargets it to the subject (DeepMimic ``.txt``/``.json`` or BVH ``.bvh``), resampled to the
  capture's rate when the clip's differs by more than 1 %, looped (root carried on, as ``walk_stick``
  does) when more frames are asked than a looping clip has, and moved horizontally so that the
  middle of the root's path (the centre of its bounding box) is over the volume centre. Nothing
  else is changed: frame ``k``'s joint angles and root height are the retargeted clip's frame
  ``k``, its root x, y those plus one constant shift. The stick (``stick``):

  - ``none``: no object (no object masks, no ``object`` in ``capture.yaml``);
  - ``right``: rigid in the right hand along its grip axis, the hand 350 mm from the stick's rear
    end, as in ``walk_stick`` but with the clip's arm unchanged (a clip whose arm swings the stick
    through the body is refused, naming the clip);
  - ``both``: held with both hands, 300 mm either side of its middle. The stick follows the
    clip's hands (its centre the smoothed midpoint of the two palms, its axis the smoothed
    direction from the right palm to the left, kept within 30 degrees of horizontal; moved ahead
  of the pelvis where the hands hang at the sides) and both arms
    are solved by inverse kinematics to hold it (:func:`~hoitrack_cli.synth.scenarios.follow_stick`),
    so with ``both`` the arms are *not* the clip's; trunk, head and legs are.

- ``pick_up``: the stick lies on the floor; the subject walks up to it (the DeepMimic walk),
  stops, squats, grasps it with both hands, stands up lifting it, carries it a few steps, squats
  again, puts it down, lets go and stands up. Composed from the walk and a scripted squat, since
  no clip of ``../shared/mocap/`` picks anything up. The phases take fixed fractions of the frames
  (:data:`PICK_UP_PHASES`; at least :data:`PICK_UP_MIN_FRAMES`). During the stops and squats the
  feet stay planted (the pelvis moves back as the knees go forward) and the soles stay on the
  floor (the root height is set so that the lowest body point is at z = 0). Both hands reach the
  stick during the first squat (minimum-jerk paths to their grips, by inverse kinematics) and
  hold it from the grasp frame to the release frame inclusive (``contact`` = +-300 mm there, NaN
  elsewhere); the stick rests on the floor (its centre one radius above it) before the grasp and
  after the release, rises in front of the knees and then comes to the thighs while the subject
  stands, and rides fixed in the subject's heading frame while carried. After the release the
  arms return to hanging (joint angles blended).

Pure computation (numpy) apart from reading the clip through :mod:`hoitrack_cli.io.mocap`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import euler_to_matrix
from ..models.kinematic import KinematicModel, clamp_to_limits, forward_kinematics, joint_positions
from ..models.stick import stick_pose_from_axis, stick_pose_to_matrix
from ..tracking.contact import hand_contact_points, stick_axis_points
from .scenarios import ARM_DOFS, VOLUME_CENTRE, _minimum_jerk, follow_stick, loop_walk

STICK_MODES = ("none", "right", "both")
BOTH_HANDS_HALF_GRIP_MM = 300.0
"""lambda = +300, rho = -300: where the hands hold a stick held with both (``both``, ``pick_up``)."""
RIGHT_HAND_FROM_END_MM = 350.0
"""``right``: the hand this far from the stick's rear end (as in ``walk_stick``)."""
MAX_BOTH_TILT_DEG = 30.0

PICK_UP_MIN_FRAMES = 40
PICK_UP_DEFAULT_FRAMES = 120
PICK_UP_PHASES = (("walk", 0.15), ("stop", 0.07), ("bend", 0.13), ("hold", 0.03), ("lift", 0.13),
                  ("carry", 0.17), ("stop_carrying", 0.07), ("bend_down", 0.12), ("hold_down", 0.03),
                  ("rise", 0.10))  # fmt: skip
"""``pick_up``'s phases in order, each a fraction of the frames. The grasp is the first frame of
``hold``, the release the last of ``hold_down``."""

# The squat (degrees): pelvis tilted forward, trunk bent, thighs about horizontal, knees ahead of
# the feet, soles flat; found with the default body and checked for subjects +-5 % (the grip IK
# reaches the floor stick within 0.5 mm).
SQUAT_DEG = {"root_pitch": 30.0, "torso_flex": 55.0, "head_flex": -25.0, "hip_flex": 115.0, "knee_flex": 115.0,
             "ankle_flex": 25.0, "hip_abd": 20.0}  # fmt: skip
STANCE_DEG = {"hip_abd": 2.9, "ankle_flex": 1.1, "knee_flex": 2.3, "hip_flex": 1.1}
"""The relaxed stance of :func:`~hoitrack_cli.synth.scenarios.standing_sway` (0.05, 0.02, 0.04, 0.02 rad)."""
PICK_UP_STICK_AHEAD_MM = 550.0
"""The floor stick lies this far ahead of the pelvis of the squat (in front of the toes)."""
WALK_STOPS_SHORT_MM = 80.0
"""The walk ends this much short of the squat's place (its last stride is long)."""
REACH_ABOVE_MM = 120.0
"""The reaching hands come down onto the floor stick from this far above their grips."""
REACH_FROM_SQUAT = 0.6
"""The hands start reaching for the floor stick once the squat is this deep (0 standing, 1 squatting)."""
LET_GO_BY_STANDING = 0.6
"""After the release the hands are back to hanging once the subject has stood up this much."""
HOVER_MM = 10.0
"""A free hand's path ends (or starts) this far above its grip: it touches the stick only while holding it."""
DESCENT_FROM = 0.6
"""The fraction of a reach (of its minimum-jerk progress) spent getting above the grip; the rest comes down."""
CARRY_OFFSET_MM = np.array([300.0, 0.0, 50.0])
"""Where the carried stick's centre rides, in the heading frame of the root (forward, left, up)."""


# --------------------------------------------------------------------------------------------
# motion: a clip as it is


def read_clip(path: str | Path):
    """A DeepMimic (``.txt``, ``.json``) or BVH (``.bvh``, centimetres) clip, by extension."""
    from ..io.mocap import clip_format_from_extension, read_bvh, read_deepmimic

    path = Path(path)
    if not path.is_file():
        raise InputError(f"--mocap {path}: no such file")
    kind = clip_format_from_extension(path)
    if kind == "bvh":
        return read_bvh(path)
    if kind == "deepmimic":
        return read_deepmimic(path)
    raise InputError(f"--mocap {path}: cannot tell the format from the extension {path.suffix!r} "
                     "(.txt/.json DeepMimic, .bvh BVH)")  # fmt: skip


def clip_poses(model: KinematicModel, clip, fps: float) -> np.ndarray:
    """The clip retargeted to ``model`` at ``fps``: (F, D), resampled only for a real change of rate.

    The DeepMimic clips' 30.0012 fps is 30 fps with timing jitter; resampling it would drop frames
    (as in ``walk_stick``).
    """
    from ..io.mocap import retarget_to_body40
    from ..tracking.motion import resample

    poses, _ = retarget_to_body40(clip, model)
    if clip.fps and abs(clip.fps - fps) > 0.01 * fps:
        poses = resample(poses, clip.fps, fps)
    return poses


def centre_path(poses: np.ndarray) -> np.ndarray:
    """``poses`` (F, D) with the root's horizontal path centred (bounding box) on the volume centre."""
    poses = poses.copy()
    middle = (poses[:, :2].min(axis=0) + poses[:, :2].max(axis=0)) / 2.0
    poses[:, :2] += VOLUME_CENTRE[:2] - middle
    return poses


def motion(model: KinematicModel, n: int | None, clip_path: Path, fps: float, stick: str, stick_length: float,
           stick_radius: float) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Body poses (F, D), stick poses (F, 6) or None (``stick: none``), contact (F, 2) of ``motion``."""
    if stick not in STICK_MODES:
        raise InputError(f"--stick {stick!r}: expected one of {', '.join(STICK_MODES)}")
    clip = read_clip(clip_path)
    poses = clip_poses(model, clip, fps)
    n = poses.shape[0] if n is None else int(n)
    if n > poses.shape[0]:
        if not clip.loop:
            raise InputError(f"--frames {n}: {clip_path} has {poses.shape[0]} frames at {fps:g} fps and does not "
                             "loop; ask for at most that many")
        poses = loop_walk(model, poses, n)
    poses = centre_path(poses[:n])
    contact = np.full((n, 2), np.nan)
    if stick == "none":
        return poses, None, contact
    if stick == "right":
        rho = -(stick_length / 2.0 - RIGHT_HAND_FROM_END_MM)
        points, axes = hand_contact_points(model, forward_kinematics(model, poses), "r", stick_radius)
        stick_poses = np.array([stick_pose_from_axis(c, d) for c, d in zip(points - rho * axes, axes)])
        contact[:, 1] = rho
        return poses, stick_poses, contact
    return _held_with_both_hands(model, poses, stick_length, stick_radius)


def _held_with_both_hands(model, poses, stick_length, stick_radius):
    transforms = forward_kinematics(model, poses)
    left, _ = hand_contact_points(model, transforms, "l", stick_radius)
    right, _ = hand_contact_points(model, transforms, "r", stick_radius)
    centres = _in_front(model, poses, _smooth(0.5 * (left + right)))
    axes = _smooth(left - right)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # A stick held with both hands stays near horizontal (and never flips end over end).
    limit = np.sin(np.deg2rad(MAX_BOTH_TILT_DEG))
    axes[:, 2] = np.clip(axes[:, 2], -limit, limit)
    horizontal = np.linalg.norm(axes[:, :2], axis=1, keepdims=True)
    axes[:, :2] *= np.sqrt(1.0 - axes[:, 2:] ** 2) / np.maximum(horizontal, 1e-9)
    stick_poses = np.array([stick_pose_from_axis(c, d) for c, d in zip(centres, axes)])
    contact = np.tile([BOTH_HANDS_HALF_GRIP_MM, -BOTH_HANDS_HALF_GRIP_MM], (poses.shape[0], 1))
    poses, _ = follow_stick(model, poses, stick_pose_to_matrix(stick_poses), contact, stick_length, stick_radius)
    return poses, stick_poses, contact


def _in_front(model: KinematicModel, poses: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Stick centres (F, 3) moved, where needed, to at least :data:`CARRY_OFFSET_MM` ahead of and
    above the root in its heading frame: the hands' midpoint of arms hanging at the sides lies in
    the pelvis, and a stick there would pass through the body."""
    heading = _heading_matrices(model, poses)
    local = np.einsum("fji,fj->fi", heading, centres - poses[:, :3])
    local[:, 0] = np.maximum(local[:, 0], CARRY_OFFSET_MM[0])
    local[:, 2] = np.maximum(local[:, 2], CARRY_OFFSET_MM[2])
    return poses[:, :3] + np.einsum("fij,fj->fi", heading, local)


def _smooth(values: np.ndarray, sigma: float = 3.0) -> np.ndarray:
    """Gaussian smoothing along frames (F, K), edges by reflection."""
    radius = int(3 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(values, ((radius, radius), (0, 0)), mode="reflect" if len(values) > radius else "edge")
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(values.shape[1])], axis=1)


# --------------------------------------------------------------------------------------------
# pick_up


def pick_up_phases(n: int) -> dict[str, tuple[int, int]]:
    """Phase name -> (first frame, stop frame) of a ``pick_up`` of ``n`` frames (every phase >= 1 frame)."""
    if n < PICK_UP_MIN_FRAMES:
        raise InputError(f"--frames {n}: pick_up needs at least {PICK_UP_MIN_FRAMES} frames")
    bounds = np.round(np.cumsum([0.0] + [share for _, share in PICK_UP_PHASES]) * n).astype(int)
    bounds[-1] = n
    return {name: (int(a), int(b)) for (name, _), a, b in zip(PICK_UP_PHASES, bounds[:-1], bounds[1:])}


def _ramp(n: int, phases, name: str, up: bool) -> np.ndarray:
    """Minimum-jerk 0 -> 1 (``up``) or 1 -> 0 over the phase, shape (n,): 0 (1) before it, 1 (0) after."""
    a, b = phases[name]
    u = _minimum_jerk((np.arange(n) - a + 1) / (b - a))
    return u if up else 1.0 - u


def _stance(model: KinematicModel, heading: float = 0.0) -> np.ndarray:
    pose = np.zeros(model.n_params)
    pose[model.root_rotation[0]] = heading
    for side in "lr":
        for name, value in STANCE_DEG.items():
            pose[model.param_index(f"{side}_{name}")] = np.deg2rad(value)
    return pose


def _squat(model: KinematicModel, stance: np.ndarray) -> np.ndarray:
    pose = stance.copy()
    for name, value in SQUAT_DEG.items():
        sides = ("l_", "r_") if name.split("_")[0] in ("hip", "knee", "ankle") else ("",)
        for side in sides:
            pose[model.param_index(side + name)] = np.deg2rad(value)
    return pose


def _on_the_floor(model: KinematicModel, poses: np.ndarray) -> np.ndarray:
    """``poses`` with the root height set so that each frame's lowest body point is at z = 0."""
    from ..io.mocap import lowest_points

    poses = poses.copy()
    poses[:, model.root_translation[2]] = 0.0
    poses[:, model.root_translation[2]] = -lowest_points(model, poses)
    return poses


def _feet_in_heading_frame(model: KinematicModel, poses: np.ndarray) -> np.ndarray:
    """Midpoint of the ankles relative to the root, in the root's heading frame, (F, 2)."""
    at_origin = poses.copy()
    at_origin[:, model.root_translation] = 0.0
    at_origin[:, model.root_rotation[0]] = 0.0
    points = joint_positions(model, forward_kinematics(model, at_origin))
    ankles = [model.point_index(f"{s}_ankle") for s in "lr"]
    return points[:, ankles, :2].mean(axis=1)


def _heading_matrices(model: KinematicModel, poses: np.ndarray) -> np.ndarray:
    yaw = np.zeros((poses.shape[0], 3))
    yaw[:, 0] = poses[:, model.root_rotation[0]]
    return euler_to_matrix(yaw, model.root_order)


def pick_up_body(model: KinematicModel, n: int, walk: np.ndarray) -> tuple[np.ndarray, dict]:
    """The body of ``pick_up`` without the arms' grip (arms: the walk's, blended to hanging).

    Parameters
    ----------
    walk : ndarray of shape (F, D)
        The walk (looped to ``n`` frames), heading about +x.

    Returns
    -------
    poses : ndarray of shape (F, D)
    phases : dict
        :func:`pick_up_phases`.
    """
    phases = pick_up_phases(n)
    walking, squatting = pick_up_weights(n, phases)
    stance = _stance(model)
    squat = _squat(model, stance)
    poses = np.empty((n, model.n_params))
    angles = slice(3, None)
    upright = walking[:, None] * walk[:, angles] + (1.0 - walking[:, None]) * stance[angles]
    poses[:, angles] = upright + squatting[:, None] * (squat[angles] - stance[angles])
    arms = [model.param_index(f"{s}_{name}") for s in "lr" for name in ARM_DOFS]
    poses[:, arms] = upright[:, [a - 3 for a in arms]]  # the squat does not move the arms by itself
    # The root advances as the walk does, scaled by how much it is walking; while it is not, the
    # pelvis moves so that the feet stay where they are.
    steps = np.diff(walk[:, :2], axis=0) * walking[1:, None]
    poses[:, :2] = walk[0, :2] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    still = 1.0 - walking
    feet = _feet_in_heading_frame(model, poses) - _feet_in_heading_frame(model, stance[None])
    heading = _heading_matrices(model, poses)[:, :2, :2]
    poses[:, :2] -= still[:, None] * np.einsum("fij,fj->fi", heading, feet)
    # The walk's last stride would step onto the stick: the approach ends a little short, and the
    # subject shuffles the rest of the way while squatting.
    short = WALK_STOPS_SHORT_MM * _ramp(n, phases, "bend", up=False)
    poses[:, :2] -= short[:, None] * heading[phases["bend"][0], :, 0]
    return centre_path(_on_the_floor(model, clamp_to_limits(model, poses))), phases


def pick_up_weights(n: int, phases: dict) -> tuple[np.ndarray, np.ndarray]:
    """How much the subject walks and how deep it squats, per frame, both (F,) in [0, 1]."""
    stop = _ramp(n, phases, "stop", up=False)
    walking = np.maximum(stop, _carry_ramp(n, phases) * _ramp(n, phases, "stop_carrying", up=False))
    squatting = np.maximum(_ramp(n, phases, "bend", up=True) * _ramp(n, phases, "lift", up=False),
                           _ramp(n, phases, "bend_down", up=True) * _ramp(n, phases, "rise", up=False))  # fmt: skip
    return walking, squatting


def _carry_ramp(n: int, phases) -> np.ndarray:
    """0 until the carry, then up to 1 over its first third (the walk restarting)."""
    a, b = phases["carry"]
    length = max(1, (b - a) // 3)
    return _minimum_jerk((np.arange(n) - a + 1) / length)


def pick_up_stick(model: KinematicModel, poses: np.ndarray, phases: dict, rng: np.random.Generator,
                  stick_radius: float) -> np.ndarray:
    """Stick poses (F, 6) of ``pick_up``: on the floor, lifted, carried, lowered, on the floor.

    While the subject squats or stands up holding it, the stick's place in the root's heading
    frame moves from where it lay (relative to the squatting root) to the carry
    (:data:`CARRY_OFFSET_MM`) in step with the standing up, so the hands can hold it throughout.
    """
    n = poses.shape[0]
    heading = _heading_matrices(model, poses)
    _, squatting = pick_up_weights(n, phases)
    grasp, release = phases["hold"][0], phases["hold_down"][1] - 1
    left = np.array([0.0, 1.0, 0.0])
    floor, floor_axis, floor_offset = {}, {}, {}
    for frame, yaw in zip((grasp, release), np.deg2rad(rng.uniform(-5.0, 5.0, 2))):  # how squarely it lies
        floor[frame] = poses[frame, :3] * [1, 1, 0] + heading[frame] @ [PICK_UP_STICK_AHEAD_MM, 0.0, 0.0]
        floor[frame][2] = stick_radius  # resting on the floor
        floor_axis[frame] = _turned(heading[frame] @ left, yaw)
        floor_offset[frame] = heading[frame].T @ (floor[frame] - poses[frame, :3])
    centres, axes = np.empty((n, 3)), np.empty((n, 3))
    for f in range(n):
        lying = grasp if f < phases["lift"][0] else release if f >= phases["hold_down"][0] else None
        if lying is not None:
            centres[f], axes[f] = floor[lying], floor_axis[lying]
            continue
        near = grasp if f < phases["carry"][0] else release
        u = 1.0 - squatting[f]  # 0 squatting by the stick, 1 standing (carrying)
        offset = u * CARRY_OFFSET_MM + (1.0 - u) * floor_offset[near]
        centres[f] = poses[f, :3] + heading[f] @ offset
        axes[f] = _unit(u * (heading[f] @ left) + (1.0 - u) * floor_axis[near])
    return np.array([stick_pose_from_axis(c, d) for c, d in zip(centres, axes)])


def _overhand(frame: int, side: str) -> dict:
    """The grip IK's preference: palms down onto the stick (fingers over it, not into the floor)."""
    return {"palm_towards": np.array([0.0, 0.0, -1.0])}


def _reach_path(start: np.ndarray, grip: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Hand targets (F, 3) for progress ``u`` (F, 1): towards a point above the grip, then down onto it."""
    above = grip + [0.0, 0.0, REACH_ABOVE_MM]
    first = np.clip(u / DESCENT_FROM, 0.0, 1.0)
    second = np.clip((u - DESCENT_FROM) / (1.0 - DESCENT_FROM), 0.0, 1.0)
    return np.where(u < DESCENT_FROM, start + first * (above - start), above + second * (grip - above))


def _turned(direction: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * direction[0] - s * direction[1], s * direction[0] + c * direction[1], direction[2]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def pick_up(model: KinematicModel, n: int, rng: np.random.Generator, stick_length: float, stick_radius: float,
            clip_path: Path, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body poses (F, D), stick poses (F, 6) and contact (F, 2) of ``pick_up`` (module docstring)."""
    from ..io.mocap import read_deepmimic

    cycle = clip_poses(model, read_deepmimic(clip_path), fps)
    poses, phases = pick_up_body(model, n, loop_walk(model, cycle, n))
    stick = pick_up_stick(model, poses, phases, rng, stick_radius)
    matrices = stick_pose_to_matrix(stick)
    grasp, release = phases["hold"][0], phases["hold_down"][1] - 1
    contact = np.full((n, 2), np.nan)
    contact[grasp:release + 1] = [BOTH_HANDS_HALF_GRIP_MM, -BOTH_HANDS_HALF_GRIP_MM]
    # The hands hang as the subject goes down, reach over the stick once the squat is deep
    # enough, and come down onto it (palms down) at the grasp; after the release they go up off
    # it and back to hanging while the subject stands up. The reach follows the squat's progress,
    # so that its targets stay within the arms' reach as the body moves.
    _, squatting = pick_up_weights(n, phases)
    arms = [model.param_index(f"{s}_{name}") for s in "lr" for name in ARM_DOFS]
    hanging = poses.copy()
    hanging[:, arms] = 0.0
    hanging_transforms = forward_kinematics(model, hanging)
    bend, rise = slice(phases["bend"][0], grasp), slice(release + 1, n)
    reach_in = _minimum_jerk((squatting - REACH_FROM_SQUAT) / (1.0 - REACH_FROM_SQUAT))[:, None]
    reach_out = 1.0 - _minimum_jerk((1.0 - squatting) / LET_GO_BY_STANDING)[:, None]
    reach = {}
    for k, side in enumerate("lr"):
        hang, hang_axis = hand_contact_points(model, hanging_transforms, side, stick_radius)
        targets, axes = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
        for frames, grip_frame, u in ((bend, grasp, reach_in), (rise, release, reach_out)):
            grip = stick_axis_points(matrices[grip_frame:grip_frame + 1], contact[grip_frame:grip_frame + 1, k])[0]
            grip = grip + [0.0, 0.0, HOVER_MM]  # not touching the stick on the frames it is not held
            targets[frames] = _reach_path(hang[frames], grip, u[frames])
            turned = np.clip(u[frames] / DESCENT_FROM, 0.0, 1.0)  # turned to the stick before coming down
            axes[frames] = hang_axis[frames] + turned * (matrices[grip_frame, :3, 2] - hang_axis[frames])
        reach[side] = (targets, axes)
    moving = slice(phases["bend"][0], n)  # follow_stick carries the arms on from its first frame
    poses[moving], _ = follow_stick(model, poses[moving], matrices[moving], contact[moving], stick_length,
                                    stick_radius, reach={side: (t[moving], d[moving]) for side, (t, d) in reach.items()},
                                    preferred=_overhand)  # fmt: skip
    return poses, stick, contact
