"""The HDF5 schema of results and ground-truth files: names, writer helpers, and readers.

The dataset names below are the contract that scripts and other tools rely on (DESIGN.md,
"Results file"); more datasets may be added beside them::

    /frames                 (F,)        frame indices into the capture
    /object/pose            (F, 6)      stick centre (mm) + rotation (rad); attrs: names
    /object/matrix          (F, 4, 4)   object-to-world transform (mm)
    /human/pose             (F, D)      body parameters; attrs: names
    /human/joints           (F, J, 3)   world joint positions, mm; attrs: names
    /human/contact          (F, 2)      lambda, rho along the stick axis (mm), NaN = no contact;
                                        attrs: names = [left, right], units = mm
    /human/contact_prob     (F, 2)      left, right
    /human/status           (F,)        0 = ok
    /eval/error             (F,)        Eq. 7
    /eval/error_per_view    (F, V)      attrs: views
    /baseline/human/..., /baseline/eval/...

Root attributes: ``schema_version``, ``units`` (``"mm"``), ``conventions`` (the text of
:data:`CONVENTIONS`), and what the writer is given (a synthetic capture's ``groundtruth.h5``:
scenario, seed, package version, subject dimensions as YAML text, ...).

Decisions
---------
- Files are **byte-for-byte reproducible**: the same inputs give identical bytes. No object
  stores a timestamp (``obj_track_times`` off for the file, every group and every dataset), the
  file format is pinned (:data:`LIBVER`: HDF5 1.10 objects, readable by HDF5 >= 1.10), attributes
  are written in sorted key order, and chunk shapes are a function of the data's shape only.
  (The bytes may still differ between HDF5 / h5py versions.)
- Files are written atomically: to a hidden temporary name beside the target, then renamed over
  it, so a reader never sees a half-written file and an existing file is replaced whole.
  Refusing to replace an existing file is the command line's decision (``--overwrite``).
- Frame-major datasets (every dataset with at least one dimension) are chunked along frames and
  resizable along them (``maxshape = (None, ...)``), so the tracker can append frame by frame.
  Float datasets fill with NaN: frames never written read as NaN.
- A ground-truth file may have no object (a scenario without the stick): then there is no
  ``/object`` group and the reader returns None for the object arrays.
- Reading errors are :class:`~hoitrack_cli.errors.CaptureError` naming the file and the dataset
  or attribute at fault (a ground truth is part of a capture).
"""

from __future__ import annotations

import math
import os
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import yaml

from .errors import CaptureError

__all__ = [
    "SCHEMA_VERSION",
    "LIBVER",
    "UNITS",
    "CONVENTIONS",
    "FRAMES",
    "HUMAN_POSE",
    "HUMAN_JOINTS",
    "HUMAN_CONTACT",
    "HUMAN_CONTACT_PROB",
    "HUMAN_STATUS",
    "OBJECT_POSE",
    "OBJECT_MATRIX",
    "EVAL_ERROR",
    "EVAL_ERROR_PER_VIEW",
    "BASELINE",
    "ATTR_NAMES",
    "ATTR_UNITS",
    "ATTR_VIEWS",
    "CONTACT_NAMES",
    "GroundTruth",
    "write_groundtruth",
    "read_groundtruth",
]

SCHEMA_VERSION = 1
"""Version of this schema, stored as the root attribute ``schema_version``."""
LIBVER = ("v110", "v110")
"""The HDF5 object format written (``h5py.File(libver=...)``), pinned for reproducible bytes."""
UNITS = "mm"

# Dataset paths, relative to the file root (a baseline run nests the human and eval ones under
# BASELINE).
FRAMES = "frames"
HUMAN_POSE = "human/pose"
HUMAN_JOINTS = "human/joints"
HUMAN_CONTACT = "human/contact"
HUMAN_CONTACT_PROB = "human/contact_prob"
HUMAN_STATUS = "human/status"
OBJECT_POSE = "object/pose"
OBJECT_MATRIX = "object/matrix"
EVAL_ERROR = "eval/error"
EVAL_ERROR_PER_VIEW = "eval/error_per_view"
BASELINE = "baseline"

# Attribute names.
ATTR_NAMES = "names"
ATTR_UNITS = "units"
ATTR_VIEWS = "views"
ROOT_SCHEMA_VERSION = "schema_version"
ROOT_UNITS = "units"
ROOT_CONVENTIONS = "conventions"
_RESERVED_ROOT_ATTRS = (ROOT_SCHEMA_VERSION, ROOT_UNITS, ROOT_CONVENTIONS)

CONTACT_NAMES = ("left", "right")

CONVENTIONS = """\
World units are millimetres; the world frame is right-handed, Z up, ground plane z = 0.
Cameras follow OpenCV: x_cam = R x_world + t, distortion (k1, k2, p1, p2, k3), pixel (0, 0) is
the centre of the top-left pixel, images are indexed [row, col].
Angles are radians.
Datasets are frame-major: the first axis runs over /frames (frame indices into the capture).
/human/pose holds the body parameters named by its 'names' attribute: root translation (mm), root
rotation and joint Euler angles (rad). /human/joints holds world joint positions (mm) named by
its 'names' attribute.
/object/pose holds the stick centre (mm) and rotation (rad, intrinsic zyz: azimuth, tilt, roll),
named by its 'names' attribute; /object/matrix the object-to-world transform (4 x 4, mm); the
stick's local z runs along its axis, origin at its centre.
/human/contact holds lambda (left hand) and rho (right hand): the contact point's position along
the stick's local z axis (mm, from its centre); NaN = that hand is not in contact.
"""
"""The text of the root attribute ``conventions``."""

# Frame-major datasets are chunked to about this many bytes (at most the frames present, at
# least one frame).
_CHUNK_BYTES = 64 * 1024


# --------------------------------------------------------------------------------------------
# Writing: generic helpers (the tracker's results writer reuses them)
# --------------------------------------------------------------------------------------------


def _create_file(path: Path) -> h5py.File:
    """A new, empty HDF5 file at ``path`` (which must not exist), without timestamps."""
    fcpl = h5py.h5p.create(h5py.h5p.FILE_CREATE)
    fcpl.set_obj_track_times(False)
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    bounds = {"earliest": h5py.h5f.LIBVER_EARLIEST, "v110": h5py.h5f.LIBVER_V110}
    fapl.set_libver_bounds(bounds[LIBVER[0]], bounds[LIBVER[1]])
    fid = h5py.h5f.create(os.fsencode(path), h5py.h5f.ACC_EXCL, fcpl=fcpl, fapl=fapl)
    return h5py.File(fid)


def _require_group(parent: h5py.Group, name: str) -> h5py.Group:
    """The group ``name`` (a path; intermediate groups are created) under ``parent``, created
    without timestamps."""
    group = parent
    for part in (p for p in name.split("/") if p):
        if part in group:
            group = group[part]
            if not isinstance(group, h5py.Group):
                raise ValueError(f"{group.name} exists and is not a group")
            continue
        gcpl = h5py.h5p.create(h5py.h5p.GROUP_CREATE)
        gcpl.set_obj_track_times(False)
        h5py.h5g.create(group.id, part.encode("utf-8"), gcpl=gcpl)
        group = group[part]
    return group


def _frame_chunks(shape: tuple[int, ...], itemsize: int, chunk_frames: int | None) -> tuple[int, ...]:
    rest = tuple(max(1, d) for d in shape[1:])
    if chunk_frames is None:
        per_frame = itemsize * math.prod(rest)
        chunk_frames = max(1, min(shape[0], _CHUNK_BYTES // max(1, per_frame)))
    return (int(chunk_frames),) + rest


def _write_dataset(
    group: h5py.Group,
    name: str,
    array,
    attrs: Mapping[str, Any] | None = None,
    *,
    chunk_frames: int | None = None,
) -> h5py.Dataset:
    """Write ``array`` as the dataset ``name`` (a path, groups created) under ``group``.

    Arrays with at least one dimension are frame-major: chunked along the first axis (about
    64 KiB a chunk unless ``chunk_frames`` is given) and resizable along it. Floats fill with
    NaN. No timestamps; attributes in sorted key order.

    Parameters
    ----------
    group : h5py.Group
    name : str
        E.g. ``"human/pose"``.
    array : array_like
        Numeric or bool.
    attrs : mapping, optional
        Attribute values (see :func:`_write_attrs`).
    chunk_frames : int, optional
        Frames per chunk (for a dataset that starts empty and grows).

    Returns
    -------
    h5py.Dataset
    """
    array = np.asarray(array)
    if array.dtype.kind not in "biuf":
        raise ValueError(f"dataset {name!r}: numeric or bool data expected, got dtype {array.dtype}")
    parent, _, leaf = name.strip("/").rpartition("/")
    target = _require_group(group, parent) if parent else group
    options: dict[str, Any] = {"track_times": False}
    if array.ndim >= 1:
        options["chunks"] = _frame_chunks(array.shape, array.dtype.itemsize, chunk_frames)
        options["maxshape"] = (None,) + array.shape[1:]
    if array.dtype.kind == "f":
        options["fillvalue"] = np.nan
    dataset = target.create_dataset(leaf, data=array, **options)
    _write_attrs(dataset, attrs or {})
    return dataset


def _attr_value(key: str, value: Any):
    if value is None:
        raise ValueError(f"attribute {key!r}: None cannot be stored (leave the attribute out)")
    if isinstance(value, Mapping):
        return yaml.safe_dump(_plain(value), sort_keys=False, allow_unicode=True)
    if isinstance(value, (str, bytes)):
        return value
    if isinstance(value, (bool, np.bool_)):
        return np.bool_(value)
    if isinstance(value, (int, np.integer)):
        return np.int64(value)
    if isinstance(value, (float, np.floating)):
        return np.float64(value)
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
        return value
    if isinstance(value, (Sequence, np.ndarray)):
        items = list(value)
        if all(isinstance(v, str) for v in items):
            return np.array(items, dtype=h5py.string_dtype("utf-8"))
        array = np.asarray(items)
        if array.dtype.kind in "biuf":
            return array
    raise ValueError(f"attribute {key!r}: cannot store a value of type {type(value).__name__}")


def _plain(value):
    """Numpy scalars and arrays inside a mapping as plain Python, for YAML."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _write_attrs(obj: h5py.HLObject, attrs: Mapping[str, Any]) -> None:
    """Write attributes in sorted key order.

    Values: str; int, float, bool (numpy scalars too); a sequence of str (a string array); a
    numeric array or sequence; a mapping (stored as YAML text).
    """
    for key in sorted(attrs):
        obj.attrs[key] = _attr_value(key, attrs[key])


def _atomic_write(path: str | Path, fill) -> Path:
    """Create the HDF5 file ``path`` by ``fill(file)`` on a temporary name, then rename it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with _create_file(tmp) as f:
            fill(f)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


# --------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The truth of a synthetic capture (``groundtruth.h5``).

    Attributes
    ----------
    frames : ndarray of int64, shape (F,)
    human_pose : ndarray of float64, shape (F, D)
    param_names : tuple of str
        D names.
    joints : ndarray of float64, shape (F, J, 3)
        World joint positions, mm.
    joint_names : tuple of str
        J names.
    object_pose : ndarray of float64, shape (F, 6), or None
        Stick centre (mm) + rotation; None when the capture has no object.
    object_param_names : tuple of str, or None
    object_matrix : ndarray of float64, shape (F, 4, 4), or None
    contact : ndarray of float64, shape (F, 2)
        lambda (left), rho (right) along the stick axis, mm; NaN = no contact.
    attrs : dict
        The root attributes (``schema_version``, ``units``, ``conventions`` and the writer's).
    """

    frames: np.ndarray
    human_pose: np.ndarray
    param_names: tuple[str, ...]
    joints: np.ndarray
    joint_names: tuple[str, ...]
    object_pose: np.ndarray | None
    object_param_names: tuple[str, ...] | None
    object_matrix: np.ndarray | None
    contact: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])


def _check_array(name: str, value, shape: tuple, *, finite: bool = True, dtype=np.float64) -> np.ndarray:
    """``value`` as an array of ``shape`` (None entries: any size), or ValueError naming ``name``."""
    try:
        array = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not numeric") from None
    expected = "(" + ", ".join("*" if d is None else str(d) for d in shape) + ")"
    if array.ndim != len(shape) or any(d is not None and a != d for a, d in zip(array.shape, shape)):
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    if finite and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array


def _check_names(name: str, names, count: int) -> tuple[str, ...]:
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{name} must be a sequence of str")
    names = tuple(names)
    if len(names) != count:
        raise ValueError(f"{name}: {len(names)} names for {count} columns")
    return names


def write_groundtruth(
    path: str | Path,
    *,
    frames,
    human_pose,
    param_names: Sequence[str],
    joints,
    joint_names: Sequence[str],
    object_pose,
    object_param_names: Sequence[str] | None,
    object_matrix,
    contact,
    attrs: Mapping[str, Any] | None = None,
) -> Path:
    """Write a synthetic capture's ground truth, reproducibly and atomically.

    Parameters
    ----------
    path : str or Path
        Parent folders are created; an existing file is replaced.
    frames : array_like of int, shape (F,)
    human_pose : array_like, shape (F, D)
    param_names : sequence of D str
    joints : array_like, shape (F, J, 3)
        World joint positions, mm.
    joint_names : sequence of J str
    object_pose : array_like, shape (F, 6), or None
        None (with ``object_param_names`` and ``object_matrix``) for a capture without object.
    object_param_names : sequence of 6 str, or None
    object_matrix : array_like, shape (F, 4, 4), or None
    contact : array_like, shape (F, 2)
        lambda, rho in mm; NaN = no contact.
    attrs : mapping, optional
        Extra root attributes (e.g. ``scenario``, ``seed``, ``version``, ``subject`` as YAML
        text; a mapping value is stored as YAML text). ``schema_version``, ``units`` and
        ``conventions`` are the writer's own.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Naming the argument whose shape, names or values are wrong.
    """
    frames_in = np.asarray(frames)
    if frames_in.ndim != 1:
        raise ValueError(f"frames must have shape (F,), got {frames_in.shape}")
    kind = frames_in.dtype.kind
    integral = kind in "iu" or (kind == "f" and bool(np.all(frames_in == np.round(frames_in))))
    if not integral:
        raise ValueError("frames must be integer frame indices")
    n = frames_in.shape[0]
    frames_arr = frames_in.astype(np.int64)
    pose = _check_array("human_pose", human_pose, (n, None))
    names = _check_names("param_names", param_names, pose.shape[1])
    joints_arr = _check_array("joints", joints, (n, None, 3))
    joint_names_t = _check_names("joint_names", joint_names, joints_arr.shape[1])
    contact_arr = _check_array("contact", contact, (n, 2), finite=False)
    if np.any(np.isinf(contact_arr)):
        raise ValueError("contact must be finite or NaN (no contact)")
    given = (object_pose is not None, object_param_names is not None, object_matrix is not None)
    if any(given) and not all(given):
        raise ValueError("object_pose, object_param_names and object_matrix must be given together (or all None)")
    if all(given):
        object_pose_arr = _check_array("object_pose", object_pose, (n, 6))
        object_names = _check_names("object_param_names", object_param_names, 6)
        object_matrix_arr = _check_array("object_matrix", object_matrix, (n, 4, 4))
    attrs = dict(attrs or {})
    reserved = sorted(set(attrs) & set(_RESERVED_ROOT_ATTRS))
    if reserved:
        raise ValueError(f"attrs: {', '.join(reserved)} are written by the schema itself")
    for key, value in attrs.items():  # fail before any file is created
        if not isinstance(key, str):
            raise ValueError(f"attrs: keys must be str, got {key!r}")
        _attr_value(key, value)

    def fill(f: h5py.File) -> None:
        root = {ROOT_SCHEMA_VERSION: SCHEMA_VERSION, ROOT_UNITS: UNITS, ROOT_CONVENTIONS: CONVENTIONS}
        _write_attrs(f, {**root, **attrs})
        _write_dataset(f, FRAMES, frames_arr)
        _write_dataset(f, HUMAN_POSE, pose, {ATTR_NAMES: list(names)})
        _write_dataset(f, HUMAN_JOINTS, joints_arr, {ATTR_NAMES: list(joint_names_t), ATTR_UNITS: UNITS})
        _write_dataset(f, HUMAN_CONTACT, contact_arr, {ATTR_NAMES: list(CONTACT_NAMES), ATTR_UNITS: UNITS})
        if all(given):
            _write_dataset(f, OBJECT_POSE, object_pose_arr, {ATTR_NAMES: list(object_names)})
            _write_dataset(f, OBJECT_MATRIX, object_matrix_arr, {ATTR_UNITS: UNITS})

    return _atomic_write(path, fill)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _open(path: Path) -> h5py.File:
    if not path.is_file():
        raise CaptureError(f"{path}: no such file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise CaptureError(f"{path}: not a readable HDF5 file ({exc})") from None


def _read_dataset(f: h5py.File, name: str, path: Path, ndim: int) -> np.ndarray:
    item = f.get(name)
    if not isinstance(item, h5py.Dataset):
        what = "is not a dataset" if item is not None else "is missing"
        raise CaptureError(f"{path}: dataset /{name} {what}")
    data = item[()]
    if np.ndim(data) != ndim:
        raise CaptureError(f"{path}: dataset /{name} has {np.ndim(data)} dimensions, expected {ndim}")
    return np.asarray(data)


def _read_names(f: h5py.File, name: str, path: Path, count: int) -> tuple[str, ...]:
    raw = f[name].attrs.get(ATTR_NAMES)
    if raw is None:
        raise CaptureError(f"{path}: dataset /{name} has no '{ATTR_NAMES}' attribute")
    names = tuple(_plain_attr(raw)) if not isinstance(raw, str) else (raw,)
    if len(names) != count or not all(isinstance(n, str) for n in names):
        raise CaptureError(f"{path}: /{name} attribute '{ATTR_NAMES}' has {len(names)} entries for {count} columns")
    return names


def _plain_attr(value):
    """An attribute as plain Python: str, int, float, bool, list of str; numeric arrays stay."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "OSU":
            return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in value.tolist()]
        return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_groundtruth(path: str | Path) -> GroundTruth:
    """Read a ``groundtruth.h5`` written by :func:`write_groundtruth`.

    Raises
    ------
    CaptureError
        Naming the file and the missing or malformed dataset or attribute.
    """
    path = Path(path)
    with _open(path) as f:
        version = f.attrs.get(ROOT_SCHEMA_VERSION)
        if version is None:
            raise CaptureError(f"{path}: no '{ROOT_SCHEMA_VERSION}' root attribute (not a hoitrack file?)")
        if int(version) > SCHEMA_VERSION:
            raise CaptureError(
                f"{path}: schema version {int(version)} is newer than this hoitrack reads ({SCHEMA_VERSION})"
            )
        frames = _read_dataset(f, FRAMES, path, 1).astype(np.int64)
        pose = _read_dataset(f, HUMAN_POSE, path, 2)
        joints = _read_dataset(f, HUMAN_JOINTS, path, 3)
        contact = _read_dataset(f, HUMAN_CONTACT, path, 2)
        param_names = _read_names(f, HUMAN_POSE, path, pose.shape[1])
        joint_names = _read_names(f, HUMAN_JOINTS, path, joints.shape[1])
        object_pose = object_matrix = object_names = None
        if OBJECT_POSE.split("/")[0] in f:
            object_pose = _read_dataset(f, OBJECT_POSE, path, 2)
            object_matrix = _read_dataset(f, OBJECT_MATRIX, path, 3)
            object_names = _read_names(f, OBJECT_POSE, path, object_pose.shape[1])
        attrs = {key: _plain_attr(f.attrs[key]) for key in sorted(f.attrs)}
    n = frames.shape[0]
    shapes = {HUMAN_POSE: pose.shape, HUMAN_JOINTS: joints.shape, HUMAN_CONTACT: contact.shape}
    if object_pose is not None:
        shapes.update({OBJECT_POSE: object_pose.shape, OBJECT_MATRIX: object_matrix.shape})
    for name, shape in shapes.items():
        if shape[0] != n:
            raise CaptureError(f"{path}: dataset /{name} has {shape[0]} frames, /{FRAMES} has {n}")
    checks = [(HUMAN_JOINTS, joints.shape[2:], (3,)), (HUMAN_CONTACT, contact.shape[1:], (2,))]
    if object_pose is not None:
        checks += [(OBJECT_POSE, object_pose.shape[1:], (6,)), (OBJECT_MATRIX, object_matrix.shape[1:], (4, 4))]
    for name, actual, expected in checks:
        if tuple(actual) != expected:
            wanted = ", ".join(map(str, expected))
            raise CaptureError(f"{path}: dataset /{name} has shape {shapes[name]}, expected (F, {wanted})")
    return GroundTruth(
        frames=frames,
        human_pose=pose,
        param_names=param_names,
        joints=joints,
        joint_names=joint_names,
        object_pose=object_pose,
        object_param_names=object_names,
        object_matrix=object_matrix,
        contact=contact,
        attrs=attrs,
    )
