"""Tracking results: the writer (an observer of the tracker) and the reader."""

from __future__ import annotations

import dataclasses
import enum
import errno
import fcntl
import math
import os
import shutil
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import yaml

from ... import __version__
from ...core.errors import CaptureError, DiskFullError, InputError
from .groundtruth import (
    _plain_attr,
    _read_names,
)
from .schema import (
    ATTR_NAMES,
    ATTR_UNITS,
    ATTR_VIEWS,
    BASELINE,
    CONTACT_NAMES,
    CONVENTIONS,
    EVAL_ERROR,
    EVAL_ERROR_PER_VIEW,
    FRAMES,
    HUMAN_CONTACT,
    HUMAN_CONTACT_PROB,
    HUMAN_JOINTS,
    HUMAN_POSE,
    HUMAN_STATUS,
    OBJECT_MATRIX,
    OBJECT_POSE,
    ROOT_CONVENTIONS,
    ROOT_SCHEMA_VERSION,
    ROOT_UNITS,
    SCHEMA_VERSION,
    UNITS,
    _create_file,
    _plain,
    _write_attrs,
    _write_dataset,
)

# --------------------------------------------------------------------------------------------
# Tracking results: the writer (an observer of the tracker) and the reader
# --------------------------------------------------------------------------------------------

RESULTS_LIBVER = ("earliest", "v110")
"""The object formats of a results file (``h5py.File(libver=...)``).

The low bound is ``"earliest"`` (superblock version 0), not :data:`LIBVER`'s ``"v110"``: a
version-3 superblock carries "file open for writing" flags, and a writer killed before closing
(SIGKILL, a crash, a power cut) leaves them set, so that every HDF5 reader (plain h5py too) then
refuses the file until ``h5clear`` is run on it. Results must stay readable after exactly that.
"""

HUMAN_ESS = "human/ess"
HUMAN_REJECTIONS = "human/rejections"
HUMAN_CONFIDENCE = "human/confidence"
HUMAN_CONFIDENCE_TERMS = "human/confidence_terms"
CONFIDENCE_TERM_NAMES = ("fit", "view_spread", "ess_fraction", "joint_speed_mm_s")
"""The columns of ``/human/confidence_terms`` (:mod:`hoitrack_cli.tracking.confidence`)."""
OBJECT_ESS = "object/ess"
OBJECT_ERROR = "object/error"

ROOT_SEED = "seed"
ROOT_CONFIG = "config"
ROOT_VERSION = "version"
ROOT_VIEWS = "views"
ROOT_HELDOUT_VIEWS = "heldout_views"
ROOT_PARAM_NAMES = "param_names"
ROOT_JOINT_NAMES = "joint_names"
ROOT_OBJECT_PARAM_NAMES = "object_param_names"
ROOT_RUNS = "runs"
ROOT_RUN_LABELS = "run_labels"
ROOT_INIT_VIEWS = "init_views"
ROOT_COMPLETE = "complete"
ROOT_FRAMES_WRITTEN = "frames_written"

SUBJECT = "subject"
"""Group of the body's dimensions the run tracked with (issue 16): datasets ``lengths`` (J,) and
``radii`` (J, 2) in mm (NaN: a segment not rendered), attributes ``segment_names``, ``source``
(``capture.yaml`` or how it was estimated) and ``subject`` (YAML of the mapping that rebuilds the
model: ``body_model(yaml.safe_load(...))``). A file written before it has none: its model is the
capture's subject."""

CHECKPOINT = "checkpoint"
"""Group of the filters' last particle sets (``/checkpoint/slot0``, ``/checkpoint/slot1``), for
an exact ``--resume``; not part of the results a reader reads."""

RUN_MAIN = ""
"""The main run (with object context when it has an object); its datasets sit at the root
(``/human/...``, ``/eval/...``)."""

LABEL_OBJECT_CONTEXT = "object_context"
LABEL_HUMAN = "human"
LABEL_HAND = "hand"
LEGACY_RUN_LABELS = {RUN_MAIN: LABEL_OBJECT_CONTEXT, BASELINE: BASELINE}
"""The labels of a file written before the ``run_labels`` attribute: every main run was called
``object_context``, with an object or not (kept so that old files read as they always did)."""

# Frames per chunk of the growing datasets: a 200-frame capture fills a few chunks, and a
# flush rewrites at most one partial chunk per dataset (about 30 KiB for /human/joints).
_APPEND_CHUNK_FRAMES = 64

# Free space a frame's write needs, beyond what it is expected to take: HDF5 may crash or leave
# a corrupt file once a write fails with ENOSPC, so a write is never started without room for
# it. A frame's growth is lumpy (a new chunk of every dataset every 64 rows, the checkpoint's
# slots), hence the factor over the largest growth seen and the fixed reserve for metadata.
_DISK_GROWTH_FACTOR = 4
_DISK_RESERVE_BYTES = 1 << 20


class ResultsFileError(InputError):
    """A results file is missing, malformed, incomplete, or in the way of a new run; the message
    names the file and the problem (CLI exit code 2, like every :class:`InputError`)."""


class Status(enum.IntFlag):
    """Per-frame status of a run's human track (``/human/status``): 0 = ok, else a sum of flags.

    The codes are bits, so one frame can report several problems; a reader tests bits
    (``status & Status.EMPTY_SILHOUETTE``) and treats any nonzero value as "look at this frame".
    The dataset carries the table as CF-style attributes ``flag_masks`` / ``flag_meanings``.
    Bits may be added in later schema versions; none is ever renumbered.
    """

    OK = 0
    REJECTION_BOUND = 1
    """The contact / interpenetration rejection sampling (Eq. 5-6) hit its retry bound for at
    least one particle: that particle kept its last draw, which may violate the constraints."""
    EMPTY_SILHOUETTE = 2
    """The tracking view's observed silhouette was empty: no measurement update, the pose is the
    motion model's prediction."""
    DEGENERATE_WEIGHTS = 4
    """In some annealing layer every particle weight was zero or not finite: the weights were
    reset to uniform (the frame's estimate is unreliable)."""
    LOST = 8
    """The loss detector judged the tracked body lost (``human.recovery``; the tests that failed
    are in ``/human/confidence_terms``): the frame was searched again from its silhouettes."""
    RECOVERED = 16
    """The re-initialisation of a lost frame found a pose that passes the fit tests: it is the
    frame's estimate and the particle set was re-seeded at it (always with :attr:`LOST`)."""


_STATUS_FLAGS = tuple(s for s in Status if s.value)
_STATUS_MASK = int(sum(s.value for s in _STATUS_FLAGS))
_STATUS_ATTRS = {
    "flag_masks": np.array([s.value for s in _STATUS_FLAGS], dtype=np.int32),
    "flag_meanings": " ".join(s.name.lower() for s in _STATUS_FLAGS),
    "description": "0 = ok; otherwise a bitwise OR of flag_masks (see hoitrack_cli.io.results.Status)",
}


CONFIDENCE_DESCRIPTION = ("1 - the largest ratio of a loss indicator to its threshold, clipped to [0, 1]; "
                          "0 = judged lost (hoitrack_cli.tracking.confidence)")


def _run_path(run: str, name: str) -> str:
    """The path of the dataset ``name`` (e.g. ``"human/pose"``) of the run ``run``."""
    return f"{run}/{name}" if run else name


def _as_vector(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as float64 of ``shape`` (None / omitted: all NaN)."""
    if value is None:
        return np.full(shape, np.nan)
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not numeric") from None
    if array.shape != shape:
        expected = "(" + ", ".join(map(str, shape)) + (",)" if len(shape) == 1 else ")")
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    return array


def _as_scalar(name: str, value, *, integer: bool = False):
    if integer:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an int, got {value!r}")
        return int(value)
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None


@dataclass(frozen=True, eq=False)
class RunRecord:
    """One frame of one run's human track and its evaluation (the ``human/`` and ``eval/``
    rows). Shapes are checked against the file by :meth:`ResultsWriter.append`.

    Attributes
    ----------
    pose : array_like, shape (D,)
        Body parameters in the order of the writer's ``param_names``.
    joints : array_like, shape (J, 3)
        World joint positions, mm, in the order of ``joint_names``.
    contact : array_like, shape (2,), optional
        lambda (left hand), rho (right hand) along the stick axis, mm; NaN = no contact.
        Omitted: no contact (NaN, NaN), e.g. for the baseline run.
    contact_prob : array_like, shape (2,), optional
        Probability of contact, left and right. Omitted: NaN.
    status : int or Status
        0 = ok, else a bitwise OR of :class:`Status` flags.
    ess : float
        Effective sample size after the last layer's weighting (NaN: not known).
    rejections : int
        Samples rejected by the contact and interpenetration constraints in this frame.
    error : float
        Eq. 7: mean over the held-out views of 1 - IoU (NaN: no held-out view).
    error_per_view : array_like, shape (V,), optional
        1 - IoU per view, in the order of the writer's ``views`` (all views, not only the
        held-out ones). Omitted: NaN.
    confidence : float
        In [0, 1]: the margin of the frame's estimate to the loss detector's nearest threshold
        (0 = judged lost; NaN: not assessed). Ignored by a file without ``/human/confidence``
        (one written before it, resumed).
    confidence_terms : array_like, shape (4,), optional
        The detector's indicators, :data:`CONFIDENCE_TERM_NAMES`. Omitted: NaN.
    """

    pose: Any
    joints: Any
    contact: Any = None
    contact_prob: Any = None
    status: int = Status.OK
    ess: float = math.nan
    rejections: int = 0
    error: float = math.nan
    error_per_view: Any = None
    confidence: float = math.nan
    confidence_terms: Any = None


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """Everything written for one capture frame: one row of every dataset of a results file.

    Attributes
    ----------
    frame : int
        The frame index into the capture (``/frames``); increasing from row to row.
    runs : mapping of str to RunRecord
        One record per run of the file: ``{"": ...}``, or ``{"": ..., "baseline": ...}`` in
        compare mode (both runs advance in lock step, a row holds both).
    object_pose : array_like, shape (6,), or None
        Stick centre (mm) + rotation (rad); None when the file has no object.
    object_matrix : array_like, shape (4, 4), or None
        Object-to-world transform (mm).
    object_ess : float
        The object filter's effective sample size.
    object_error : float
        Mean over the object views of 1 - IoU of the estimate.
    """

    frame: int
    runs: Mapping[str, RunRecord]
    object_pose: Any = None
    object_matrix: Any = None
    object_ess: float = math.nan
    object_error: float = math.nan

    def __post_init__(self) -> None:
        if isinstance(self.runs, RunRecord) or not isinstance(self.runs, Mapping):
            raise ValueError('runs must be a mapping of run name to RunRecord, e.g. {"": record}')
        for name, record in self.runs.items():
            if not isinstance(record, RunRecord):
                raise ValueError(f"runs[{name!r}] must be a RunRecord, got {type(record).__name__}")
        object.__setattr__(self, "runs", types.MappingProxyType(dict(self.runs)))


@dataclass(frozen=True)
class _Layout:
    """What a results file holds, beyond its rows: names, dimensions and runs."""

    param_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    object_param_names: tuple[str, ...] | None
    views: tuple[str, ...]
    heldout_views: tuple[str, ...]
    runs: tuple[str, ...]
    run_labels: tuple[str, ...] = ()
    """Parallel to ``runs``: what each run is (``object_context``, ``human``, ``hand``,
    ``baseline``); () = a file from before the attribute (:data:`LEGACY_RUN_LABELS`)."""
    confidence: bool = True
    """The runs have ``human/confidence`` and ``human/confidence_terms`` (false: a file written
    before them)."""

    def datasets(self) -> dict[str, tuple[np.dtype, tuple[int, ...], dict[str, Any]]]:
        """Every frame-major dataset: path -> (dtype, per-frame shape, attributes), in the
        order they are created and written."""
        f64, i64, i32 = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.int32)
        contact_attrs = {ATTR_NAMES: list(CONTACT_NAMES), ATTR_UNITS: UNITS}
        table: dict[str, tuple[np.dtype, tuple[int, ...], dict[str, Any]]] = {FRAMES: (i64, (), {})}
        if self.object_param_names is not None:
            table[OBJECT_POSE] = (f64, (6,), {ATTR_NAMES: list(self.object_param_names)})
            table[OBJECT_MATRIX] = (f64, (4, 4), {ATTR_UNITS: UNITS})
            table[OBJECT_ESS] = (f64, (), {})
            table[OBJECT_ERROR] = (f64, (), {})
        for run in self.runs:
            rows = {
                HUMAN_POSE: (f64, (len(self.param_names),), {ATTR_NAMES: list(self.param_names)}),
                HUMAN_JOINTS: (f64, (len(self.joint_names), 3),
                               {ATTR_NAMES: list(self.joint_names), ATTR_UNITS: UNITS}),
                HUMAN_CONTACT: (f64, (2,), contact_attrs),
                HUMAN_CONTACT_PROB: (f64, (2,), {ATTR_NAMES: list(CONTACT_NAMES)}),
                HUMAN_STATUS: (i32, (), _STATUS_ATTRS),
                HUMAN_ESS: (f64, (), {}),
                HUMAN_REJECTIONS: (i64, (), {}),
                EVAL_ERROR: (f64, (), {ATTR_VIEWS: list(self.heldout_views)} if self.heldout_views else {}),
                EVAL_ERROR_PER_VIEW: (f64, (len(self.views),), {ATTR_VIEWS: list(self.views)}),
            }
            if self.confidence:
                rows[HUMAN_CONFIDENCE] = (f64, (), {"description": CONFIDENCE_DESCRIPTION})
                rows[HUMAN_CONFIDENCE_TERMS] = (f64, (len(CONFIDENCE_TERM_NAMES),),
                                                {ATTR_NAMES: list(CONFIDENCE_TERM_NAMES)})
            table.update({_run_path(run, name): spec for name, spec in rows.items()})
        return table

    def root_names(self) -> dict[str, Any]:
        names = {
            ROOT_VIEWS: list(self.views),
            ROOT_HELDOUT_VIEWS: list(self.heldout_views),
            ROOT_PARAM_NAMES: list(self.param_names),
            ROOT_JOINT_NAMES: list(self.joint_names),
            ROOT_RUNS: list(self.runs),
        }
        if self.run_labels:
            names[ROOT_RUN_LABELS] = list(self.run_labels)
        if self.object_param_names is not None:
            names[ROOT_OBJECT_PARAM_NAMES] = list(self.object_param_names)
        return names


def _check_unique_names(name: str, names, count: int | None = None) -> tuple[str, ...]:
    if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"{name} must be a sequence of non-empty str")
    names = tuple(names)
    if count is not None and len(names) != count:
        raise ValueError(f"{name}: {len(names)} names, expected {count}")
    if not names:
        raise ValueError(f"{name} must not be empty")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"{name}: duplicate names {', '.join(duplicates)}")
    return names


def _check_runs(runs) -> tuple[str, ...]:
    if isinstance(runs, str) or not all(isinstance(r, str) for r in runs):
        raise ValueError('runs must be a sequence of str, e.g. ("",) or ("", "baseline")')
    runs = tuple(runs)
    if not runs or len(set(runs)) != len(runs):
        raise ValueError(f"runs must be non-empty and unique, got {runs!r}")
    taken = {FRAMES, "object", "human", "eval"}
    for run in runs:
        if run and (run in taken or not run.isidentifier()):
            raise ValueError(f"runs: {run!r} is not a valid run name (an identifier other than {sorted(taken)})")
    return runs


def _check_run_labels(labels, runs: tuple[str, ...]) -> tuple[str, ...]:
    """``labels`` checked against ``runs`` (one identifier per run, unique); None = the legacy ones."""
    if labels is None:
        return tuple(LEGACY_RUN_LABELS.get(r, r) for r in runs)
    if isinstance(labels, str) or not all(isinstance(x, str) and x.isidentifier() for x in labels):
        raise ValueError(f'run_labels must be a sequence of identifiers, e.g. ("human",), got {labels!r}')
    labels = tuple(labels)
    if len(labels) != len(runs) or len(set(labels)) != len(labels):
        raise ValueError(f"run_labels: expected {len(runs)} unique labels (one per run {list(runs)}), got {labels!r}")
    return labels


def _config_differences(stored: str, given: str, limit: int = 5) -> list[str]:
    """Key paths (``human.particles: file has 100, this run has 200``) where two YAML config
    texts differ; [] when they load equal."""
    try:
        old, new = yaml.safe_load(stored), yaml.safe_load(given)
    except yaml.YAMLError:
        return [] if stored == given else ["the config texts differ (one is not valid YAML)"]
    found: list[str] = []

    def walk(a, b, where: str) -> None:
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            for key in list(a) + [k for k in b if k not in a]:
                here = f"{where}.{key}" if where else str(key)
                if key not in b:
                    found.append(f"{here}: in the file, not in this run's config")
                elif key not in a:
                    found.append(f"{here}: in this run's config, not in the file")
                else:
                    walk(a[key], b[key], here)
        elif a != b:
            found.append(f"{where or '(config)'}: file has {a!r}, this run has {b!r}")

    walk(old, new, "")
    if len(found) > limit:
        found = found[:limit] + [f"... and {len(found) - limit} more"]
    return found


def _free_bytes(folder: Path) -> int:
    """Free bytes on the file system of ``folder`` (the disk-full probe; tests replace it)."""
    return shutil.disk_usage(folder).free


def _partial_path(path: Path) -> Path:
    """The temporary name beside ``path`` that a replacing run writes before its first frame."""
    return path.with_name(f".{path.name}.partial-{os.getpid()}")


def _lock_holders(path: Path) -> list[int]:
    """Process ids holding an flock on ``path`` (``/proc/locks``; [] where it cannot be read)."""
    try:
        st = os.stat(path)
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return []
    key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids = []
    for line in lines:
        fields = line.split()
        if "->" in fields:  # a waiter ("1: -> FLOCK ..."), not a holder
            continue
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == key and fields[4].isdigit():
            pids.append(int(fields[4]))
    return sorted(set(pids) - {os.getpid()})


def _write_lock_holder(path: Path) -> str | None:
    """Who holds ``path`` open for writing, None when nobody does.

    HDF5 takes an exclusive flock on a file it opens for writing (readers take a shared one),
    so a shared, non-blocking flock of our own fails exactly while some process writes it.
    """
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
            return None
        pids = _lock_holders(path)
        return f"process {', '.join(map(str, pids))} holds it open" if pids else "another process holds it open"
    finally:
        os.close(fd)  # also drops our probe's lock
    return None


def _locked_message(path: Path, holder: str) -> str:
    return f"{path}: open for writing in another process ({holder}; a run in progress?)"


def _store_checkpoint_array(group: h5py.Group, name: str, array: np.ndarray) -> h5py.Dataset:
    """Write ``array`` as ``group[name]``: in place if a dataset of its shape and dtype is there,
    else as a new dataset (replacing whatever was there)."""
    existing = group.get(name)
    if isinstance(existing, h5py.Dataset) and existing.shape == array.shape and existing.dtype == array.dtype:
        existing[...] = array
        return existing
    if existing is not None:
        del group[name]
    return group.create_dataset(name, data=array, track_times=False)


def check_replaceable(path: str | Path) -> None:
    """Refuse to replace ``path`` (``--overwrite``) unless it is a hoitrack results file that no
    other process is writing.

    Raises
    ------
    ResultsFileError
        ``path`` is not a file, is open for writing in another process (naming it where
        ``/proc/locks`` tells), is not HDF5, or is an HDF5 file without the root attributes only
        a results file carries (a ground truth, another tool's file).
    """
    path = Path(path)
    if path.is_symlink() or not path.is_file():
        raise ResultsFileError(f"{path}: exists and is not a file; not replacing it")
    holder = _write_lock_holder(path)
    if holder is not None:
        raise ResultsFileError(_locked_message(path, holder) + "; not replacing it")
    if not h5py.is_hdf5(path):
        raise ResultsFileError(f"{path}: not a hoitrack results file (not HDF5); --overwrite replaces only results files")
    try:
        with _open_results(path, "r") as f:
            missing = [k for k in (ROOT_SCHEMA_VERSION, ROOT_FRAMES_WRITTEN, ROOT_COMPLETE, ROOT_RUNS)
                       if k not in f.attrs]
    except ResultsFileError as exc:  # damaged: nothing tells that it is a results file
        raise ResultsFileError(f"{exc}; not replacing it (delete it by hand if it is a damaged results file)") from None
    if missing:
        raise ResultsFileError(
            f"{path}: not a hoitrack results file (no root attribute {', '.join(repr(k) for k in missing)}; "
            "a ground truth?); --overwrite replaces only results files"
        )


class _GrowingDataset:
    """A frame-major dataset of an open results file, with its row shape read once.

    The per-frame append without h5py's per-call lookups: :meth:`h5py.Dataset.resize` re-reads
    the shape and chunks from HDF5 on every call, where the new extent is known here. The row
    itself is still written by ``Dataset.__setitem__`` (the same conversion and selection)."""

    __slots__ = ("dataset", "row_shape")

    def __init__(self, dataset: h5py.Dataset):
        self.dataset = dataset
        self.row_shape: tuple[int, ...] = dataset.shape[1:]

    def write_row(self, index: int, row) -> None:
        """Grow the dataset to ``index + 1`` rows and write ``row`` as its last."""
        self.dataset.id.set_extent((index + 1,) + self.row_shape)
        self.dataset[index] = row


class _CheckpointArray:
    """One array of a checkpoint slot: the dataset, and its shape and dtype as last written."""

    __slots__ = ("dataset", "dtype", "shape")

    def __init__(self, dataset: h5py.Dataset):
        self.dataset = dataset
        self.shape: tuple[int, ...] = dataset.shape
        self.dtype: np.dtype = dataset.dtype

    def fits(self, array: np.ndarray) -> bool:
        return array.shape == self.shape and array.dtype == self.dtype


class _CheckpointSlot:
    """An open ``/checkpoint/slotK`` group: its ``frame`` tag (int64, opened once and written in
    place) and the arrays written to it by this writer."""

    __slots__ = ("arrays", "frame_tag", "group")

    def __init__(self, group: h5py.Group):
        self.group = group
        group.attrs["frame"] = np.int64(-1)  # (re)created as an int64 scalar: invalid until written
        self.frame_tag = h5py.h5a.open(group.id, b"frame")
        self.arrays: dict[str, _CheckpointArray] = {}

    def tag(self, frame: int) -> None:
        self.frame_tag.write(np.asarray(frame, dtype=np.int64))


class ResultsWriter:
    """Writes a tracking run's results file frame by frame; the tracker's progress observer.

    The tracker never sees this class (it imports no h5py): it reports each finished frame
    through its progress callback and the caller turns that into a :class:`FrameRecord`::

        with ResultsWriter.create(cfg.output, param_names=..., ..., overwrite=args.overwrite) as out:
            track(..., progress=lambda step: out.append(record_from(step)))
            out.close(complete=True)

    Leaving the ``with`` block any other way (Ctrl-C, an exception) closes the file with the
    frames written so far and ``complete`` false; :meth:`resume` continues it.

    Durability: :meth:`append` writes every dataset's new row and flushes, then raises the root
    attribute ``frames_written`` and flushes again. A reader (and :meth:`resume`) trusts only the
    first ``frames_written`` rows, so a process killed at any point between two flushes leaves
    a file whose last row is complete or absent. HDF5 keeps no journal: a kill *during* a flush
    (milliseconds) or a power cut before the OS writes its buffers can still damage the file.

    Why (almost) no temporary file (unlike :func:`write_groundtruth`): a run takes minutes to
    hours and its partial results are worth keeping and continuing, so the file is written in
    place, and append-only: rows are only ever added, past ``frames_written``. Only a run that
    replaces a results file (``overwrite``) starts on a temporary name beside it
    (``.NAME.partial-PID``) and renames it over the old file once its first frame is flushed: a
    run that fails or is interrupted before that removes it and leaves the old results as they
    were. The open file keeps its inode through the rename, so writing just goes on.

    Disk space: before each frame :meth:`append` checks that the file's folder has room for it
    (a few times the largest growth of a frame so far, plus 1 MiB), because HDF5 can crash or
    corrupt the file once a write has failed for want of space. Without that room it closes the
    file, every frame so far intact, and raises :class:`~hoitrack_cli.core.errors.DiskFullError`.

    Cost: a frame's write is on the tracker's critical path, so the writer opens its datasets,
    the ``frames_written`` attribute and the checkpoint slots once and keeps them (h5py's path
    lookups, ``resize`` and ``attrs`` calls re-read from HDF5 on every call); the file is the one
    those calls write (``tests/test_results_speed.py``).
    """

    def __init__(self, file: h5py.File, path: Path, layout: _Layout, frames_written: int, last_frame: int | None,
                 *, partial: Path | None = None):
        """Use :meth:`create` or :meth:`resume`. ``partial``: the temporary name the file is
        written under until its first frame replaces ``path`` (see the class docstring)."""
        self._file: h5py.File | None = file
        self.path = path
        self._partial = partial
        self._max_growth = 0
        self._layout = layout
        self._specs = layout.datasets()
        self._datasets = {name: file[name] for name in self._specs}
        self._growing = {name: _GrowingDataset(dataset) for name, dataset in self._datasets.items()}
        self._frames_written_tag = h5py.h5a.open(file.id, ROOT_FRAMES_WRITTEN.encode())
        self._frames_written_dtype = self._frames_written_tag.dtype
        self._slots: dict[int, _CheckpointSlot] = {}
        self._frames_written = frames_written
        self._last_frame = last_frame

    # ---- opening --------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        path: str | Path,
        *,
        param_names: Sequence[str],
        joint_names: Sequence[str],
        object_param_names: Sequence[str] | None,
        views: Sequence[str],
        heldout_views: Sequence[str],
        seed: int,
        config_yaml: str,
        version: str = __version__,
        runs: Sequence[str] = (RUN_MAIN,),
        run_labels: Sequence[str] | None = None,
        init_views: Sequence[str] = (),
        overwrite: bool = False,
    ) -> ResultsWriter:
        """Create a results file with no frames yet.

        Parameters
        ----------
        path : str or Path
            Parent folders are created.
        param_names : sequence of D str
            The body parameters (40 for ``body40``), the columns of ``human/pose``.
        joint_names : sequence of J str
            The rows of ``human/joints``.
        object_param_names : sequence of 6 str, or None
            The columns of ``/object/pose``; None for a run without object (no ``/object``).
        views : sequence of V str
            Every view of the run, the columns of ``eval/error_per_view``.
        heldout_views : sequence of str
            The views Eq. 7 averages over (``eval/error``); a subset of ``views``, may be empty.
        seed : int
            The run's seed.
        config_yaml : str
            The resolved run config as YAML text (``config.config_to_yaml``).
        version : str
            The package version that wrote the file.
        runs : sequence of str
            ``("",)``, or ``("", "baseline")`` in compare mode: the dataset paths (``""`` at the
            root, ``baseline`` under ``/baseline``).
        run_labels : sequence of str, optional
            What each run is, parallel to ``runs`` (root attribute ``run_labels``):
            ``object_context``, ``human`` (no object), ``hand``, ``baseline``. Default
            :data:`LEGACY_RUN_LABELS`.
        init_views : sequence of str
            The views the first pose was searched on (root attribute ``init_views``; () when it
            was read from the truth or a file); a subset of ``views``.
        overwrite : bool
            Replace an existing results file at ``path``: the new one is written beside it and
            takes its place once its first frame is written (the old one survives until then).

        Raises
        ------
        ResultsFileError
            ``path`` exists and ``overwrite`` is false, or is not a results file, or another
            process has it open for writing (see :func:`check_replaceable`).
        DiskFullError
            No room on the disk for the new file's header.
        ValueError
            An argument is malformed (the message names it).
        """
        path = Path(path)
        object_names = None
        if object_param_names is not None:
            object_names = _check_unique_names("object_param_names", object_param_names, 6)
        views_t = _check_unique_names("views", views)
        if isinstance(heldout_views, str) or not all(isinstance(v, str) for v in heldout_views):
            raise ValueError("heldout_views must be a sequence of str")
        heldout = tuple(heldout_views)
        if heldout:
            _check_unique_names("heldout_views", heldout)
        unknown = [v for v in heldout if v not in views_t]
        if unknown:
            raise ValueError(f"heldout_views: {', '.join(unknown)} not among views")
        layout = _Layout(
            param_names=_check_unique_names("param_names", param_names),
            joint_names=_check_unique_names("joint_names", joint_names),
            object_param_names=object_names,
            views=views_t,
            heldout_views=heldout,
            runs=_check_runs(runs),
        )
        layout = dataclasses.replace(layout, run_labels=_check_run_labels(run_labels, layout.runs))
        if isinstance(init_views, str) or not all(isinstance(v, str) for v in init_views):
            raise ValueError("init_views must be a sequence of str")
        unknown = [v for v in init_views if v not in views_t]
        if unknown:
            raise ValueError(f"init_views: {', '.join(unknown)} not among views")
        seed = _as_scalar("seed", seed, integer=True)
        if not isinstance(config_yaml, str):
            raise ValueError("config_yaml must be the resolved config as YAML text")
        if not isinstance(version, str) or not version:
            raise ValueError("version must be a non-empty str")

        partial = None
        if path.exists() or path.is_symlink():
            if not overwrite:
                raise ResultsFileError(
                    f"{path}: results file exists; use --overwrite to replace it or --resume to continue it"
                )
            check_replaceable(path)
            partial = _partial_path(path)
            partial.unlink(missing_ok=True)  # this process's name: a leftover of an earlier writer
        path.parent.mkdir(parents=True, exist_ok=True)
        disk_path = partial or path
        try:
            file = _create_file(disk_path, RESULTS_LIBVER)
        except OSError as exc:
            _raise_if_disk_full(exc, f"disk full creating {path}", disk_path)
            raise
        try:
            root = {
                ROOT_SCHEMA_VERSION: SCHEMA_VERSION,
                ROOT_UNITS: UNITS,
                ROOT_CONVENTIONS: CONVENTIONS,
                ROOT_SEED: seed,
                ROOT_CONFIG: config_yaml,
                ROOT_VERSION: version,
                ROOT_COMPLETE: False,
                ROOT_FRAMES_WRITTEN: 0,
                ROOT_INIT_VIEWS: list(init_views),
                **layout.root_names(),
            }
            _write_attrs(file, root)
            for name, (dtype, shape, attrs) in layout.datasets().items():
                _write_dataset(file, name, np.empty((0,) + shape, dtype=dtype), attrs,
                               chunk_frames=_APPEND_CHUNK_FRAMES)
            file.flush()
        except BaseException as exc:
            file.close()
            if partial is not None or isinstance(exc, OSError):
                disk_path.unlink(missing_ok=True)  # a header alone holds nothing worth keeping
            if isinstance(exc, OSError):
                _raise_if_disk_full(exc, f"disk full creating {path}", None)
            raise
        return cls(file, path, layout, 0, None, partial=partial)

    @classmethod
    def resume(cls, path: str | Path, *, config_yaml: str | None = None, version: str | None = None) -> ResultsWriter:
        """Reopen an incomplete results file to append the frames after the last one written.

        Rows past ``frames_written`` (a row being written when the run was interrupted) are
        dropped. :attr:`next_frame` says where the run continues.

        The file keeps each frame's estimate, not the filters' particles or random state: a
        resumed tracker restarts its filters from the last row, and gives the rows a single
        run would have given only if it draws each frame's randomness from ``(seed, frame)``
        (e.g. ``np.random.default_rng([seed, frame])``) rather than from one running stream.

        Parameters
        ----------
        path : str or Path
        config_yaml : str, optional
            This run's resolved config; refused unless it loads equal to the stored one.
        version : str, optional
            This package's version; refused unless it is the one that wrote the file (a
            different tracker would not continue the same run).

        Raises
        ------
        ResultsFileError
            The file is missing, not a results file of this schema version, complete, open in
            another process, or its config or version differs (the message names what).
        """
        path = Path(path)
        file = _open_results(path, "r+")
        try:
            layout, frames_written = _check_file(file, path)
            version_found = int(file.attrs[ROOT_SCHEMA_VERSION])
            if version_found != SCHEMA_VERSION:
                raise ResultsFileError(
                    f"{path}: schema version {version_found}, this hoitrack writes {SCHEMA_VERSION}; cannot resume it"
                )
            if bool(file.attrs[ROOT_COMPLETE]):
                raise ResultsFileError(
                    f"{path}: the run is complete ({frames_written} frames); nothing to resume "
                    "(use --overwrite to run it again)"
                )
            if config_yaml is not None:
                differences = _config_differences(_read_root_str(file, path, ROOT_CONFIG), config_yaml)
                if differences:
                    raise ResultsFileError(
                        f"{path}: cannot resume, the config differs from the one the file was written with: "
                        + "; ".join(differences)
                    )
            if version is not None:
                stored = _read_root_str(file, path, ROOT_VERSION)
                if stored != version:
                    raise ResultsFileError(
                        f"{path}: cannot resume, written by hoitrack {stored}, this is {version}"
                    )
            for name in layout.datasets():
                file[name].resize(frames_written, axis=0)
            file.flush()
            last = int(file[FRAMES][frames_written - 1]) if frames_written else None
        except BaseException:
            file.close()
            raise
        return cls(file, path, layout, frames_written, last)

    # ---- state ----------------------------------------------------------------------------

    @property
    def frames_written(self) -> int:
        """Rows written (and flushed) so far."""
        return self._frames_written

    @property
    def last_frame(self) -> int | None:
        """The capture frame index of the last row, None before the first."""
        return self._last_frame

    @property
    def next_frame(self) -> int | None:
        """The capture frame after the last one written (where a resumed run continues), None
        when no frame is written yet (start at the config's first frame)."""
        return None if self._last_frame is None else self._last_frame + 1

    @property
    def runs(self) -> tuple[str, ...]:
        return self._layout.runs

    @property
    def closed(self) -> bool:
        return self._file is None

    # ---- writing --------------------------------------------------------------------------

    def append(self, record: FrameRecord, checkpoint: Mapping[str, Any] | None = None) -> None:
        """Write one frame: one row of every dataset, flushed, then ``frames_written`` + 1.

        The record is checked whole before anything is written.

        ``checkpoint`` (name -> array) is the tracker's state after this frame, e.g. its
        particle sets; :meth:`resume` hands the last one back (:attr:`checkpoint`) so a resumed
        run continues exactly where it stopped. Two slots alternate (``/checkpoint/slot0`` and
        ``slot1``, each tagged with its frame), so a process killed while writing one leaves
        the other, the state of the last row, intact.

        Raises
        ------
        ValueError
            A part of ``record`` has the wrong shape or value, naming it (``runs['baseline'].pose
            must have shape (40,), got (39,)``); the file is unchanged.
        DiskFullError
            Not enough free space for the frame (checked before writing it), or a write failed
            with ENOSPC; the file is closed with the frames before it.
        """
        if self._file is None:
            raise ValueError(f"{self.path}: the results writer is closed")
        rows = self._rows(record)
        self._check_free_space(checkpoint)
        size_before = self._disk_size()
        try:
            self._write_row(rows, checkpoint)
        except OSError as exc:
            # The second line of defence: HDF5 state after a failed write is not to be trusted,
            # but frames_written still counts only the rows flushed before it.
            self._stop_for_disk_full(exc)
            raise
        self._max_growth = max(self._max_growth, self._disk_size() - size_before)
        if self._partial is not None:
            os.replace(self._partial, self.path)  # the first frame is safe: now replace the old file
            self._partial = None

    def _write_row(self, rows: dict[str, Any], checkpoint: Mapping[str, Any] | None) -> None:
        n = self._frames_written
        if checkpoint is not None:
            self._write_checkpoint(n % 2, int(rows[FRAMES]), checkpoint)
        for name, row in rows.items():
            self._growing[name].write_row(n, row)
        self._file.flush()
        # Only now does the row count: a reader trusts frames_written rows, never more. (As
        # attrs.modify does it: the value in the attribute's own type, written in place.)
        self._frames_written_tag.write(np.asarray(np.int64(n + 1), dtype=self._frames_written_dtype))
        self._file.flush()
        self._frames_written = n + 1
        self._last_frame = int(rows[FRAMES])

    # ---- disk space -----------------------------------------------------------------------

    def _disk_size(self) -> int:
        return os.stat(self._partial or self.path).st_size

    def _first_frame_bytes(self, checkpoint: Mapping[str, Any] | None) -> int:
        """What the first row may take before any growth is seen: one chunk of every dataset
        and the checkpoint's arrays."""
        chunks = sum(int(np.prod(d.chunks or d.shape or (1,))) * d.dtype.itemsize for d in self._datasets.values())
        saved = sum(np.asarray(v).nbytes for v in (checkpoint or {}).values())
        return chunks + saved

    def _check_free_space(self, checkpoint: Mapping[str, Any] | None) -> None:
        growth = self._max_growth or self._first_frame_bytes(checkpoint)
        needed = _DISK_GROWTH_FACTOR * growth + _DISK_RESERVE_BYTES
        free = _free_bytes(self.path.parent)
        if free < needed:
            self._stop_for_disk_full(None, detail=f"{free / 2**20:.2f} MiB free, the next frame needs "
                                                   f"up to {needed / 2**20:.2f} MiB")

    def _disk_full_message(self, detail: str) -> str:
        if self._last_frame is None:
            where = "before its first frame (nothing written)"
        else:
            where = f"after frame {self._last_frame} ({self._frames_written} frames written and intact)"
        if self._partial is not None:
            again = f"run it again ({self.path} is left as it was)"
        else:
            again = "'hoitrack track CONFIG --resume' continues it"
        return f"disk full writing {self.path} {where}: {detail}; free some space, then {again}"

    def _stop_for_disk_full(self, exc: OSError | None, detail: str | None = None) -> None:
        """Close the file with the frames written so far and raise :class:`DiskFullError`
        (``exc``: a failed write, passed on unless it is ENOSPC)."""
        if exc is not None and exc.errno != errno.ENOSPC:
            return
        message = self._disk_full_message(detail or os.strerror(errno.ENOSPC))
        try:
            self.close(complete=False)
        except OSError:
            pass  # closing may need space too; frames_written still counts only flushed rows
        raise DiskFullError(message) from None

    def _write_checkpoint(self, slot: int, frame: int, arrays: Mapping[str, Any]) -> None:
        """Write ``arrays`` into ``/checkpoint/slot{slot}``, tagged ``frame`` once all are there.

        The slot's group, tag and datasets are opened on first use and kept: an array of the
        shape and dtype last written is written in place, any other replaces its dataset."""
        cached = self._slots.get(slot)
        if cached is None:
            cached = self._slots[slot] = _CheckpointSlot(self._file.require_group(f"{CHECKPOINT}/slot{slot}"))
        else:
            cached.tag(-1)  # invalid until every array is written
        for name, value in sorted(arrays.items()):
            array = np.asarray(value)
            if array.dtype.kind not in "biuf":
                raise ValueError(f"checkpoint[{name!r}]: numeric data expected, got dtype {array.dtype}")
            known = cached.arrays.get(name)
            if known is not None and known.fits(array):
                known.dataset[...] = array
            else:
                cached.arrays[name] = _CheckpointArray(_store_checkpoint_array(cached.group, name, array))
        cached.tag(frame)

    @property
    def checkpoint(self) -> dict[str, np.ndarray] | None:
        """The state saved with the last row written (see :meth:`append`), None if there is none."""
        if self._file is None or self._last_frame is None:
            return None
        group = self._file.get(f"{CHECKPOINT}/slot{(self._frames_written - 1) % 2}")
        if not isinstance(group, h5py.Group) or int(group.attrs.get("frame", -1)) != self._last_frame:
            return None
        return {name: np.asarray(group[name]) for name in group if isinstance(group[name], h5py.Dataset)}

    @property
    def subject(self) -> tuple[dict | None, str | None]:
        """The file's ``/subject`` mapping and source ((None, None) when it has none)."""
        if self._file is None:
            raise ResultsFileError(f"{self.path}: the writer is closed")
        return read_subject(self._file, self.path)

    def write_subject(self, subject: Mapping[str, Any], segment_names: Sequence[str], lengths: np.ndarray,
                      radii: np.ndarray, source: str) -> None:
        """Write (or replace) ``/subject`` (:data:`SUBJECT`): the body dimensions the run tracks with.

        Parameters
        ----------
        subject : mapping
            ``scale``, ``lengths``, ``radii`` as :func:`hoitrack_cli.models.body.body_model` takes them.
        segment_names : sequence of J str
        lengths : ndarray of shape (J,)
            The built model's segment lengths, mm.
        radii : ndarray of shape (J, 2)
            Its cone radii, mm (NaN where not rendered).
        source : str
            Where the dimensions came from.
        """
        if self._file is None:
            raise ResultsFileError(f"{self.path}: the writer is closed")
        lengths = np.asarray(lengths, dtype=np.float64)
        radii = np.asarray(radii, dtype=np.float64)
        names = _check_unique_names("segment_names", segment_names, len(lengths))
        if radii.shape != (len(names), 2):
            raise ValueError(f"radii: expected shape ({len(names)}, 2), got {radii.shape}")
        if SUBJECT in self._file:
            del self._file[SUBJECT]
        group = self._file.create_group(SUBJECT)
        group.create_dataset("lengths", data=lengths, track_times=False).attrs["units"] = "mm"
        group.create_dataset("radii", data=radii, track_times=False).attrs["units"] = "mm"
        _write_attrs(group, {"segment_names": list(names), "source": str(source),
                             "subject": yaml.safe_dump(_plain(dict(subject)), sort_keys=True)})
        self._file.flush()

    def _rows(self, record: FrameRecord) -> dict[str, Any]:
        """Every dataset's row for ``record``, validated, in creation order."""
        if not isinstance(record, FrameRecord):
            raise ValueError(f"record must be a FrameRecord, got {type(record).__name__}")
        layout = self._layout
        frame = _as_scalar("frame", record.frame, integer=True)
        if frame < 0:
            raise ValueError(f"frame must be a non-negative frame index, got {frame}")
        if self._last_frame is not None and frame <= self._last_frame:
            raise ValueError(f"frame {frame} does not follow the last frame written ({self._last_frame})")
        rows: dict[str, Any] = {FRAMES: np.int64(frame)}
        if layout.object_param_names is not None:
            if record.object_pose is None or record.object_matrix is None:
                raise ValueError("object_pose and object_matrix are required: the file has an object")
            rows[OBJECT_POSE] = _as_vector("object_pose", record.object_pose, (6,))
            rows[OBJECT_MATRIX] = _as_vector("object_matrix", record.object_matrix, (4, 4))
            rows[OBJECT_ESS] = _as_scalar("object_ess", record.object_ess)
            rows[OBJECT_ERROR] = _as_scalar("object_error", record.object_error)
        elif record.object_pose is not None or record.object_matrix is not None:
            raise ValueError("object_pose / object_matrix given, but the file has no object")
        if set(record.runs) != set(layout.runs):
            raise ValueError(f"runs: got {sorted(record.runs)}, the file has runs {list(layout.runs)}")
        for run in layout.runs:
            rec = record.runs[run]
            where = f"runs[{run!r}]"
            if rec.pose is None or rec.joints is None:
                raise ValueError(f"{where}: pose and joints are required")
            status = _as_scalar(f"{where}.status", rec.status, integer=True)
            if status < 0 or status & ~_STATUS_MASK:
                raise ValueError(f"{where}.status: {status} is not a combination of Status flags")
            rejections = _as_scalar(f"{where}.rejections", rec.rejections, integer=True)
            if rejections < 0:
                raise ValueError(f"{where}.rejections must be >= 0, got {rejections}")
            values = {
                HUMAN_POSE: _as_vector(f"{where}.pose", rec.pose, (len(layout.param_names),)),
                HUMAN_JOINTS: _as_vector(f"{where}.joints", rec.joints, (len(layout.joint_names), 3)),
                HUMAN_CONTACT: _as_vector(f"{where}.contact", rec.contact, (2,)),
                HUMAN_CONTACT_PROB: _as_vector(f"{where}.contact_prob", rec.contact_prob, (2,)),
                HUMAN_STATUS: np.int32(status),
                HUMAN_ESS: _as_scalar(f"{where}.ess", rec.ess),
                HUMAN_REJECTIONS: np.int64(rejections),
                EVAL_ERROR: _as_scalar(f"{where}.error", rec.error),
                EVAL_ERROR_PER_VIEW: _as_vector(f"{where}.error_per_view", rec.error_per_view, (len(layout.views),)),
            }
            if layout.confidence:
                values[HUMAN_CONFIDENCE] = _as_scalar(f"{where}.confidence", rec.confidence)
                values[HUMAN_CONFIDENCE_TERMS] = _as_vector(f"{where}.confidence_terms", rec.confidence_terms,
                                                            (len(CONFIDENCE_TERM_NAMES),))
            rows.update({_run_path(run, name): value for name, value in values.items()})
        return rows

    def close(self, complete: bool = False) -> None:
        """Flush and close the file; ``complete=True`` marks the run finished (root attribute
        ``complete``), after which it can be read without ``allow_incomplete`` and is no longer
        resumable. Closing twice is a no-op."""
        if self._file is None:
            return
        try:
            if complete:
                self._file.attrs.modify(ROOT_COMPLETE, np.bool_(True))
            self._file.flush()
        finally:
            self._slots.clear()  # their handles die with the file
            self._file.close()
            self._file = None
            self._settle_partial(complete)

    def _settle_partial(self, complete: bool) -> None:
        """A file still on its temporary name: a finished run takes the results' name; one that
        stopped before its first frame is removed and the old results stay."""
        if self._partial is None:
            return
        if complete:
            os.replace(self._partial, self.path)
        else:
            self._partial.unlink(missing_ok=True)
        self._partial = None

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close(complete=False)  # an explicit close(complete=True) marks success; this keeps what is there


# ---- reading ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RunResults:
    """One run of a results file (``/human``, ``/eval``, or ``/baseline/...``).

    Attributes
    ----------
    name : str
        ``""`` (the run with object context) or ``"baseline"``.
    pose : ndarray of float64, shape (F, D)
    joints : ndarray of float64, shape (F, J, 3)
    contact : ndarray of float64, shape (F, 2)
        lambda, rho (mm); NaN = no contact.
    contact_prob : ndarray of float64, shape (F, 2)
    status : ndarray of int32, shape (F,)
        :class:`Status` flags; 0 = ok.
    ess : ndarray of float64, shape (F,)
    rejections : ndarray of int64, shape (F,)
    error : ndarray of float64, shape (F,)
        Eq. 7 over the held-out views.
    error_per_view : ndarray of float64, shape (F, V)
        Columns: :attr:`Results.views`.
    confidence : ndarray of float64, shape (F,)
        The loss detector's confidence (0 = judged lost); all NaN for a file written before it.
    confidence_terms : ndarray of float64, shape (F, 4)
        Its indicators, columns :data:`CONFIDENCE_TERM_NAMES`; NaN likewise.
    """

    name: str
    pose: np.ndarray
    joints: np.ndarray
    contact: np.ndarray
    contact_prob: np.ndarray
    status: np.ndarray
    ess: np.ndarray
    rejections: np.ndarray
    error: np.ndarray
    error_per_view: np.ndarray
    confidence: np.ndarray = None
    confidence_terms: np.ndarray = None

    def __post_init__(self) -> None:
        frames = np.asarray(self.error).shape[0]
        if self.confidence is None:
            object.__setattr__(self, "confidence", np.full(frames, np.nan))
        if self.confidence_terms is None:
            object.__setattr__(self, "confidence_terms", np.full((frames, len(CONFIDENCE_TERM_NAMES)), np.nan))


@dataclass(frozen=True, eq=False)
class Results:
    """A results file, its first ``frames_written`` rows (see :func:`read_results`).

    Attributes
    ----------
    path : Path
    frames : ndarray of int64, shape (F,)
    runs : mapping of str to RunResults
        By run name; see :meth:`run`, :attr:`human`, :attr:`baseline`.
    object_pose : ndarray of float64, shape (F, 6), or None
        None when the run had no object.
    object_matrix : ndarray of float64, shape (F, 4, 4), or None
    object_ess, object_error : ndarray of float64, shape (F,), or None
    param_names, joint_names, views, heldout_views : tuple of str
    object_param_names : tuple of str, or None
    seed : int
    config_yaml : str
        The resolved run config.
    version : str
        The package version that wrote the file.
    schema_version : int
    complete : bool
        False for an interrupted run (read with ``allow_incomplete=True``).
    attrs : dict
        Every root attribute as plain Python.
    run_labels : mapping of str to str
        What each run is, by run name: ``object_context`` (the main run with object context),
        ``human`` (no object), ``hand``, ``baseline``; a file from before the ``run_labels``
        attribute reads as :data:`LEGACY_RUN_LABELS`.
    init_views : tuple of str, or None
        The views the first pose was searched on (() = read, not searched); None for a file
        from before the ``init_views`` attribute.
    subject : dict or None
        ``/subject``'s mapping (``body_model``'s form): the body dimensions the run tracked with;
        None for a file from before it (the capture's subject then).
    subject_source : str or None
        Where they came from (``capture.yaml``, or the shape fit's frames and views).
    """

    path: Path
    frames: np.ndarray
    runs: Mapping[str, RunResults]
    object_pose: np.ndarray | None
    object_matrix: np.ndarray | None
    object_ess: np.ndarray | None
    object_error: np.ndarray | None
    param_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    object_param_names: tuple[str, ...] | None
    views: tuple[str, ...]
    heldout_views: tuple[str, ...]
    seed: int
    config_yaml: str
    version: str
    schema_version: int
    complete: bool
    attrs: dict[str, Any] = field(default_factory=dict)
    run_labels: Mapping[str, str] = field(default_factory=lambda: types.MappingProxyType(dict(LEGACY_RUN_LABELS)))
    init_views: tuple[str, ...] | None = None
    subject: dict | None = None
    subject_source: str | None = None

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    def label(self, name: str = RUN_MAIN) -> str:
        """What the run ``name`` is called in summaries (``object_context``, ``human``, ...)."""
        return self.run_labels.get(name, LEGACY_RUN_LABELS.get(name, name))

    def run_named(self, label: str) -> str:
        """The run name (``""``, ``"baseline"``) of the run labelled ``label``.

        Raises
        ------
        KeyError
            Naming the file and the labels it has.
        """
        for name in self.runs:
            if self.label(name) == label:
                return name
        raise KeyError(f"{self.path}: no {label!r} run; the file has runs "
                       f"{', '.join(self.label(r) for r in self.runs)}")

    def run(self, name: str = RUN_MAIN) -> RunResults:
        """The run ``name`` (``""``: with object context; ``"baseline"``)."""
        if name not in self.runs:
            raise KeyError(f"{self.path}: no run {name!r}; the file has runs {list(self.runs)}")
        return self.runs[name]

    @property
    def human(self) -> RunResults:
        """The main run (object context), ``run("")``."""
        return self.run(RUN_MAIN)

    @property
    def baseline(self) -> RunResults | None:
        """The baseline run of compare mode, None when the file has none."""
        return self.runs.get(BASELINE)


def _raise_if_disk_full(exc: OSError, message: str, remove: Path | None) -> None:
    """Raise :class:`DiskFullError` (``message``) if ``exc`` is ENOSPC, removing ``remove``."""
    if exc.errno == errno.ENOSPC:
        if remove is not None:
            remove.unlink(missing_ok=True)
        raise DiskFullError(message) from None


def _open_results(path: Path, mode: str) -> h5py.File:
    if not path.exists():
        raise ResultsFileError(f"{path}: no such file")
    if not path.is_file():
        raise ResultsFileError(f"{path}: not a file")
    if not h5py.is_hdf5(path):
        raise ResultsFileError(f"{path}: not an HDF5 file")
    try:
        return h5py.File(path, mode)
    except OSError as exc:
        # Tell a lock from damage by errno and an flock probe, never by the message: HDF5's
        # message for a truncated file says "sblock" (the superblock).
        holder = _write_lock_holder(path)
        if holder is None and exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
            holder = "another process holds it open"
        if holder is not None:
            raise ResultsFileError(_locked_message(path, holder)) from None
        doing = "readable" if mode == "r" else "writable"
        raise ResultsFileError(f"{path}: not a {doing} HDF5 file, damaged or truncated? ({exc})") from None


def _read_root_str(f: h5py.File, path: Path, key: str) -> str:
    value = _plain_attr(f.attrs[key]) if key in f.attrs else None
    if not isinstance(value, str):
        problem = "is missing" if value is None else "is not a string"
        raise ResultsFileError(f"{path}: root attribute '{key}' {problem}")
    return value


def _read_root_names(f: h5py.File, path: Path, key: str, *, allow_empty: bool = False) -> tuple[str, ...]:
    if key not in f.attrs:
        raise ResultsFileError(f"{path}: root attribute '{key}' is missing")
    value = _plain_attr(f.attrs[key])
    if isinstance(value, np.ndarray) and value.size == 0:
        value = []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or (not value and not allow_empty):
        raise ResultsFileError(f"{path}: root attribute '{key}' is not a list of names")
    return tuple(value)


def _check_file(f: h5py.File, path: Path) -> tuple[_Layout, int]:
    """The layout and ``frames_written`` of an open results file, after checking that every
    dataset is there with the right shape and at least ``frames_written`` rows."""
    version = f.attrs.get(ROOT_SCHEMA_VERSION)
    if version is None:
        raise ResultsFileError(f"{path}: no '{ROOT_SCHEMA_VERSION}' root attribute (not a hoitrack file?)")
    if not isinstance(version, (int, np.integer)) or isinstance(version, (bool, np.bool_)) or version < 1:
        raise ResultsFileError(
            f"{path}: root attribute '{ROOT_SCHEMA_VERSION}' is {_plain_attr(version)!r}, not a schema version"
        )
    if int(version) > SCHEMA_VERSION:
        raise ResultsFileError(
            f"{path}: schema version {int(version)} is newer than this hoitrack reads ({SCHEMA_VERSION})"
        )
    for key in (ROOT_FRAMES_WRITTEN, ROOT_COMPLETE):
        if key not in f.attrs:
            raise ResultsFileError(
                f"{path}: no '{key}' root attribute: not a tracking results file (a ground truth?)"
            )
    frames_written = f.attrs[ROOT_FRAMES_WRITTEN]
    if not isinstance(frames_written, (int, np.integer)) or frames_written < 0:
        raise ResultsFileError(f"{path}: root attribute '{ROOT_FRAMES_WRITTEN}' is {_plain_attr(frames_written)!r}")
    frames_written = int(frames_written)
    has_object = ROOT_OBJECT_PARAM_NAMES in f.attrs  # then /object/... must be there
    layout = _Layout(
        param_names=_read_root_names(f, path, ROOT_PARAM_NAMES),
        joint_names=_read_root_names(f, path, ROOT_JOINT_NAMES),
        object_param_names=_read_root_names(f, path, ROOT_OBJECT_PARAM_NAMES) if has_object else None,
        views=_read_root_names(f, path, ROOT_VIEWS),
        heldout_views=_read_root_names(f, path, ROOT_HELDOUT_VIEWS, allow_empty=True),
        runs=_read_root_names(f, path, ROOT_RUNS),
        confidence=HUMAN_CONFIDENCE in f,
    )
    labels = _read_root_names(f, path, ROOT_RUN_LABELS) if ROOT_RUN_LABELS in f.attrs else None
    try:
        layout = dataclasses.replace(layout, run_labels=_check_run_labels(labels, layout.runs))
    except ValueError as exc:
        raise ResultsFileError(f"{path}: root attribute '{ROOT_RUN_LABELS}': {exc}") from None
    for run in layout.runs:
        for group in ("human", "eval"):
            if not isinstance(f.get(_run_path(run, group)), h5py.Group):
                raise ResultsFileError(f"{path}: group /{_run_path(run, group)} is missing")
    for name, (dtype, shape, _) in layout.datasets().items():
        item = f.get(name)
        if not isinstance(item, h5py.Dataset):
            what = "is not a dataset" if item is not None else "is missing"
            raise ResultsFileError(f"{path}: dataset /{name} {what}")
        if item.shape[1:] != shape or item.ndim != len(shape) + 1:
            expected = "(" + ", ".join(["F", *map(str, shape)]) + (",)" if not shape else ")")
            raise ResultsFileError(f"{path}: dataset /{name} has shape {item.shape}, expected {expected}")
        if item.shape[0] < frames_written:
            raise ResultsFileError(
                f"{path}: dataset /{name} has {item.shape[0]} rows, '{ROOT_FRAMES_WRITTEN}' says {frames_written}"
            )
    named = [(_run_path(run, HUMAN_POSE), layout.param_names) for run in layout.runs]
    named += [(_run_path(run, HUMAN_JOINTS), layout.joint_names) for run in layout.runs]
    if has_object:
        named.append((OBJECT_POSE, layout.object_param_names))
    for name, expected in named:
        try:
            found = _read_names(f, name, path, len(expected))
        except CaptureError as exc:  # the ground-truth reader's error type
            raise ResultsFileError(str(exc)) from None
        if found != expected:
            raise ResultsFileError(f"{path}: /{name} attribute '{ATTR_NAMES}' disagrees with the root attributes")
    return layout, frames_written


def read_results(path: str | Path, *, allow_incomplete: bool = False) -> Results:
    """Read a results file written by :class:`ResultsWriter`: its first ``frames_written`` rows.

    Parameters
    ----------
    path : str or Path
    allow_incomplete : bool
        Read an interrupted run (``complete`` false) instead of refusing it.

    Raises
    ------
    ResultsFileError
        Naming the file and the problem: missing, not HDF5, no or a newer schema version, not a
        results file, a missing group, dataset or attribute, a wrong shape, or an incomplete
        run (unless ``allow_incomplete``).
    """
    path = Path(path)
    with _open_results(path, "r") as f:
        layout, n = _check_file(f, path)
        complete = bool(f.attrs[ROOT_COMPLETE])
        if not complete and not allow_incomplete:
            last = f"through frame {int(f[FRAMES][n - 1])} " if n else ""
            raise ResultsFileError(
                f"{path}: incomplete run: {n} frames written {last}(interrupted?); "
                "'hoitrack track CONFIG --resume' continues it"
            )
        data = {name: np.asarray(f[name][:n]) for name in layout.datasets()}
        seed = f.attrs.get(ROOT_SEED)
        if not isinstance(seed, (int, np.integer)):
            raise ResultsFileError(f"{path}: root attribute '{ROOT_SEED}' is missing or not an int")
        config_yaml = _read_root_str(f, path, ROOT_CONFIG)
        version = _read_root_str(f, path, ROOT_VERSION)
        schema_version = int(f.attrs[ROOT_SCHEMA_VERSION])
        attrs = {key: _plain_attr(f.attrs[key]) for key in sorted(f.attrs)}
        init_views = _read_root_names(f, path, ROOT_INIT_VIEWS, allow_empty=True) if ROOT_INIT_VIEWS in f.attrs else None
        subject, subject_source = read_subject(f, path)
    runs = {
        run: RunResults(
            name=run,
            pose=data[_run_path(run, HUMAN_POSE)],
            joints=data[_run_path(run, HUMAN_JOINTS)],
            contact=data[_run_path(run, HUMAN_CONTACT)],
            contact_prob=data[_run_path(run, HUMAN_CONTACT_PROB)],
            status=data[_run_path(run, HUMAN_STATUS)],
            ess=data[_run_path(run, HUMAN_ESS)],
            rejections=data[_run_path(run, HUMAN_REJECTIONS)],
            error=data[_run_path(run, EVAL_ERROR)],
            error_per_view=data[_run_path(run, EVAL_ERROR_PER_VIEW)],
            confidence=data.get(_run_path(run, HUMAN_CONFIDENCE)),
            confidence_terms=data.get(_run_path(run, HUMAN_CONFIDENCE_TERMS)),
        )
        for run in layout.runs
    }
    has_object = layout.object_param_names is not None
    return Results(
        path=path,
        frames=data[FRAMES],
        runs=types.MappingProxyType(runs),
        object_pose=data[OBJECT_POSE] if has_object else None,
        object_matrix=data[OBJECT_MATRIX] if has_object else None,
        object_ess=data[OBJECT_ESS] if has_object else None,
        object_error=data[OBJECT_ERROR] if has_object else None,
        param_names=layout.param_names,
        joint_names=layout.joint_names,
        object_param_names=layout.object_param_names,
        views=layout.views,
        heldout_views=layout.heldout_views,
        seed=int(seed),
        config_yaml=config_yaml,
        version=version,
        schema_version=schema_version,
        complete=complete,
        attrs=attrs,
        run_labels=types.MappingProxyType(dict(zip(layout.runs, layout.run_labels))),
        init_views=init_views,
        subject=subject,
        subject_source=subject_source,
    )


def read_subject(f: h5py.File, path: Path) -> tuple[dict | None, str | None]:
    """``/subject``'s mapping and source from an open results file; (None, None) in a file from
    before it (:data:`SUBJECT`)."""
    group = f.get(SUBJECT)
    if group is None:
        return None, None
    try:
        subject = yaml.safe_load(str(_plain_attr(group.attrs["subject"])))
        source = str(_plain_attr(group.attrs.get("source", "")))
    except (KeyError, yaml.YAMLError) as exc:
        raise ResultsFileError(f"{path}: /{SUBJECT}: unreadable 'subject' attribute ({exc})") from None
    if not isinstance(subject, dict):
        raise ResultsFileError(f"{path}: /{SUBJECT}: the 'subject' attribute is not a mapping")
    return subject, source
