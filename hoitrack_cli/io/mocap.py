"""Motion-capture clips: DeepMimic and BVH readers, retargeting to body40, motion statistics.

This module reads files (like ``capture`` and ``calib/``), but only through the two reader
functions; everything else is pure numpy. It exists to learn the diagonal motion covariance of
the paper (Sec. 3.1, "learned from motion capture data") and to drive synthetic captures with real
human motion.

Conventions
-----------
- Output units are **millimetres**, angles radians; the world frame is the hoitrack one:
  right-handed, **Z up**, ground plane z = 0 (where the source has a ground).
- Y-up sources are turned into Z-up by one fixed rotation, :data:`Y_UP_TO_Z_UP`, a rotation of
  +90 degrees about x: ``(x, y, z) -> (x, -z, y)``. It keeps x and maps the source's up (+y) to
  +z. For DeepMimic (x forward, y up, z to the subject's right) this gives x forward, y to the
  subject's LEFT, z up: exactly body40's root axes.
- The whole skeleton is converted, not just the points: offsets become ``C @ o`` and every local
  rotation ``C @ R @ C.T`` (``C`` = :data:`Y_UP_TO_Z_UP`), so forward kinematics of the converted
  skeleton reproduces the source's joint positions rotated by ``C``, and at the rest pose (every
  local rotation the identity) all segment frames are aligned with the Z-up world axes.
- :class:`MocapClip` rotations are *local*: ``rotations[f, j]`` maps joint ``j``'s frame to its
  parent's; for the root it maps the root frame to the world. World rotations are their products
  along the tree (:func:`world_rotations`).

Formats
-------
DeepMimic (``read_deepmimic``): JSON ``{"Loop": ..., "Frames": [[dt, root xyz, root quat wxyz,
chest q, neck q, r_hip q, r_knee theta, r_ankle q, r_shoulder q, r_elbow theta, l_hip q, l_knee
theta, l_ankle q, l_shoulder q, l_elbow theta], ...]}``, Y up, metres, quaternions wxyz local to
the parent; the skeleton comes from ``humanoid.urdf`` (joint origins, types and hinge axes, all
offsets multiplied by a global scaling of 0.25). The frame layout is derived from the URDF's joint
order (spherical 4 numbers, revolute 1, fixed 0), which for ``humanoid.urdf`` is the list above.
``dt`` of frame k is the time to frame k + 1 (the last one is often 0).

BVH (``read_bvh``): HIERARCHY (ROOT/JOINT/End Site, OFFSET, CHANNELS with the six channel names in
any order and any subset), then MOTION (``Frames:``, ``Frame Time:``, one line per frame).
Rotation channels are degrees, composed in the order they are listed, intrinsically:
``CHANNELS 3 Zrotation Xrotation Yrotation`` means ``R = Rz @ Rx @ Ry`` (parent <- joint).
Position channels *replace* the corresponding OFFSET component (the usual reading: a root whose
offset is zero, or exporters that write offset + motion into every joint's position channels).
An End Site becomes a joint named ``<parent>_end`` with no channels.

Retargeting to body40
---------------------
Each body40 segment is driven by one mocap joint (matched by name, :data:`BODY40_NAME_TABLE`).
With ``G_j`` the mocap segment's world rotation, the body40 segment should have the world
rotation ``G_j @ M_j``, where ``M_j`` is the fixed rest-frame change: the body40 zero-pose frame of
the segment (``F_j``, its frame in root axes) turned to face the mocap skeleton's rest heading (from
its hip line) and then by the shortest rotation that takes body40's rest bone direction onto the
mocap skeleton's rest bone direction. For DeepMimic the rest pose is body40's zero pose (standing,
arms hanging, feet forward, all link frames aligned with the root's) so ``M_j = F_j``; a T-posed
BVH gets its arms' 90 degrees here. Then, segment by segment in tree order, the body40 joint
rotation is ``(B_parent @ rest_j).T @ G_j @ M_j`` relative to the *achieved* (clamped) parent
``B_parent``, decomposed in the segment's DOF order and signs:

- three DOFs: intrinsic Euler angles in the DOF order (e.g. shoulder flex y, abduction x, twist z:
  order ``"yxz"``), signs from the spec's mirrored axes; of the two Euler solutions the one closer
  to the joint limits is kept;
- two DOFs without a twist about the segment axis (ankle flex + adduction): the Euler
  decomposition with the twist dropped, which keeps the segment's direction exactly;
- a hinge (knee; elbow, whose forearm twist is set to 0 since DeepMimic's elbow is a hinge): the
  angle about the hinge axis that best points the segment along the target direction;

then clamped to the limits. Mocap joints with no rotational DOF (DeepMimic's fixed wrists) drive
nothing; body40 DOFs without a source (clavicles, wrists for DeepMimic) are 0. The root
translation is the midpoint of the mocap hips (body40's root), and the ground is put at z = 0 from
the retargeted body's own lowest points (:data:`GROUND_PERCENTILE`).
"""

from __future__ import annotations

import json
import logging
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import axis_angle_to_matrix, axis_rotation_matrix, euler_to_matrix, matrix_to_euler
from ..models.body import body_model
from ..models.kinematic import KinematicModel, forward_kinematics, joint_positions

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation taking Y-up coordinates to Z-up ones: +90 degrees about x, ``(x, y, z) -> (x, -z, y)``."""

DEEPMIMIC_SCALE = 0.25
"""Global scaling of ``humanoid.urdf`` used by the DeepMimic clips."""

UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
"""Length units a reader accepts, in millimetres."""

GROUND_PERCENTILE = 10.0
"""Percentile (over frames) of the retargeted body's per-frame lowest point that is put at z = 0.

A low percentile rather than the minimum (one bad frame) or the median (a jump or a flip is in the
air for many frames); in walking the per-frame lowest point is the stance foot and varies by a few
mm only."""

_QUAT_NORM_TOL = 1e-3  # quaternions further than this from unit norm are logged (file round-off is ~1e-6)
_QUAT_MIN_NORM = 1e-6  # below this a quaternion has no direction: an error

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MocapClip:
    """A motion-capture clip on a kinematic tree, in hoitrack units and axes.

    Attributes
    ----------
    names : tuple of str, length J
        Joint names, parents before children.
    parents : ndarray of int, shape (J,)
        Parent joint index, -1 for the root.
    offsets : ndarray of shape (J, 3)
        Rest offset of each joint from its parent, mm, in the parent's frame (root: its rest
        position).
    rotation_dofs : ndarray of int, shape (J,)
        Rotational degrees of freedom of each joint in the source (3 spherical, 1 hinge, 0 fixed or
        end site; for BVH the number of rotation channels).
    rotations : ndarray of shape (F, J, 3, 3)
        Local rotations (parent <- joint); the root's maps its frame to the world.
    positions : ndarray of shape (F, J, 3)
        World joint positions, mm, Z up.
    dt : float
        Typical frame interval, s (the median of the source's intervals).
    times : ndarray of shape (F,)
        Time of each frame from the first, s.
    source : str
        The file the clip was read from.
    format : str
        ``"deepmimic"`` or ``"bvh"``.
    loop : bool
        Whether the source marks the clip as a loop (DeepMimic ``"Loop": "wrap"``).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rotation_dofs: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    dt: float
    times: np.ndarray
    source: str = ""
    format: str = ""
    loop: bool = False

    def __post_init__(self):
        n_joints, n_frames = len(self.names), np.shape(self.positions)[0]
        parents = np.asarray(self.parents)
        if parents.shape != (n_joints,) or np.any(parents >= np.arange(n_joints)) or np.sum(parents < 0) != 1:
            raise ValueError(f"Invalid parents {parents}: expected ({n_joints},), one root, parents before children.")
        if parents[0] >= 0:
            raise ValueError("The root must be the first joint.")
        for name, value, shape in (
            ("offsets", self.offsets, (n_joints, 3)),
            ("rotation_dofs", self.rotation_dofs, (n_joints,)),
            ("rotations", self.rotations, (n_frames, n_joints, 3, 3)),
            ("positions", self.positions, (n_frames, n_joints, 3)),
            ("times", self.times, (n_frames,)),
        ):
            if np.shape(value) != shape:
                raise ValueError(f"Invalid {name} shape {np.shape(value)}: expected {shape}.")
        if n_frames < 1 or not self.dt > 0:
            raise ValueError(f"A clip needs at least one frame and dt > 0, got {n_frames} frames, dt={self.dt!r}.")

    @property
    def fps(self) -> float:
        return 1.0 / self.dt

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"clip {self.source!r} has no joint {name!r}") from None

    def rest_positions(self) -> np.ndarray:
        """Joint positions at the rest pose (every rotation the identity), mm, shape (J, 3)."""
        rest = np.zeros((self.n_joints, 3))
        for j, p in enumerate(self.parents):
            rest[j] = self.offsets[j] if p < 0 else rest[p] + self.offsets[j]
        return rest


def world_rotations(clip: MocapClip) -> np.ndarray:
    """Segment-to-world rotations of a clip, shape (F, J, 3, 3)."""
    out = np.empty_like(clip.rotations)
    for j, p in enumerate(clip.parents):
        out[:, j] = clip.rotations[:, j] if p < 0 else out[:, p] @ clip.rotations[:, j]
    return out


def _forward(parents, rotations, translations) -> np.ndarray:
    """World positions from local rotations (F, J, 3, 3) and translations (F, J, 3) -> (F, J, 3)."""
    n_frames, n_joints = rotations.shape[:2]
    world = np.empty_like(rotations)
    pos = np.empty((n_frames, n_joints, 3))
    for j, p in enumerate(parents):
        if p < 0:
            world[:, j] = rotations[:, j]
            pos[:, j] = translations[:, j]
        else:
            world[:, j] = world[:, p] @ rotations[:, j]
            pos[:, j] = pos[:, p] + np.einsum("fab,fb->fa", world[:, p], translations[:, j])
    return pos


def _convert_up(up: str, where: str) -> np.ndarray:
    if up == "y":
        return Y_UP_TO_Z_UP
    if up == "z":
        return np.eye(3)
    raise ValueError(f"{where}: up must be 'y' or 'z', got {up!r}")


def _frame_times(dts: np.ndarray) -> tuple[float, np.ndarray]:
    positive = dts[dts > 0]
    dt = float(np.median(positive)) if positive.size else 0.0
    times = np.concatenate([[0.0], np.cumsum(dts[:-1])])
    return dt, times


# --------------------------------------------------------------------------------------------
# DeepMimic


@dataclass(frozen=True)
class _UrdfJoint:
    name: str
    type: str
    parent_link: str
    child_link: str
    origin: np.ndarray  # (3,), metres, in the parent link's frame (scaled)
    axis: np.ndarray  # (3,), unit


def read_urdf_skeleton(path: str | Path, scale: float = DEEPMIMIC_SCALE) -> list[_UrdfJoint]:
    """The joints of a URDF in tree order, origins multiplied by ``scale`` (metres, source axes).

    Only what a DeepMimic skeleton uses is supported: joint origins without rotation (``rpy`` 0),
    joint types fixed, spherical, revolute and continuous.

    Raises
    ------
    InputError
        Naming the file and the joint at fault.
    """
    path = Path(path)
    try:
        # humanoid.urdf as shipped by pybullet ends with a NUL byte after </robot>: strip trailing
        # NULs and whitespace, which no XML document needs.
        robot = ET.fromstring(path.read_bytes().rstrip(b"\x00 \t\r\n"))
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"{path}: cannot read URDF ({exc})") from None
    joints = []
    for element in robot.findall("joint"):
        name = element.get("name")
        where = f"{path}: joint {name!r}"
        parent, child = element.find("parent"), element.find("child")
        if not name or parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise InputError(f"{where}: needs a name, <parent link=...> and <child link=...>")
        kind = element.get("type", "")
        if kind not in ("fixed", "spherical", "revolute", "continuous"):
            raise InputError(f"{where}: unsupported joint type {kind!r}")
        origin = element.find("origin")
        xyz = _floats(where, "origin xyz", origin.get("xyz", "0 0 0") if origin is not None else "0 0 0", 3)
        rpy = _floats(where, "origin rpy", origin.get("rpy", "0 0 0") if origin is not None else "0 0 0", 3)
        if np.any(np.abs(rpy) > 1e-9):
            raise InputError(f"{where}: rotated joint origins (rpy != 0) are not supported")
        axis_el = element.find("axis")
        axis = _floats(where, "axis xyz", axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0", 3)
        norm = np.linalg.norm(axis)
        if kind in ("revolute", "continuous") and not norm > 0:
            raise InputError(f"{where}: hinge axis must be nonzero")
        joints.append(_UrdfJoint(name, kind, parent.get("link"), child.get("link"), xyz * scale,
                                 axis / norm if norm > 0 else axis))  # fmt: skip
    if not joints:
        raise InputError(f"{path}: no <joint> elements")
    return _tree_order(path, joints)


def _tree_order(path, joints: list[_UrdfJoint]) -> list[_UrdfJoint]:
    """Check that the joints form one tree listed parents first (the DeepMimic frame layout
    follows the URDF's joint order, so the file order is kept, never sorted)."""
    children = {j.child_link for j in joints}
    roots = [j for j in joints if j.parent_link not in children]
    if len(roots) != 1 or roots[0] is not joints[0]:
        raise InputError(f"{path}: expected one root joint listed first, found {[j.name for j in roots]}")
    seen = {joints[0].parent_link}
    for joint in joints:
        if joint.child_link in seen:
            raise InputError(f"{path}: link {joint.child_link!r} is the child of two joints")
        if joint.parent_link not in seen:
            raise InputError(f"{path}: joint {joint.name!r} is listed before the joint that makes its parent link")
        seen.add(joint.child_link)
    return joints


def _floats(where, what, text, n) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        values = np.array([])
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise InputError(f"{where}: {what} must be {n} numbers, got {text!r}")
    return values


_DOF_COUNT = {"fixed": 0, "spherical": 3, "revolute": 1, "continuous": 1}
_VALUE_COUNT = {"fixed": 0, "spherical": 4, "revolute": 1, "continuous": 1}


# A clip's format by its file extension (the CLI's ``--format auto``).
CLIP_FORMATS = {".bvh": "bvh", ".txt": "deepmimic", ".json": "deepmimic"}


def clip_format_from_extension(path: str | Path) -> str | None:
    """``'bvh'`` or ``'deepmimic'`` by ``path``'s extension (:data:`CLIP_FORMATS`); None for another."""
    return CLIP_FORMATS.get(Path(path).suffix.lower())


def read_deepmimic(path: str | Path, urdf: str | Path | None = None, scale: float = DEEPMIMIC_SCALE) -> MocapClip:
    """Read a DeepMimic motion clip (JSON) with its URDF skeleton.

    Parameters
    ----------
    path : path
        The clip (``.txt`` JSON).
    urdf : path, optional
        The skeleton; default ``humanoid.urdf`` beside the clip.
    scale : float
        Global scaling of the URDF (0.25 for the DeepMimic humanoid).

    Returns
    -------
    MocapClip
        Joints in URDF tree order (``root``, ``chest``, ``neck``, ``right_hip``, ...), Z up, mm.

    Raises
    ------
    InputError
        A missing or malformed file, naming it (and the frame index and joint for a bad frame).
    """
    path = Path(path)
    urdf = Path(urdf) if urdf is not None else path.with_name("humanoid.urdf")
    if not urdf.is_file():
        raise InputError(f"{path}: skeleton {urdf} not found (pass urdf=...)")
    joints = read_urdf_skeleton(urdf, scale)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(data, dict) or not isinstance(data.get("Frames"), list) or not data["Frames"]:
        raise InputError(f"{path}: expected a JSON object with a non-empty 'Frames' list")
    expected = 1 + 3 + 4 + sum(_VALUE_COUNT[j.type] for j in joints[1:])
    frames = []
    for i, frame in enumerate(data["Frames"]):
        if not isinstance(frame, list) or len(frame) != expected:
            got = len(frame) if isinstance(frame, list) else type(frame).__name__
            raise InputError(f"{path}: frame {i} has {got} values, expected {expected} for skeleton {urdf.name}")
        try:
            values = np.array(frame, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{path}: frame {i} contains a value that is not a number") from None
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}: frame {i} contains NaN or infinite values")
        frames.append(values)
    values = np.array(frames)  # (F, expected)
    n_frames, n_joints = values.shape[0], len(joints)
    if np.any(values[:, 0] < 0):
        raise InputError(f"{path}: frame {int(np.flatnonzero(values[:, 0] < 0)[0])} has a negative dt")

    local = np.broadcast_to(np.eye(3), (n_frames, n_joints, 3, 3)).copy()
    local[:, 0] = _quaternion_matrices(path, values[:, 4:8], joints[0].name)
    col = 8
    for j, joint in enumerate(joints[1:], start=1):
        if joint.type == "spherical":
            local[:, j] = _quaternion_matrices(path, values[:, col:col + 4], joint.name)
        elif joint.type in ("revolute", "continuous"):
            local[:, j] = axis_angle_to_matrix(values[:, col, None] * joint.axis)
        col += _VALUE_COUNT[joint.type]

    c = Y_UP_TO_Z_UP
    index = {j.child_link: k for k, j in enumerate(joints)}
    parents = np.array([index.get(j.parent_link, -1) for j in joints], dtype=np.int64)
    offsets = np.array([j.origin for j in joints]) @ c.T * 1000.0
    rotations = c @ local @ c.T
    translations = np.broadcast_to(offsets, (n_frames, n_joints, 3)).copy()
    translations[:, 0] = values[:, 1:4] @ c.T * 1000.0  # the root link's world position
    dt, times = _frame_times(values[:, 0])
    if not dt > 0:
        raise InputError(f"{path}: every frame has dt = 0")
    return MocapClip(
        names=tuple(j.name for j in joints),
        parents=parents,
        offsets=offsets,
        rotation_dofs=np.array([_DOF_COUNT[j.type] for j in joints], dtype=np.int64),
        rotations=rotations,
        positions=_forward(parents, rotations, translations),
        dt=dt,
        times=times,
        source=str(path),
        format="deepmimic",
        loop=data.get("Loop") == "wrap",
    )


def _quaternion_matrices(path, quats: np.ndarray, joint: str) -> np.ndarray:
    """Rotation matrices of wxyz quaternions (F, 4) -> (F, 3, 3).

    Quaternions are normalised, as DeepMimic does on loading: several shipped clips hold
    non-unit ones (norms from 0.58 to 1.12 in humanoid3d_kick and humanoid3d_backflip), which is
    logged. Only a (near) zero quaternion, which has no direction, is an error.
    """
    norm = np.linalg.norm(quats, axis=1)
    bad = np.flatnonzero(norm < _QUAT_MIN_NORM)
    if bad.size:
        raise InputError(f"{path}: frame {int(bad[0])}: quaternion of joint {joint!r} is zero")
    off = np.abs(norm - 1.0) > _QUAT_NORM_TOL
    if np.any(off):
        worst = int(np.argmax(np.abs(norm - 1.0)))
        _log.info("%s: joint %r: %d non-unit quaternion(s) normalised (frame %d has norm %.3g)",
                  path, joint, int(off.sum()), worst, norm[worst])  # fmt: skip
    w, x, y, z = (quats / norm[:, None]).T
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    ).reshape(-1, 3, 3)  # fmt: skip


# --------------------------------------------------------------------------------------------
# BVH

_CHANNELS = {"xposition", "yposition", "zposition", "xrotation", "yrotation", "zrotation"}


def read_bvh(path: str | Path, units: str = "cm", up: str = "y") -> MocapClip:
    """Read a BVH file.

    Parameters
    ----------
    path : path
    units : {'cm', 'mm', 'm', 'in'}
        Length unit of the file's offsets and positions (converted to mm).
    up : {'y', 'z'}
        The file's up axis; a Y-up file is turned Z-up by :data:`Y_UP_TO_Z_UP`.

    Returns
    -------
    MocapClip
        Joints in file order (End Sites as ``<parent>_end``).

    Raises
    ------
    InputError
        A missing or malformed file, naming it and the line (or frame index).
    ValueError
        An unknown ``units`` or ``up``.
    """
    path = Path(path)
    if units not in UNITS_MM:
        raise ValueError(f"units must be one of {sorted(UNITS_MM)}, got {units!r}")
    c = _convert_up(up, "read_bvh")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    lines = text.splitlines()
    joints, motion_line = _parse_hierarchy(path, lines)
    n_frames, frame_time, data = _parse_motion(path, lines, motion_line, sum(len(j["channels"]) for j in joints))

    n_joints = len(joints)
    scale = UNITS_MM[units]
    offsets = np.array([j["offset"] for j in joints]) * scale
    local = np.broadcast_to(np.eye(3), (n_frames, n_joints, 3, 3)).copy()
    translations = np.broadcast_to(offsets, (n_frames, n_joints, 3)).copy()
    col = 0
    for j, joint in enumerate(joints):
        for channel in joint["channels"]:
            axis, kind = channel[0], channel[1:]
            values = data[:, col]
            if kind == "rotation":
                local[:, j] = local[:, j] @ axis_rotation_matrix(axis, np.deg2rad(values))
            else:
                translations[:, j, "xyz".index(axis)] = values * scale
            col += 1
    rotations = c @ local @ c.T
    parents = np.array([j["parent"] for j in joints], dtype=np.int64)
    return MocapClip(
        names=tuple(j["name"] for j in joints),
        parents=parents,
        offsets=offsets @ c.T,
        rotation_dofs=np.array([sum(ch.endswith("rotation") for ch in j["channels"]) for j in joints]),
        rotations=rotations,
        positions=_forward(parents, rotations, translations @ c.T),
        dt=frame_time,
        times=np.arange(n_frames) * frame_time,
        source=str(path),
        format="bvh",
        loop=False,
    )


def _parse_hierarchy(path, lines: list[str]) -> tuple[list[dict], int]:
    """Joints (name, parent, offset, channels) and the index of the MOTION line."""
    tokens = [(tok, n + 1) for n, line in enumerate(lines) for tok in line.split()]
    pos = 0

    def take(what: str) -> tuple[str, int]:
        nonlocal pos
        if pos >= len(tokens):
            raise InputError(f"{path}: unexpected end of file, expected {what}")
        pos += 1
        return tokens[pos - 1]

    def number(what: str) -> float:
        tok, line = take(what)
        try:
            value = float(tok)
        except ValueError:
            raise InputError(f"{path}: line {line}: expected {what}, got {tok!r}") from None
        if not np.isfinite(value):
            raise InputError(f"{path}: line {line}: {what} is not finite")
        return value

    tok, line = take("HIERARCHY")
    if tok.upper() != "HIERARCHY":
        raise InputError(f"{path}: line {line}: expected HIERARCHY, got {tok!r}")
    joints: list[dict] = []
    stack: list[int] = []  # indices of the open joints
    tok, line = take("ROOT")
    if tok.upper() != "ROOT":
        raise InputError(f"{path}: line {line}: expected ROOT, got {tok!r}")
    keyword = "ROOT"
    while True:
        # At a ROOT / JOINT / End keyword: read its block header.
        if keyword in ("ROOT", "JOINT"):
            name, line = take("a joint name")
            parent = stack[-1] if stack else -1
            end_site = False
        else:  # End Site
            site, line = take("Site")
            if site.lower() != "site":
                raise InputError(f"{path}: line {line}: expected 'End Site', got 'End {site}'")
            name, parent, end_site = f"{joints[stack[-1]]['name']}_end", stack[-1], True
        if any(j["name"] == name for j in joints):
            raise InputError(f"{path}: line {line}: duplicate joint name {name!r}")
        brace, line = take("{")
        if brace != "{":
            raise InputError(f"{path}: line {line}: expected '{{' after {keyword} {name}, got {brace!r}")
        joint = {"name": name, "parent": parent, "offset": None, "channels": []}
        joints.append(joint)
        stack.append(len(joints) - 1)
        # Block body: OFFSET, CHANNELS, children, closing brace(s).
        while True:
            tok, line = take("OFFSET, CHANNELS, JOINT, End Site or '}'")
            upper = tok.upper()
            if upper == "OFFSET":
                joints[stack[-1]]["offset"] = [number("an OFFSET value") for _ in range(3)]
            elif upper == "CHANNELS":
                if end_site:
                    raise InputError(f"{path}: line {line}: an End Site has no CHANNELS")
                count = number("the channel count")
                if count != int(count) or not 0 <= count <= 6:
                    raise InputError(f"{path}: line {line}: channel count must be 0 to 6, got {count}")
                channels = []
                for _ in range(int(count)):
                    ch, ch_line = take("a channel name")
                    if ch.lower() not in _CHANNELS:
                        raise InputError(f"{path}: line {ch_line}: unknown channel {ch!r}")
                    channels.append(ch.lower())
                if len(set(channels)) != len(channels):
                    raise InputError(f"{path}: line {line}: repeated channel in {channels}")
                joints[stack[-1]]["channels"] = channels
            elif upper in ("JOINT", "END"):
                if end_site:
                    raise InputError(f"{path}: line {line}: an End Site cannot have children")
                keyword = "JOINT" if upper == "JOINT" else "End"
                break
            elif tok == "}":
                closed = joints[stack.pop()]
                if closed["offset"] is None:
                    raise InputError(f"{path}: joint {closed['name']!r} has no OFFSET")
                if not stack:
                    tok, line = take("MOTION")
                    if tok.upper() != "MOTION":
                        raise InputError(f"{path}: line {line}: expected MOTION after the hierarchy, got {tok!r}")
                    return joints, line - 1
                end_site = False
            else:
                raise InputError(f"{path}: line {line}: unexpected {tok!r} in joint {joints[stack[-1]]['name']!r}")


def _parse_motion(path, lines: list[str], motion_line: int, n_channels: int) -> tuple[int, float, np.ndarray]:
    """Frame count, frame time and the (F, n_channels) channel values after the MOTION line."""
    rest = lines[motion_line + 1:]
    header = {}
    n = 0
    for key in ("frames", "frame time"):
        while n < len(rest) and not rest[n].strip():
            n += 1
        if n >= len(rest) or ":" not in rest[n] or rest[n].split(":")[0].strip().lower() != key:
            raise InputError(f"{path}: line {motion_line + 2 + n}: expected '{key.title()}: ...'")
        try:
            header[key] = float(rest[n].split(":", 1)[1])
        except ValueError:
            raise InputError(f"{path}: line {motion_line + 2 + n}: bad value in {rest[n].strip()!r}") from None
        n += 1
    n_frames, frame_time = header["frames"], header["frame time"]
    if n_frames != int(n_frames) or n_frames < 1:
        raise InputError(f"{path}: Frames must be a positive integer, got {n_frames}")
    if not frame_time > 0:
        raise InputError(f"{path}: Frame Time must be positive, got {frame_time}")
    rows = [(motion_line + 2 + k, line) for k, line in enumerate(rest[n:], start=n) if line.strip()]
    if len(rows) != int(n_frames):
        raise InputError(f"{path}: the header says {int(n_frames)} frames but {len(rows)} frame lines follow")
    data = np.empty((int(n_frames), n_channels))
    for i, (line_no, line) in enumerate(rows):
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise InputError(f"{path}: frame {i} (line {line_no}): a value is not a number") from None
        if len(values) != n_channels:
            raise InputError(f"{path}: frame {i} (line {line_no}): {len(values)} values, expected {n_channels}")
        data[i] = values
    if not np.all(np.isfinite(data)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(data), axis=1))[0])
        raise InputError(f"{path}: frame {bad}: NaN or infinite values")
    return int(n_frames), float(frame_time), data


# --------------------------------------------------------------------------------------------
# Retargeting to body40

# body40 segment -> candidate mocap joint names for the joint that drives it, normalised
# (lower case, letters and digits only, any "prefix:" removed), tried in order. Left side only;
# the right side is the mirror. Covers DeepMimic, CMU / Mixamo-style BVH and SMPL-family names.
# The upper arm is resolved before the clavicle so that CMU's LeftShoulder (a clavicle) and
# DeepMimic's/SMPL's left_shoulder (the shoulder joint) both land right.
BODY40_NAME_TABLE: dict[str, tuple[str, ...]] = {
    "torso": ("chest", "upperchest", "spine3", "spine2", "spine1", "spine", "thorax"),
    "head": ("head", "neck"),
    "l_upperarm": ("leftarm", "leftupperarm", "lupperarm", "leftshoulder", "lshoulder"),
    "l_clavicle": ("leftcollar", "leftclavicle", "lcollar", "lclavicle", "leftshoulder"),
    "l_forearm": ("leftforearm", "leftlowerarm", "lforearm", "leftelbow", "lelbow"),
    "l_hand": ("lefthand", "leftwrist", "lhand", "lwrist"),
    "l_thigh": ("leftupleg", "leftthigh", "lthigh", "lupleg", "lefthip", "lhip"),
    "l_shin": ("leftleg", "leftlowerleg", "leftshin", "lshin", "leftknee", "lknee"),
    "l_foot": ("leftankle", "lankle", "leftfoot", "lfoot"),
}
# Extra candidates for the distal end of segments at the end of a chain (toe, head top, hand end).
_DISTAL_TABLE = {
    "head": ("headend", "headtop", "head", "headtopend"),
    "l_hand": ("lefthandend", "lefthandmiddle1", "lefthandindex1", "lefthandtip", "lefthandindex", "lefthandmiddle"),
    "l_foot": ("lefttoebase", "lefttoe", "lefttoes", "ltoe", "lefttoeend", "leftfoot", "leftfootend"),
}
# The body40 child that continues each segment's chain (its joint sits at the segment's distal end).
_CHAIN = {"pelvis": "torso", "torso": "head", "l_clavicle": "l_upperarm", "l_upperarm": "l_forearm",
          "l_forearm": "l_hand", "l_thigh": "l_shin", "l_shin": "l_foot"}  # fmt: skip
# Bones compared after retargeting (:func:`bone_direction_errors`): the trunk (pelvis -> neck) and
# each limb segment, from its joint to the next joint down its chain.
VALIDATION_BONES = ("trunk", "l_thigh", "l_shin", "l_upperarm", "l_forearm",
                    "r_thigh", "r_shin", "r_upperarm", "r_forearm")  # fmt: skip


def _mirror(name: str) -> str:
    if "left" in name:
        return name.replace("left", "right")
    return "r" + name[1:] if name.startswith("l") else name


def _both_sides(table: dict) -> dict:
    out = {}
    for key, names in table.items():
        out[key] = names
        if key.startswith("l_"):
            out["r_" + key[2:]] = tuple(_mirror(n) for n in names)
    return out


_NAMES = _both_sides(BODY40_NAME_TABLE)
_DISTALS = _both_sides(_DISTAL_TABLE)
_CHAINS = dict(_CHAIN)
_CHAINS.update({"r_" + k[2:]: "r_" + v[2:] for k, v in _CHAIN.items() if k.startswith("l_")})


def normalise_joint_name(name: str) -> str:
    """Lower case, letters and digits only, any ``prefix:`` removed (``mixamorig:LeftArm`` -> ``leftarm``)."""
    return re.sub(r"[^a-z0-9]", "", name.rsplit(":", 1)[-1].lower())


@dataclass(frozen=True)
class SegmentMap:
    """Which mocap joints drive and end each body40 segment.

    Attributes
    ----------
    proximal : dict
        body40 segment -> mocap joint index whose rotation drives it.
    distal : dict
        body40 segment -> mocap joint index at its distal end (for rest bone directions and the
        validation), where one is found.
    hips : tuple of int or None
        Mocap indices of the left and right hip joints (the root translation is their midpoint).
    """

    proximal: dict
    distal: dict
    hips: tuple | None


def map_segments(clip: MocapClip, model: KinematicModel) -> SegmentMap:
    """Match body40 segments to mocap joints by name (see :data:`BODY40_NAME_TABLE`).

    The pelvis is always the clip's root. A joint without rotational DOFs in the source drives
    nothing. Each mocap joint drives at most one segment.
    """
    norm = [normalise_joint_name(n) for n in clip.names]
    lookup = {}
    for j, n in enumerate(norm):
        lookup.setdefault(n, j)
    root = int(np.flatnonzero(clip.parents < 0)[0])
    proximal = {"pelvis": root}
    used = {root}
    for seg, candidates in _NAMES.items():
        if seg not in model.segment_names:
            continue
        for cand in candidates:
            j = lookup.get(cand)
            if j is not None and j not in used and clip.rotation_dofs[j] > 0:
                proximal[seg] = j
                used.add(j)
                break

    def descendants(j):
        out, stack = set(), [j]
        while stack:
            k = stack.pop()
            kids = [int(c) for c in np.flatnonzero(clip.parents == k)]
            out.update(kids)
            stack.extend(kids)
        return out

    distal = {}
    for seg, j in proximal.items():
        below = descendants(j)
        cands = []
        chain = _CHAINS.get(seg)
        if chain in proximal:
            cands.append(proximal[chain])
        if chain is not None:  # the chain child's name even when it drives nothing (a fixed wrist)
            cands += [lookup[c] for c in _NAMES.get(chain, ()) if c in lookup]
        cands += [lookup[c] for c in _DISTALS.get(seg, ()) if c in lookup]
        found = next((k for k in cands if k in below), None)
        if found is None:
            kids = np.flatnonzero(clip.parents == j)
            found = int(kids[0]) if len(kids) == 1 else None  # e.g. an End Site
        if found is not None:
            distal[seg] = found
    hips = (proximal["l_thigh"], proximal["r_thigh"]) if "l_thigh" in proximal and "r_thigh" in proximal else None
    return SegmentMap(proximal=proximal, distal=distal, hips=hips)


def rest_frame_changes(clip: MocapClip, model: KinematicModel, mapping: SegmentMap) -> dict:
    """The fixed rotation ``M_j`` per mapped segment: body40 world rotation = ``G_j @ M_j``.

    ``M_j = S_j @ H @ F_j``: ``F_j`` the segment's body40 zero-pose frame (root axes), ``H`` the
    turn about z from body40's heading (+x) to the mocap rest heading (forward = left x up, left
    from the rest hip line), and ``S_j`` the shortest rotation taking ``H @ F_j @ z`` onto the
    mocap rest bone direction (identity where there is no distal joint, and for the pelvis).
    """
    rest = clip.rest_positions()
    heading = np.eye(3)
    if mapping.hips is not None:
        left = rest[mapping.hips[0]] - rest[mapping.hips[1]]
        left[2] = 0.0
        if np.linalg.norm(left) > 1e-9:
            left /= np.linalg.norm(left)
            heading = np.stack([np.cross(left, [0.0, 0.0, 1.0]), left, [0.0, 0.0, 1.0]], axis=1)
    frames = forward_kinematics(model, np.zeros((1, model.n_params)))[0, :, :3, :3]
    out = {}
    for seg, j in mapping.proximal.items():
        base = heading @ frames[model.segment_index(seg)]
        k = mapping.distal.get(seg)
        if seg == "pelvis" or k is None:
            out[seg] = base
            continue
        bone = rest[k] - rest[j]
        if np.linalg.norm(bone) < 1e-9:
            out[seg] = base
            continue
        out[seg] = _shortest_arc(base[:, 2], bone / np.linalg.norm(bone)) @ base
    return out


def _shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` onto unit vector ``b``, shape (3, 3)."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite: half a turn about any axis perpendicular to a.
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return axis_angle_to_matrix(np.pi * perp / np.linalg.norm(perp))
    return axis_angle_to_matrix(axis / s * np.arctan2(s, c))


@dataclass(frozen=True)
class RetargetReport:
    """How well a retargeted clip reproduces the mocap.

    Attributes
    ----------
    mapping : dict
        body40 segment -> mocap joint name that drives it.
    unmapped : tuple of str
        body40 segments with DOFs but no source (their angles are 0).
    bone_errors_deg : dict
        Bone name (:data:`VALIDATION_BONES`) -> mean over frames of the angle between the unit bone
        directions of body40 (forward kinematics of the retargeted poses) and the mocap, degrees.
    bone_errors_max_deg : dict
        The same, the largest over frames.
    mean_bone_error_deg : float
        Mean of ``bone_errors_deg``.
    axis_errors_deg : dict
        Mapped segment -> mean angle between its achieved local z axis and the target one
        (``G_j @ M_j @ z``), degrees: how much the DOF projections and clamping lose.
    clamped_fraction : dict
        Parameter -> fraction of frames in which clamping changed it.
    clamped_max_deg : dict
        Parameter -> largest change clamping made, degrees.
    clamped_overall : float
        Fraction of all (frame, joint angle) entries that were clamped.
    ground_offset_mm : float
        What was subtracted from the mocap root height to put the body's lowest points at z = 0.
    """

    mapping: dict
    unmapped: tuple
    bone_errors_deg: dict
    bone_errors_max_deg: dict
    mean_bone_error_deg: float
    axis_errors_deg: dict
    clamped_fraction: dict
    clamped_max_deg: dict
    clamped_overall: float
    ground_offset_mm: float

    def summary(self) -> str:
        """A few lines for people."""
        clamped = {k: v for k, v in self.clamped_fraction.items() if v > 0}
        lines = [
            f"mean bone-direction error {self.mean_bone_error_deg:.2f} deg "
            + "(" + ", ".join(f"{k} {v:.1f}" for k, v in self.bone_errors_deg.items()) + ")",
            f"clamped {100 * self.clamped_overall:.2f}% of joint angles"
            + (": " + ", ".join(f"{k} {100 * v:.0f}% (max {self.clamped_max_deg[k]:.1f} deg)"
                                for k, v in clamped.items()) if clamped else ""),  # fmt: skip
            f"ground offset {self.ground_offset_mm:.1f} mm",
        ]
        return "\n".join(lines)


def subject_from_clip(clip: MocapClip, model: KinematicModel | None = None) -> dict:
    """body40 subject lengths (mm) matching the mocap skeleton's bone lengths where both ends map.

    Returns
    -------
    dict
        ``{"lengths": {segment: mm}}``, the form :func:`hoitrack_cli.models.body.body_model` takes.
    """
    model = model or body_model()
    mapping = map_segments(clip, model)
    rest = clip.rest_positions()
    lengths = {}
    for seg, j in mapping.proximal.items():
        k = mapping.distal.get(seg)
        if k is not None:
            lengths[seg] = float(np.linalg.norm(rest[k] - rest[j]))
    return {"lengths": lengths}


def retarget_to_body40(clip: MocapClip, model: KinematicModel | None = None) -> tuple[np.ndarray, RetargetReport]:
    """body40 parameter vectors that perform the clip's motion.

    See the module docstring for the method.

    Parameters
    ----------
    clip : MocapClip
    model : KinematicModel, optional
        The body (default: body40 with the default subject). Its dimensions matter for the root
        height only (the ground) and for the trunk bone, which spans two segments.

    Returns
    -------
    poses : ndarray of shape (F, D)
        Clamped to the model's limits; root yaw, pitch and roll unwrapped over frames.
    report : RetargetReport
    """
    model = model or body_model()
    missing = set(body_model().segment_names) - set(model.segment_names)
    if missing or model.param_names != body_model().param_names:
        raise ValueError(f"model {model.name!r} is not a body40 model (missing segments {sorted(missing)})")
    mapping = map_segments(clip, model)
    changes = rest_frame_changes(clip, model, mapping)
    world = world_rotations(clip)
    n_frames = clip.n_frames
    poses = np.zeros((n_frames, model.n_params))
    raw = np.zeros_like(poses)  # before clamping
    achieved = np.zeros((n_frames, model.n_segments, 3, 3))
    targets = {}
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    for s, seg in enumerate(model.segment_names):
        dofs = np.flatnonzero(model.dof_segments == s)
        p = model.parents[s]
        target = None
        if seg in mapping.proximal:
            target = world[:, mapping.proximal[seg]] @ changes[seg]
            targets[seg] = target
        if p < 0:
            if target is None:  # pragma: no cover - the pelvis is always mapped
                raise AssertionError("the pelvis has no source")
            rot = target @ model.rest_rotations[s].T
            angles = np.unwrap(matrix_to_euler(rot, model.root_order), axis=0)
            poses[:, model.root_rotation] = raw[:, model.root_rotation] = angles
            achieved[:, s] = euler_to_matrix(angles, model.root_order) @ model.rest_rotations[s]
            continue
        base = achieved[:, p] @ model.rest_rotations[s]
        if target is not None and dofs.size:
            q = _decompose(np.swapaxes(base, -1, -2) @ target, model.dof_axes[dofs], model.dof_signs[dofs],
                           lo[dofs], hi[dofs])  # fmt: skip
            raw[:, dofs] = q
            poses[:, dofs] = np.clip(q, lo[dofs], hi[dofs])
        rot = base
        for d in dofs:
            rot = rot @ axis_rotation_matrix("xyz"[model.dof_axes[d]], model.dof_signs[d] * poses[:, d])
        achieved[:, s] = rot

    hips = clip.positions[:, list(mapping.hips)].mean(axis=1) if mapping.hips else clip.positions[:, 0]
    poses[:, model.root_translation] = hips
    lowest = lowest_points(model, poses)
    ground = float(np.percentile(lowest, GROUND_PERCENTILE))
    poses[:, model.root_translation[2]] -= ground

    bone_mean, bone_max = bone_direction_errors(clip, model, poses, mapping)
    axis_errors = {}
    for seg, target in targets.items():
        s = model.segment_index(seg)
        axis_errors[seg] = float(_angle_between(achieved[:, s, :, 2], target[:, :, 2]).mean())
    joint_dofs = np.flatnonzero(model.dof_segments >= 0)
    change = np.abs(poses[:, joint_dofs] - raw[:, joint_dofs])
    clamped = change > 1e-12
    report = RetargetReport(
        mapping={seg: clip.names[j] for seg, j in mapping.proximal.items()},
        unmapped=tuple(seg for s, seg in enumerate(model.segment_names)
                       if seg not in mapping.proximal and np.any(model.dof_segments == s)),  # fmt: skip
        bone_errors_deg=bone_mean,
        bone_errors_max_deg=bone_max,
        mean_bone_error_deg=float(np.mean(list(bone_mean.values()))) if bone_mean else float("nan"),
        axis_errors_deg=axis_errors,
        clamped_fraction={model.param_names[d]: float(clamped[:, k].mean()) for k, d in enumerate(joint_dofs)},
        clamped_max_deg={model.param_names[d]: float(np.rad2deg(change[:, k].max())) for k, d in enumerate(joint_dofs)},
        clamped_overall=float(clamped.mean()),
        ground_offset_mm=ground,
    )
    return poses, report


def _decompose(rel: np.ndarray, axes: np.ndarray, signs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Joint angles (F, n) of relative rotations (F, 3, 3) for one segment's DOFs (see module doc)."""
    n = len(axes)
    letters = "".join("xyz"[a] for a in axes)
    if n == 3 and len(set(letters)) == 3:
        first = matrix_to_euler(rel, letters)
        # The other Tait-Bryan solution: (a + pi, pi - b, c + pi), wrapped.
        second = _wrap(np.stack([first[:, 0] + np.pi, np.pi - first[:, 1], first[:, 2] + np.pi], axis=-1))
        q1, q2 = first * signs, second * signs
        use_second = _violation(q2, lo, hi) < _violation(q1, lo, hi) - 1e-12
        return np.where(use_second[:, None], q2, q1)
    if n == 3 and letters[0] == letters[2] != letters[1]:  # proper Euler: (a + pi, -b, c + pi)
        first = matrix_to_euler(rel, letters)
        second = _wrap(np.stack([first[:, 0] + np.pi, -first[:, 1], first[:, 2] + np.pi], axis=-1))
        q1, q2 = first * signs, second * signs
        use_second = _violation(q2, lo, hi) < _violation(q1, lo, hi) - 1e-12
        return np.where(use_second[:, None], q2, q1)
    if n == 2 and 2 not in axes:  # a swing about two axes perpendicular to the segment (ankle)
        order = letters + "z"
        return matrix_to_euler(rel, order)[:, :2] * signs
    # A hinge (the first DOF), any DOF about the segment axis (forearm twist) left at 0.
    q = np.zeros((rel.shape[0], n))
    axis = np.zeros(3)
    axis[axes[0]] = 1.0
    across = np.cross(axis, [0.0, 0.0, 1.0])  # R_axis(phi) z = cos(phi) z + sin(phi) (axis x z)
    d = rel[:, :, 2]  # target segment direction in the base frame
    if np.linalg.norm(across) > 0:
        q[:, 0] = signs[0] * np.arctan2(d @ across, d[:, 2])
    return q


def _violation(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.sum(np.maximum(lo - q, 0.0) + np.maximum(q - hi, 0.0), axis=-1)


def _wrap(angles: np.ndarray) -> np.ndarray:
    return (angles + np.pi) % (2 * np.pi) - np.pi


def lowest_points(model: KinematicModel, poses: np.ndarray) -> np.ndarray:
    """World z of the lowest surface point of the rendered cones, per pose.

    Parameters
    ----------
    poses : ndarray of shape (F, D)

    Returns
    -------
    ndarray of shape (F,)
    """
    transforms = forward_kinematics(model, poses)
    lowest = np.full(len(poses), np.inf)
    for j in model.rendered:
        z0, z1, r0, r1 = model.cones[j]
        rot, origin = transforms[:, j, :3, :3], transforms[:, j, :3, 3]
        axis = rot[:, :, 2]
        across = np.sqrt(np.maximum(0.0, 1.0 - axis[:, 2] ** 2))  # |horizontal part| of the axis
        for z, r in ((z0, r0), (z1, r1)):
            lowest = np.minimum(lowest, origin[:, 2] + z * axis[:, 2] - r * across)
    return lowest


def bone_direction_errors(
    clip: MocapClip, model: KinematicModel, poses: np.ndarray, mapping: SegmentMap | None = None
) -> tuple[dict, dict]:
    """Angles between body40's and the mocap's unit bone directions, mean and max over frames.

    Bones: ``trunk`` (pelvis -> neck), and per side thigh (hip -> knee), shin (knee -> ankle),
    upper arm (shoulder -> elbow), forearm (elbow -> wrist), where the mocap has both ends.

    Parameters
    ----------
    poses : ndarray of shape (F, D)
        The retargeted poses of ``clip``.

    Returns
    -------
    mean, max : dict
        Bone name -> degrees.
    """
    mapping = mapping or map_segments(clip, model)
    points = joint_positions(model, forward_kinematics(model, poses))
    mean, worst = {}, {}
    for bone in VALIDATION_BONES:
        seg = "torso" if bone == "trunk" else bone
        s = model.segment_index(seg)
        if bone == "trunk":
            body = (model.segment_index("pelvis"), model.segment_index("head"))
            mocap = (mapping.proximal.get("pelvis"), mapping.distal.get("torso"))
        else:
            child = _CHAINS[seg]
            body = (s, model.segment_index(child))
            mocap = (mapping.proximal.get(seg), mapping.distal.get(seg))
        if None in mocap:
            continue
        a = _unit(points[:, body[1]] - points[:, body[0]])
        b = _unit(clip.positions[:, mocap[1]] - clip.positions[:, mocap[0]])
        err = _angle_between(a, b)
        mean[bone], worst[bone] = float(err.mean()), float(err.max())
    return mean, worst


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors (..., 3), degrees; atan2 keeps full precision near 0 (arccos would not)."""
    return np.rad2deg(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
