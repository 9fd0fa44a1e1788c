"""Generic kinematic trees of truncated cones, built from a YAML-style spec.

A model is data: a list of *segments* in topological order (every parent before its children).
Each segment has a frame whose origin is its proximal joint and whose local z axis runs along the
segment towards its distal end. A rendered segment carries a truncated cone on that axis.

Spec (a mapping, usually read from YAML)
----------------------------------------
::

    name: body40
    root:
      segment: pelvis                       # must be the first segment
      translation: [root_x, root_y, root_z] # parameter names, mm
      rotation: {order: zyx, names: [root_yaw, root_pitch, root_roll]}
    segments:
      - name: torso
        parent: pelvis
        joint: spine             # name of the joint at the segment origin (default: segment name)
        attach: 1.0              # origin at this fraction of the parent's length along parent z
        offset: [0, 0, 0]        # plus this offset, mm, in ROOT axes at the zero pose
        frame_deg: [0, 0, 0]     # orientation in ROOT axes at the zero pose (Euler "xyz", degrees)
        length: 380              # mm
        radii: [120, 140]        # cone radii at proximal / distal end, mm; null = not rendered
        cone: [0.0, 1.0]         # cone extent along z as fractions of length (default [0, 1])
        dofs:                    # composed in this order, intrinsic, after the rest frame
          - {name: torso_flex, axis: y, limits_deg: [-30, 90]}   # axis: x, y, z, -x, -y or -z
    sites:                       # named points carried by a segment (hand grip, toe, head top)
      - {name: head_top, segment: head, along: 1.0}   # along: fraction of length on local z
      - {name: l_palm, segment: l_hand, along: 0.45, surface: [0, 1]}  # on the cone surface

Authoring offsets and frames in root axes at the zero pose keeps a mirrored limb easy to write;
they are converted once, when the model is built, into parent-frame offsets and rest rotations.

Forward kinematics of a segment ``j`` with parent ``p``::

    T_j = T_p @ Trans(offset_j) @ Rot(rest_j) @ Rot_dof1(q1) @ Rot_dof2(q2) ...
    T_root = Trans(root translation) @ Rot_euler(root rotation, order) @ Rot(rest_root)

Parameters are ordered: root translation, root rotation, then each segment's DOFs in segment order.
Angles are radians; translations mm. Joint limits are part of the spec (degrees in YAML, radians
in the model); root parameters are unlimited unless the spec gives ``limits`` for them.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numba import njit

from ..core.errors import ModelSpecError
from ..core.geometry import euler_to_matrix

_AXES = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0), "-x": (0, -1.0), "-y": (1, -1.0), "-z": (2, -1.0)}
_AXIS_LETTER = "xyz"
_SEGMENT_KEYS = {"name", "parent", "joint", "attach", "offset", "frame_deg", "length", "radii", "cone", "dofs"}


@dataclass(frozen=True)
class KinematicModel:
    """A kinematic tree of truncated cones with named parameters.

    Attributes
    ----------
    name : str
    segment_names, joint_names : tuple of str, length J
        Segment ``j``'s frame origin is the joint ``joint_names[j]``.
    parents : ndarray of int, shape (J,)
        Parent segment index, -1 for the root; ``parents[j] < j``.
    param_names : tuple of str, length D
    limits : ndarray of shape (D, 2)
        Lower and upper bound of each parameter (radians or mm; +-inf where unlimited).
    lengths : ndarray of shape (J,)
        Segment lengths, mm.
    cones : ndarray of shape (J, 4)
        ``(z0, z1, r0, r1)``: cone from ``z0`` to ``z1`` on local z with radii ``r0``, ``r1`` (mm);
        NaN radii for a segment that is not rendered.
    offsets : ndarray of shape (J, 3)
        Joint origin in the parent's frame, mm (unused for the root).
    rest_rotations : ndarray of shape (J, 3, 3)
        Rest rotation relative to the parent frame (for the root: relative to the root rotation).
    dof_segments, dof_axes : ndarray of int, shape (D,)
        Segment and axis (0, 1, 2) of each parameter; -1 for root parameters.
    dof_signs : ndarray of shape (D,)
        +1 or -1: the rotation is about ``sign * axis``.
    root_translation, root_rotation : ndarray of int, shape (3,)
        Parameter indices of the root translation and rotation.
    root_order : str
        Euler order of the root rotation.
    site_names : tuple of str, length S
    site_segments : ndarray of int, shape (S,)
    site_positions : ndarray of shape (S, 3)
        Site positions in their segment's frame, mm.
    spec : dict
        The spec the model was built from (with dimensions applied), for rebuilding.
    """

    name: str
    segment_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    parents: np.ndarray
    param_names: tuple[str, ...]
    limits: np.ndarray
    lengths: np.ndarray
    cones: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray
    dof_segments: np.ndarray
    dof_axes: np.ndarray
    dof_signs: np.ndarray
    root_translation: np.ndarray
    root_rotation: np.ndarray
    root_order: str
    site_names: tuple[str, ...]
    site_segments: np.ndarray
    site_positions: np.ndarray
    spec: dict

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    def n_segments(self) -> int:
        return len(self.segment_names)

    @property
    def rendered(self) -> np.ndarray:
        """Indices of the segments that carry a cone, shape (R,)."""
        return np.flatnonzero(np.isfinite(self.cones[:, 2]))

    @property
    def point_names(self) -> tuple[str, ...]:
        """Names of the rows of :func:`joint_positions`: joints, then sites."""
        return self.joint_names + self.site_names

    def param_index(self, name: str) -> int:
        try:
            return self.param_names.index(name)
        except ValueError:
            raise KeyError(f"model {self.name!r} has no parameter {name!r}") from None

    def segment_index(self, name: str) -> int:
        try:
            return self.segment_names.index(name)
        except ValueError:
            raise KeyError(f"model {self.name!r} has no segment {name!r}") from None

    def point_index(self, name: str) -> int:
        try:
            return self.point_names.index(name)
        except ValueError:
            raise KeyError(f"model {self.name!r} has no joint or site {name!r}") from None


def load_spec(path: str | Path) -> dict:
    """Read a model spec from YAML (the packaged ``models/specs/*.yaml``).

    The models read only their own specs, which ship with the package; the files a user hands
    in (configs, captures, calibrations) are :mod:`hoitrack_cli.io`'s, a layer above.

    Raises
    ------
    ModelSpecError
        Naming the file: unreadable, not YAML, or not a mapping at the top level.
    """
    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ModelSpecError(f"{path}: cannot read the model spec ({type(exc).__name__}: {exc})") from None
    if not isinstance(spec, dict):
        raise ModelSpecError(f"{path}: a model spec must be a mapping of keys, got {type(spec).__name__}")
    return spec


def build_model(
    spec: dict,
    *,
    scale: float = 1.0,
    lengths: dict[str, float] | None = None,
    radii: dict[str, list[float]] | None = None,
) -> KinematicModel:
    """Validate a spec and build the model, with optional subject dimensions.

    Parameters
    ----------
    spec : dict
        See the module docstring.
    scale : float
        Multiplies every length, radius and offset, site offsets included (applied after the
        overrides).
    lengths : dict, optional
        Segment name -> length in mm, replacing the spec's.
    radii : dict, optional
        Segment name -> ``[r0, r1]`` in mm, replacing the spec's.

    Raises
    ------
    ModelSpecError
        Naming the segment and key at fault.
    """
    spec = copy.deepcopy(spec)
    name = str(spec.get("name", "model"))
    segments = spec.get("segments")
    if not isinstance(segments, list) or not segments:
        raise ModelSpecError(f"model {name!r}: 'segments' must be a non-empty list")
    by_name = {}
    for i, seg in enumerate(segments):
        if not isinstance(seg, dict) or "name" not in seg:
            raise ModelSpecError(f"model {name!r}: segments[{i}] must be a mapping with a 'name'")
        if seg["name"] in by_name:
            raise ModelSpecError(f"model {name!r}: duplicate segment name {seg['name']!r}")
        by_name[seg["name"]] = seg
    _apply_dimensions(name, by_name, spec.get("sites"), scale, lengths or {}, radii or {})
    return _build(name, spec, segments)


def _apply_dimensions(name, by_name, sites, scale, lengths, radii) -> None:
    if not scale > 0:
        raise ModelSpecError(f"model {name!r}: scale must be positive, got {scale!r}")
    for key, table in (("lengths", lengths), ("radii", radii)):
        unknown = set(table) - set(by_name)
        if unknown:
            raise ModelSpecError(f"model {name!r}: {key} override names unknown segment(s) {sorted(unknown)}")
    for seg_name, value in lengths.items():
        by_name[seg_name]["length"] = value
    for seg_name, value in radii.items():
        by_name[seg_name]["radii"] = value
    if scale != 1.0:
        for seg in by_name.values():
            if "length" in seg:
                seg["length"] = float(seg["length"]) * scale
            if seg.get("radii") is not None:
                seg["radii"] = [float(r) * scale for r in seg["radii"]]
            if seg.get("offset") is not None:
                seg["offset"] = [float(v) * scale for v in seg["offset"]]
        for site in sites if isinstance(sites, list) else []:
            if isinstance(site, dict) and site.get("offset") is not None:
                site["offset"] = [float(v) * scale for v in site["offset"]]


def _build(name: str, spec: dict, segments: list) -> KinematicModel:
    root = spec.get("root")
    if not isinstance(root, dict):
        raise ModelSpecError(f"model {name!r}: 'root' must be a mapping with translation and rotation")
    if root.get("segment") != segments[0]["name"]:
        raise ModelSpecError(f"model {name!r}: root.segment must name the first segment ({segments[0]['name']!r})")
    rotation = root.get("rotation") or {}
    root_order = rotation.get("order")
    trans_names = list(root.get("translation") or [])
    rot_names = list(rotation.get("names") or [])
    if len(trans_names) != 3 or len(rot_names) != 3 or not isinstance(root_order, str) or len(root_order) != 3:
        raise ModelSpecError(f"model {name!r}: root needs 3 translation names and rotation {{order, names}} of 3")
    try:
        euler_to_matrix(np.zeros(3), root_order)
    except ValueError as exc:
        raise ModelSpecError(f"model {name!r}: root.rotation.order: {exc}") from None

    param_names = trans_names + rot_names
    limits = [[-np.inf, np.inf]] * 6
    root_limits = root.get("limits") or []
    if not isinstance(root_limits, list) or len(root_limits) > 6:
        raise ModelSpecError(f"model {name!r}: root.limits must be a list of at most 6 [low, high] pairs")
    for i, limit in enumerate(root_limits):
        limits[i] = _limits(name, "root.limits", limit, degrees=i >= 3)
    dof_segments, dof_axes, dof_signs = [-1] * 6, [-1] * 6, [1.0] * 6

    index = {}
    parents, joints, lengths, cones, offsets_root, frames_root = [], [], [], [], [], []
    for j, seg in enumerate(segments):
        where = f"model {name!r}: segment {seg['name']!r}"
        unknown = set(seg) - _SEGMENT_KEYS
        if unknown:
            raise ModelSpecError(f"{where}: unknown key(s) {sorted(unknown)}")
        parent = seg.get("parent")
        if j == 0:
            if parent is not None:
                raise ModelSpecError(f"{where}: the root segment has no parent")
            parents.append(-1)
        else:
            if parent not in index:
                raise ModelSpecError(
                    f"{where}: parent {parent!r} is not an earlier segment (segments must be in topological order)"
                )
            parents.append(index[parent])
        index[seg["name"]] = j
        joints.append(str(seg.get("joint", seg["name"])))
        length = _positive(where, "length", seg.get("length"))
        lengths.append(length)
        cones.append(_cone(where, seg, length))
        if "frame_deg" in seg:
            frame = euler_to_matrix(np.deg2rad(_vector(where, "frame_deg", seg["frame_deg"], None)), "xyz")
        else:  # inherit the parent's orientation at the zero pose
            frame = frames_root[parents[-1]] if j else np.eye(3)
        frames_root.append(frame)
        attach = float(seg.get("attach", 1.0))
        along = np.zeros(3) if j == 0 else frames_root[parents[-1]] @ np.array([0.0, 0.0, attach * lengths[parents[-1]]])
        offsets_root.append(along + _vector(where, "offset", seg.get("offset"), np.zeros(3)))
        for k, dof in enumerate(seg.get("dofs") or []):
            if not isinstance(dof, dict) or "name" not in dof or dof.get("axis") not in _AXES:
                got = dof.get("axis") if isinstance(dof, dict) else dof
                raise ModelSpecError(
                    f"{where}: dofs[{k}] needs a name and an axis in {sorted(_AXES)}, got {got!r}"
                )
            axis, sign = _AXES[dof["axis"]]
            param_names.append(str(dof["name"]))
            limits.append(_limits(where, f"dofs[{k}].limits_deg", dof.get("limits_deg"), degrees=True))
            dof_segments.append(j)
            dof_axes.append(axis)
            dof_signs.append(sign)
    for what, names in (("parameter", param_names), ("joint", joints)):
        if len(set(names)) != len(names):
            raise ModelSpecError(f"model {name!r}: duplicate {what} name(s) {_duplicates(names)}")

    frames_root = np.array(frames_root)
    offsets, rest = np.zeros((len(segments), 3)), np.zeros((len(segments), 3, 3))
    for j, p in enumerate(parents):
        if p < 0:
            rest[j] = frames_root[j]
        else:
            # Root-axes quantities at the zero pose, expressed in the parent's frame.
            offsets[j] = frames_root[p].T @ offsets_root[j]
            rest[j] = frames_root[p].T @ frames_root[j]
    site_names, site_segments, site_positions = _sites(name, spec.get("sites") or [], index, lengths, cones)
    if len(set(joints + site_names)) != len(joints) + len(site_names):
        # joint_positions rows are looked up by name: joints and sites share one namespace.
        raise ModelSpecError(f"model {name!r}: duplicate joint/site name(s) {_duplicates(joints + site_names)}")
    limits = np.array(limits, dtype=np.float64)
    model = KinematicModel(
        name=name,
        segment_names=tuple(s["name"] for s in segments),
        joint_names=tuple(joints),
        parents=np.array(parents, dtype=np.int64),
        param_names=tuple(param_names),
        limits=limits,
        lengths=np.array(lengths),
        cones=np.array(cones),
        offsets=offsets,
        rest_rotations=rest,
        dof_segments=np.array(dof_segments, dtype=np.int64),
        dof_axes=np.array(dof_axes, dtype=np.int64),
        dof_signs=np.array(dof_signs),
        root_translation=np.arange(3),
        root_rotation=np.arange(3, 6),
        root_order=root_order,
        site_names=tuple(site_names),
        site_segments=np.array(site_segments, dtype=np.int64),
        site_positions=np.array(site_positions, dtype=np.float64).reshape(-1, 3),
        spec=spec,
    )
    for array in (model.parents, model.limits, model.lengths, model.cones, model.offsets, model.rest_rotations):
        array.setflags(write=False)
    return model


def _duplicates(names) -> list:
    seen, dup = set(), []
    for n in names:
        if n in seen and n not in dup:
            dup.append(n)
        seen.add(n)
    return dup


def _sites(name, sites, index, lengths, cones):
    names, segs, positions = [], [], []
    for k, site in enumerate(sites):
        where = f"model {name!r}: sites[{k}]"
        if not isinstance(site, dict) or site.get("segment") not in index or "name" not in site:
            raise ModelSpecError(f"{where}: needs a name and a segment that exists")
        j = index[site["segment"]]
        try:
            along = float(site.get("along", 0.0))
        except (TypeError, ValueError):
            raise ModelSpecError(
                f"{where}: along must be a fraction of the segment length, got {site.get('along')!r}"
            ) from None
        pos = np.array([0.0, 0.0, along * lengths[j]])
        if "surface" in site:  # on the cone's surface, in this local direction, whatever the radii
            pos += _surface_offset(where, site["surface"], pos[2], cones[j])
        names.append(str(site["name"]))
        segs.append(j)
        positions.append(pos + _vector(where, "offset", site.get("offset"), np.zeros(3)))
    return names, segs, positions


def _surface_offset(where, direction, z, cone) -> np.ndarray:
    """The offset from the axis at height z to the cone's surface along a local (x, y) direction."""
    try:
        d = np.array(direction, dtype=np.float64)
    except (TypeError, ValueError):
        d = np.zeros(0)
    if d.shape != (2,) or not np.linalg.norm(d) > 0:
        raise ModelSpecError(f"{where}: surface must be a non-zero local [x, y] direction, got {direction!r}")
    z0, z1, r0, r1 = cone
    if not np.isfinite(r0):
        raise ModelSpecError(f"{where}: surface needs a rendered segment (one with radii)")
    radius = r0 + (r1 - r0) * (z - z0) / (z1 - z0)
    return np.append(radius * d / np.linalg.norm(d), 0.0)


def _positive(where, key, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ModelSpecError(f"{where}: {key} must be a positive number, got {value!r}") from None
    if not value > 0:
        raise ModelSpecError(f"{where}: {key} must be positive, got {value!r}")
    return value


def _vector(where, key, value, default) -> np.ndarray:
    if value is None:
        if default is None:
            raise ModelSpecError(f"{where}: {key} is required")
        return default
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelSpecError(f"{where}: {key} must be three numbers, got {value!r}") from None
    if array.shape != (3,):
        raise ModelSpecError(f"{where}: {key} must be three numbers, got {value!r}")
    return array


def _cone(where, seg, length) -> list[float]:
    radii = seg.get("radii")
    extent = seg.get("cone", [0.0, 1.0])
    if not (isinstance(extent, (list, tuple)) and len(extent) == 2 and extent[0] < extent[1]):
        raise ModelSpecError(f"{where}: cone must be [start, end] fractions of the length, start < end")
    z0, z1 = float(extent[0]) * length, float(extent[1]) * length
    if radii is None:
        return [z0, z1, np.nan, np.nan]
    if not (isinstance(radii, (list, tuple)) and len(radii) == 2):
        raise ModelSpecError(f"{where}: radii must be [proximal, distal] in mm, got {radii!r}")
    r0, r1 = (_positive(where, "radii", r) for r in radii)
    return [z0, z1, r0, r1]


def _limits(where, key, value, degrees: bool) -> list[float]:
    if value is None:
        return [-np.inf, np.inf]
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ModelSpecError(f"{where}: {key} must be [low, high], got {value!r}") from None
    if not lo <= hi:
        raise ModelSpecError(f"{where}: {key} low {lo} exceeds high {hi}")
    return [np.deg2rad(lo), np.deg2rad(hi)] if degrees else [lo, hi]


# --------------------------------------------------------------------------------------------
# Forward kinematics


def forward_kinematics(model: KinematicModel, params: np.ndarray) -> np.ndarray:
    """Segment-to-world transforms for a batch of parameter vectors.

    Compiled (:func:`_forward_kinematics_kernel`): the tracker calls it for every particle draw
    (some 50 times a frame), and the batched NumPy form spent most of its time building and
    multiplying 3x3 arrays of 100 particles one DOF at a time. ``tests/test_kinematic.py`` keeps
    that NumPy form as the reference.

    Parameters
    ----------
    model : KinematicModel
    params : ndarray of shape (P, D)

    Returns
    -------
    ndarray of shape (P, J, 4, 4)
    """
    return _forward_kinematics(model, params, np.ones(model.n_segments, dtype=np.bool_))


def chain_kinematics(model: KinematicModel, params: np.ndarray, segments) -> np.ndarray:
    """:func:`forward_kinematics` of ``segments`` and their ancestors only.

    For a caller that reads a few segments of many poses (the contact projection's hand points
    of ~1700 probes a call): the transforms of those segments are bit-identical to
    :func:`forward_kinematics`' (the same arithmetic along the same chain); every other
    segment's entry is zeros.

    Parameters
    ----------
    params : ndarray of shape (P, D)
    segments : sequence of int
        Segment indices.

    Returns
    -------
    ndarray of shape (P, J, 4, 4)
    """
    return _forward_kinematics(model, params, chain_mask(model, segments))


def chain_mask(model: KinematicModel, segments) -> np.ndarray:
    """``segments`` and their ancestors, as the forward-kinematics kernel's ``needed`` mask (J,) bool."""
    needed = np.zeros(model.n_segments, dtype=np.bool_)
    for j in segments:
        j = int(j)
        while j >= 0 and not needed[j]:
            needed[j] = True
            j = int(model.parents[j])
    return needed


def kernel_arrays(model: KinematicModel) -> tuple[np.ndarray, ...]:
    """The model as :func:`_forward_kinematics_kernel` takes it, in its argument order after
    ``params``: parents, rest rotations, offsets, the DOFs' segments, axes and signs, the root's
    translation and rotation DOFs and its rotation axes (for a compiled caller of the kernel)."""
    return (
        np.asarray(model.parents, dtype=np.int64), np.ascontiguousarray(model.rest_rotations, dtype=np.float64),
        np.ascontiguousarray(model.offsets, dtype=np.float64), np.asarray(model.dof_segments, dtype=np.int64),
        np.asarray(model.dof_axes, dtype=np.int64), np.asarray(model.dof_signs, dtype=np.float64),
        np.asarray(model.root_translation, dtype=np.int64), np.asarray(model.root_rotation, dtype=np.int64),
        np.array([_AXIS_LETTER.index(c) for c in model.root_order], dtype=np.int64),
    )


def _forward_kinematics(model: KinematicModel, params: np.ndarray, needed: np.ndarray) -> np.ndarray:
    params = np.ascontiguousarray(_check_params(model, params))
    transforms = np.zeros((params.shape[0], model.n_segments, 4, 4))
    _forward_kinematics_kernel(params, *kernel_arrays(model), needed, transforms)
    return transforms


@njit(cache=True, nogil=True)
def _rotate_columns(matrix, axis, angle):
    """``matrix @ R_axis(angle)`` in place, for a 3x3 matrix (``geometry.axis_rotation_matrix``'s
    convention: only the two columns other than ``axis`` change)."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    c, s = np.cos(angle), np.sin(angle)
    for m in range(3):
        a, b = matrix[m, j], matrix[m, k]
        matrix[m, j] = a * c + b * s
        matrix[m, k] = b * c - a * s


@njit(cache=True, nogil=True)
def _forward_kinematics_kernel(params, parents, rest, offsets, dof_segments, dof_axes, dof_signs,
                               root_translation, root_rotation, root_axes, needed, out):
    """Fill ``out`` (P, J, 4, 4), zeros on entry, with the segment-to-world transforms of the
    ``needed`` segments (J,) (closed under parents; the others stay zeros).

    Per particle: each segment's local rotation is its rest rotation times its DOF rotations in
    DOF order; the root's world rotation is the intrinsic Euler product of ``root_axes``; every
    other segment is its parent's transform times (local rotation, parent-frame offset).
    """
    n_segments = parents.shape[0]
    local = np.empty((n_segments, 3, 3))
    for p in range(params.shape[0]):
        local[:] = rest
        for d in range(dof_segments.shape[0]):
            if dof_segments[d] >= 0 and needed[dof_segments[d]]:
                _rotate_columns(local[dof_segments[d]], dof_axes[d], dof_signs[d] * params[p, d])
        for j in range(n_segments):
            if not needed[j]:
                continue
            world = out[p, j]
            world[3, 3] = 1.0
            parent = parents[j]
            if parent < 0:
                base = np.eye(3)
                for n in range(3):
                    _rotate_columns(base, root_axes[n], params[p, root_rotation[n]])
                for m in range(3):
                    world[m, 3] = params[p, root_translation[m]]
            else:
                base = out[p, parent, :3, :3]
                for m in range(3):
                    world[m, 3] = out[p, parent, m, 3] + (base[m, 0] * offsets[j, 0] + base[m, 1] * offsets[j, 1]
                                                          + base[m, 2] * offsets[j, 2])
            for m in range(3):
                for c in range(3):
                    world[m, c] = base[m, 0] * local[j, 0, c] + base[m, 1] * local[j, 1, c] + base[m, 2] * local[j, 2, c]


def joint_positions(model: KinematicModel, transforms: np.ndarray) -> np.ndarray:
    """World positions of the joints (segment origins) followed by the sites.

    Parameters
    ----------
    transforms : ndarray of shape (P, J, 4, 4)
        From :func:`forward_kinematics`.

    Returns
    -------
    ndarray of shape (P, J + S, 3)
        Rows named by ``model.point_names``.
    """
    origins = transforms[:, :, :3, 3]
    seg = transforms[:, model.site_segments]  # (P, S, 4, 4)
    sites = np.einsum("psij,sj->psi", seg[..., :3, :3], model.site_positions) + seg[..., :3, 3]
    return np.concatenate([origins, sites], axis=1)


def check_cones(cones: np.ndarray) -> None:
    """Raise ValueError unless every row of ``cones`` (R, 4) is a finite ``(z0, z1, r0, r1)``
    with ``z0 < z1`` and non-negative radii (the rendered parts' rows of ``model.cones``)."""
    if not np.all(np.isfinite(cones)):
        raise ValueError("cones must be finite (pass only rendered parts)")
    if np.any(cones[:, 1] <= cones[:, 0]) or np.any(cones[:, 2:] < 0.0):
        raise ValueError("cones must have z0 < z1 and radii >= 0 (columns z0, z1, r0, r1)")


def clamp_to_limits(model: KinematicModel, params: np.ndarray) -> np.ndarray:
    """Parameters clipped into the joint limits.

    Parameters
    ----------
    params : ndarray of shape (P, D) (or (D,))

    Returns
    -------
    ndarray of the same shape
    """
    params = _check_last_dim(model, params)
    return np.clip(params, model.limits[:, 0], model.limits[:, 1])


def within_limits(model: KinematicModel, params: np.ndarray) -> np.ndarray:
    """Whether each parameter vector respects every limit (bounds inclusive; NaN is outside).

    Parameters
    ----------
    params : ndarray of shape (P, D) (or (D,))

    Returns
    -------
    ndarray of bool, shape (P,) (or a scalar for one vector)
    """
    params = _check_last_dim(model, params)
    return np.all((params >= model.limits[:, 0]) & (params <= model.limits[:, 1]), axis=-1)


def _check_last_dim(model: KinematicModel, params: np.ndarray) -> np.ndarray:
    params = np.asarray(params, dtype=np.float64)
    if params.ndim < 1 or params.shape[-1] != model.n_params:
        raise ValueError(
            f"Invalid params shape {params.shape} for model {model.name!r}: expected (P, {model.n_params})."
        )
    return params


def _check_params(model: KinematicModel, params: np.ndarray) -> np.ndarray:
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[1] != model.n_params:
        raise ValueError(
            f"Invalid params shape {params.shape} for model {model.name!r}: expected (P, {model.n_params})."
        )
    return params
