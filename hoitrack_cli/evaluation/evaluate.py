"""Evaluation: the held-out-view error of Eq. 7, errors against ground truth, comparison of runs.

Eq. 7 of the CVPR paper measures a pose estimate by the views that were *not* used to track
the human: ``mean over held-out views of 1 - IoU`` between the estimate's silhouette and the
observed silhouette. Here every view's ``1 - IoU`` is computed (the results store them all,
``/eval/error_per_view``) and Eq. 7 averages the held-out ones.

Choices
-------
- **What is rendered.** The estimated body *and the tracked stick*, when the run has an
  object. The observed silhouettes are foreground masks and contain the stick the person
  holds; leaving it out would count its pixels as misses. Both runs of a comparison (object
  context and baseline) render the same tracked stick, so the comparison is of the bodies.
- **An empty observed silhouette** in a view gives ``1 - IoU = 1`` there (nothing matches),
  and an empty rendered silhouette (the estimate entirely behind the camera) the same.

The array functions are pure: masks come in as :class:`~hoitrack_cli.render.spans.ObservedMask` or
bool arrays. The last section, "Evaluating a results file" (:func:`evaluate_results`,
:func:`load_evaluation`), puts them together for ``hoitrack evaluate``: it reads through
:mod:`hoitrack_cli.io.results` and :class:`~hoitrack_cli.io.capture.Capture`, which do the file access.

Evaluating a results file
-------------------------
- **Eq. 7 recomputed.** The stored poses are rendered again with the tracker's own body model
  (the results' ``/subject``, or for a file from before it ``body_model(capture.meta.subject)``) and
  stick (``capture.yaml``'s dimensions, the file's
  ``/object/matrix``), against the capture's silhouettes, with the same renderer as the tracker
  (:func:`view_errors`). The stored and the recomputed values must agree to round-off; the
  largest difference is reported (``max_abs_diff``) so a changed capture, model or renderer shows.
  ``views`` (default: the file's held-out views) picks the views averaged; the stored value
  compared against is the mean of the stored ``/eval/error_per_view`` over the same views.
- **Not held out.** A run with ``views.heldout: none`` (every view tracked, ``views.human:
  all``) holds no view out; its Eq. 7 is the mean over the tracking views (the default views
  here too), and ``eq7_heldout`` is false: a fit to the views the filter saw, not a test on
  unseen ones. Any ``views`` that include a tracking view are labelled so as well.
- **Ground truth** rows are matched to the results' frames by frame index.
- **Run names** in summaries: the results' labels (``Results.label``): the file's run ``""`` is
  ``object_context`` when it tracked with the stick as context, ``human`` without an object
  (``hand`` for the hand model); then ``baseline``. A file from before the labels reads as
  ``object_context`` and ``baseline``, as it always did.
- **Ratios** are ``run / reference`` of an error (below 1: the run is better).
- **Frames from 20**: means over capture frame indices >= 20, the paper's "after 20 frames".
- **Lost frames.** Three counts per run: ``lost_frames`` and ``recovered_frames``, the frames
  the run's loss detector flagged ``lost`` / ``recovered`` in ``/human/status``
  (``human.recovery.enabled``); ``judged_lost_frames``, the frames whose stored confidence is 0
  (the detector's verdict, recorded with recovery on or off; null for a file without
  ``/human/confidence``); and with ground truth ``lost_by_truth_frames``, the frames whose mean
  3D joint error exceeds :data:`LOST_MM` (150 mm, the issue's definition of a lost body).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core.camera import Camera
from ..io.results.runs import Status
from ..models.kinematic import KinematicModel, forward_kinematics
from ..render.spans import DEFAULT_RING_POINTS, ObservedMask
from ..tracking.likelihood import silhouette_errors


def silhouette_parts(model: KinematicModel, poses: np.ndarray, stick_matrices: np.ndarray | None = None,
                     stick_cones: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rendered parts of body poses, with the stick appended when given.

    Parameters
    ----------
    model : KinematicModel
    poses : ndarray of shape (P, D)
    stick_matrices : ndarray of shape (P, 4, 4), optional
    stick_cones : ndarray of shape (1, 4), optional
        The stick's cone; required with ``stick_matrices``.

    Returns
    -------
    transforms : ndarray of shape (P, R, 4, 4)
    cones : ndarray of shape (R, 4)
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    transforms = forward_kinematics(model, poses)[:, model.rendered]
    cones = model.cones[model.rendered]
    if stick_matrices is not None:
        matrices = np.asarray(stick_matrices, dtype=np.float64).reshape(-1, 1, 4, 4)
        if matrices.shape[0] != poses.shape[0] or stick_cones is None:
            raise ValueError("stick_matrices must be (P, 4, 4) with the stick's cones given")
        transforms = np.concatenate([transforms, matrices], axis=1)
        cones = np.concatenate([cones, np.asarray(stick_cones, dtype=np.float64).reshape(-1, 4)])
    return np.ascontiguousarray(transforms), cones


def view_errors(
    model: KinematicModel,
    cameras: Sequence[Camera],
    observed: Sequence[ObservedMask],
    pose: np.ndarray,
    stick_matrix: np.ndarray | None = None,
    stick_cones: np.ndarray | None = None,
    ring_points: int = DEFAULT_RING_POINTS,
) -> np.ndarray:
    """``1 - IoU`` of one pose estimate in every view.

    Parameters
    ----------
    model : KinematicModel
    cameras : sequence of V cameras
    observed : sequence of V observed silhouettes
    pose : ndarray of shape (D,)
    stick_matrix : ndarray of shape (4, 4), optional
        The tracked stick, rendered with the body (see the module notes).
    stick_cones : ndarray of shape (1, 4), optional

    Returns
    -------
    ndarray of shape (V,)
    """
    matrices = None if stick_matrix is None else np.asarray(stick_matrix, dtype=np.float64)[None]
    transforms, cones = silhouette_parts(model, np.asarray(pose)[None], matrices, stick_cones)
    return silhouette_errors(cameras, observed, transforms, cones, ring_points)[0]


def heldout_error(errors_per_view: np.ndarray, views: Sequence[str], heldout: Sequence[str]) -> float:
    """Eq. 7: the mean of ``errors_per_view`` (V,) over the ``heldout`` views (NaN if none)."""
    if not heldout:
        return float("nan")
    index = [list(views).index(v) for v in heldout]
    return float(np.mean(np.asarray(errors_per_view)[index]))


# --------------------------------------------------------------------------------------------
# Errors against ground truth

JOINT_GROUPS = {
    "torso": ("pelvis", "spine", "neck", "head_top"),
    "arms": ("l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist"),
    "hands": ("l_palm", "r_palm", "l_hand_tip", "r_hand_tip"),
    "legs": ("l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle", "l_toe", "r_toe"),
}
"""Limb groups of body40's points for the 3D error; ``all`` is every point both files name."""


def joint_errors(joints: np.ndarray, names: Sequence[str], truth: np.ndarray, truth_names: Sequence[str],
                 group: str = "all") -> np.ndarray:
    """Mean 3D distance (mm) per frame over a group of named points.

    Parameters
    ----------
    joints : ndarray of shape (F, J, 3)
    names : sequence of J str
    truth : ndarray of shape (F, K, 3)
        The true positions of the same F frames.
    truth_names : sequence of K str
    group : str
        ``all`` or a key of :data:`JOINT_GROUPS`.

    Returns
    -------
    ndarray of shape (F,)
    """
    wanted = [n for n in names if n in truth_names] if group == "all" else list(JOINT_GROUPS[group])
    missing = [n for n in wanted if n not in names or n not in truth_names]
    if missing or not wanted:
        raise ValueError(f"joint group {group!r}: points {', '.join(missing) or '(none)'} not in both")
    ours, theirs = _paired_points(joints, names, truth, truth_names, wanted)
    return np.linalg.norm(ours - theirs, axis=-1).mean(axis=1)


def _paired_points(joints, names, truth, truth_names, wanted) -> tuple[np.ndarray, np.ndarray]:
    """The ``wanted`` points of the run and of the truth, both (F, W, 3), in that order."""
    ours = np.asarray(joints, dtype=np.float64)[:, [list(names).index(n) for n in wanted]]
    theirs = np.asarray(truth, dtype=np.float64)[:, [list(truth_names).index(n) for n in wanted]]
    return ours, theirs


def sight_line_errors(joints: np.ndarray, names: Sequence[str], truth: np.ndarray, truth_names: Sequence[str],
                      camera_centre: np.ndarray) -> dict[str, np.ndarray]:
    """The 3D error of every point both files name, split along and across the tracking view's
    lines of sight, mean over the points per frame (mm).

    A single view sees a point's position across its line of sight (the image plane) and hardly
    its depth: a body moved along the rays keeps its silhouette up to a small change of scale.
    The split shows how much of a single-view run's 3D error is that depth.

    Parameters
    ----------
    joints : ndarray of shape (F, J, 3)
    names : sequence of J str
    truth : ndarray of shape (F, K, 3)
    truth_names : sequence of K str
    camera_centre : ndarray of shape (3,)
        The tracking view's centre (world mm); the line of sight of a point is the ray from
        there through the *true* point.

    Returns
    -------
    dict with ``along`` (``|e . u|``) and ``across`` (``|e - (e . u) u|``), each of shape (F,),
    for the error ``e`` and the unit line of sight ``u`` of each point.
    """
    wanted = [n for n in names if n in truth_names]
    if not wanted:
        raise ValueError("no point is named in both the results and the ground truth")
    ours, theirs = _paired_points(joints, names, truth, truth_names, wanted)
    sight = theirs - np.asarray(camera_centre, dtype=np.float64)
    sight /= np.linalg.norm(sight, axis=-1, keepdims=True)
    error = ours - theirs
    along = np.einsum("fji,fji->fj", error, sight)
    across = np.linalg.norm(error - along[..., None] * sight, axis=-1)
    return {"along": np.abs(along).mean(axis=1), "across": across.mean(axis=1)}


def object_errors(matrices: np.ndarray, truth_matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stick centre error (mm) and axis-direction error (degrees, 0-90: the stick has no
    preferred end) per frame, from object-to-world transforms (F, 4, 4)."""
    matrices, truth_matrices = np.asarray(matrices), np.asarray(truth_matrices)
    centre = np.linalg.norm(matrices[:, :3, 3] - truth_matrices[:, :3, 3], axis=1)
    cosine = np.abs(np.einsum("fi,fi->f", matrices[:, :3, 2], truth_matrices[:, :3, 2]))
    return centre, np.degrees(np.arccos(np.clip(cosine, 0.0, 1.0)))


def contact_accuracy(contact_prob: np.ndarray, truth_contact: np.ndarray) -> np.ndarray:
    """Per hand, the fraction of frames whose contact state (probability > 0.5) is the true one.

    Parameters
    ----------
    contact_prob : ndarray of shape (F, 2)
    truth_contact : ndarray of shape (F, 2)
        lambda, rho (NaN = no contact).

    Returns
    -------
    ndarray of shape (2,)
        Left, right.
    """
    estimated = np.asarray(contact_prob) > 0.5
    true = ~np.isnan(np.asarray(truth_contact))
    return (estimated == true).mean(axis=0)


def detection_lag(contact_prob: np.ndarray, truth_contact: np.ndarray, frames: np.ndarray) -> list[int | None]:
    """Per hand, frames from the first true grasp (no contact -> contact) to its detection.

    The first frame at or after the true grasp whose probability exceeds 0.5, minus the grasp's
    frame; None when the hand never grasps in the truth (held from the start or never held), or
    the grasp is never detected.
    """
    lags: list[int | None] = []
    held = ~np.isnan(np.asarray(truth_contact))
    for k in range(2):
        starts = np.flatnonzero(held[1:, k] & ~held[:-1, k]) + 1
        if starts.size == 0:
            lags.append(None)
            continue
        start = int(starts[0])
        detected = np.flatnonzero(np.asarray(contact_prob)[start:, k] > 0.5)
        lags.append(int(frames[start + detected[0]] - frames[start]) if detected.size else None)
    return lags


# --------------------------------------------------------------------------------------------
# Recomputing Eq. 7 from stored poses


def recompute_view_errors(
    model: KinematicModel,
    cameras: Sequence[Camera],
    silhouettes: Iterable[Sequence[np.ndarray | ObservedMask]],
    poses: np.ndarray,
    stick_matrices: np.ndarray | None = None,
    stick_cones: np.ndarray | None = None,
    ring_points: int = DEFAULT_RING_POINTS,
) -> np.ndarray:
    """``1 - IoU`` per frame and view of stored pose estimates (one or several runs).

    Parameters
    ----------
    model : KinematicModel
        The body model the poses belong to.
    cameras : sequence of V cameras
    silhouettes : iterable of F sequences of V masks
        The observed silhouettes of each frame (bool (H, W) arrays or ObservedMask); read
        lazily, one frame at a time, so that each frame's masks serve every run.
    poses : ndarray of shape (F, D) or (N, F, D)
        N runs' poses of the same F frames.
    stick_matrices : ndarray of shape (F, 4, 4) or (N, F, 4, 4), optional
        The stick rendered with the bodies (see the module notes): one for every run (the
        tracked stick), or one per run (the true stick with the true pose, say).
    stick_cones : ndarray of shape (1, 4), optional
        Required with ``stick_matrices``.

    Returns
    -------
    ndarray of shape (F, V) or (N, F, V), matching ``poses``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    single = poses.ndim == 2
    runs = poses[None] if single else poses
    if runs.ndim != 3 or runs.shape[2] != model.n_params:
        raise ValueError(f"poses must have shape (F, {model.n_params}) or (N, F, {model.n_params}), got {poses.shape}")
    n_frames = runs.shape[1]
    if stick_matrices is not None:
        stick_matrices = np.asarray(stick_matrices, dtype=np.float64)
        if stick_matrices.shape == (n_frames, 4, 4):
            stick_matrices = np.broadcast_to(stick_matrices, (runs.shape[0], n_frames, 4, 4))
        if stick_matrices.shape != (runs.shape[0], n_frames, 4, 4):
            raise ValueError(f"stick_matrices must have shape ({n_frames}, 4, 4) or "
                             f"({runs.shape[0]}, {n_frames}, 4, 4), got {stick_matrices.shape}")
    out = np.full((runs.shape[0], n_frames, len(cameras)), np.nan)
    count = 0
    for f, masks in enumerate(silhouettes):
        if f >= n_frames:
            raise ValueError(f"silhouettes: more than the {n_frames} frames of poses")
        if len(masks) != len(cameras):
            raise ValueError(f"silhouettes: frame {f} has {len(masks)} masks for {len(cameras)} cameras")
        observed = [m if isinstance(m, ObservedMask) else ObservedMask.from_mask(m) for m in masks]
        for r in range(runs.shape[0]):
            stick = None if stick_matrices is None else stick_matrices[r, f]
            out[r, f] = view_errors(model, cameras, observed, runs[r, f], stick, stick_cones, ring_points)
        count += 1
    if count != n_frames:
        raise ValueError(f"silhouettes: {count} frames for {n_frames} poses")
    return out[0] if single else out


def mean_over_views(errors_per_view: np.ndarray, views: Sequence[str], chosen: Sequence[str]) -> np.ndarray:
    """Eq. 7 per frame: the mean of ``errors_per_view`` (F, V), columns ``views``, over the
    ``chosen`` views; shape (F,), NaN when none is chosen. Same arithmetic as :func:`heldout_error`."""
    errors_per_view = np.asarray(errors_per_view, dtype=np.float64)
    if not chosen:
        return np.full(errors_per_view.shape[0], np.nan)
    unknown = [v for v in chosen if v not in views]
    if unknown:
        raise ValueError(f"views {', '.join(unknown)} not among {', '.join(views)}")
    index = [list(views).index(v) for v in chosen]
    return np.mean(errors_per_view[:, index], axis=1)


# --------------------------------------------------------------------------------------------
# Evaluating a results file

FROM_FRAME = 20
LOST_MM = 150.0
"""A frame whose mean 3D joint error exceeds this (mm) counts as lost (``lost_by_truth_frames``)."""
"""Means "from frame 20" run over capture frame indices >= this (the paper's "after 20 frames")."""

RUN_MAIN_NAME = ""
RUN_LABELS = {RUN_MAIN_NAME: "object_context", "baseline": "baseline"}
"""Summary names of the runs of a file from before the ``run_labels`` attribute; a newer file's
are its own (``Results.label``)."""
BASELINE_LABEL = "baseline"

HANDS = ("left", "right")


@dataclass(frozen=True, eq=False)
class RunEvaluation:
    """The evaluation of one run of a results file, per frame.

    Attributes
    ----------
    name : str
        The run's label: ``object_context``, ``human``, ``hand`` or ``baseline`` (``Results.label``).
    stored_error : ndarray of shape (F,)
        Eq. 7 from the stored per-view errors over the evaluation's views.
    error : ndarray of shape (F,), or None
        Eq. 7 recomputed from the stored poses (None without a capture).
    error_per_view : ndarray of shape (F, U), or None
        Recomputed ``1 - IoU``, columns :attr:`Evaluation.views`.
    stored_error_per_view : ndarray of shape (F, U)
    contact_prob : ndarray of shape (F, 2)
    status : ndarray of int, shape (F,)
    joint_error : dict of str to ndarray of shape (F,), or None
        Mean 3D error (mm) per frame: ``all`` and each :data:`JOINT_GROUPS` key (None without
        ground truth).
    contact_accuracy : ndarray of shape (2,), or None
        Left, right.
    detection_lag : list of 2 (int or None), or None
    sight_error : dict of str to ndarray of shape (F,), or None
        :func:`sight_line_errors` of the tracking view (``along``, ``across``); None without a
        capture, a ground truth, or a single tracking view.
    confidence : ndarray of shape (F,), or None
        The loss detector's stored confidence (all NaN for a file written before it).
    """

    name: str
    stored_error: np.ndarray
    error: np.ndarray | None
    error_per_view: np.ndarray | None
    stored_error_per_view: np.ndarray
    contact_prob: np.ndarray
    status: np.ndarray
    joint_error: dict[str, np.ndarray] | None
    contact_accuracy: np.ndarray | None
    detection_lag: list[int | None] | None
    sight_error: dict[str, np.ndarray] | None = None
    confidence: np.ndarray | None = None

    @property
    def best_error(self) -> np.ndarray:
        """The recomputed Eq. 7 when there is one, else the stored."""
        return self.stored_error if self.error is None else self.error

    def summary(self, frames: np.ndarray) -> dict[str, Any]:
        """JSON-ready summary (keys documented in :meth:`Evaluation.summary`)."""
        late = np.asarray(frames) >= FROM_FRAME
        eq7: dict[str, Any] = {
            "stored_mean": _mean(self.stored_error),
            "stored_mean_from_frame_20": _mean(self.stored_error[late]),
            "recomputed_mean": None if self.error is None else _mean(self.error),
            "max_abs_diff": None,
        }
        if self.error is not None:
            both = np.isfinite(self.error) & np.isfinite(self.stored_error)
            eq7["max_abs_diff"] = float(np.abs(self.error - self.stored_error)[both].max()) if both.any() else None
        eq7["mean"] = eq7["recomputed_mean"] if self.error is not None else eq7["stored_mean"]
        eq7["mean_from_frame_20"] = _mean(self.best_error[late])
        joints = None
        if self.joint_error is not None:
            joints = {group: {"mean": _mean(e), "median": _median(e), "mean_from_frame_20": _mean(e[late])}
                      for group, e in self.joint_error.items()}
        sight = None
        if self.sight_error is not None:
            sight = {side: {"mean": _mean(e), "median": _median(e)} for side, e in self.sight_error.items()}
        return {
            "eq7": eq7,
            "joint_error_mm": joints,
            "joint_error_sight_mm": sight,
            "contact_accuracy": None if self.contact_accuracy is None else dict(zip(HANDS, map(float, self.contact_accuracy))),
            "detection_lag_frames": None if self.detection_lag is None else dict(zip(HANDS, self.detection_lag)),
            "contact_frames": {h: int((self.contact_prob[:, k] > 0.5).sum()) for k, h in enumerate(HANDS)},
            "flagged_frames": int((np.asarray(self.status) != 0).sum()),
            **self._loss_summary(),
        }

    def _loss_summary(self) -> dict[str, Any]:
        """The lost-frame counts and the confidence (see the module docstring, "Lost frames")."""
        status = np.asarray(self.status)
        confidence = None if self.confidence is None else np.asarray(self.confidence, dtype=np.float64)
        known = confidence is not None and bool(np.isfinite(confidence).any())
        truth_lost = None
        if self.joint_error is not None:
            truth_lost = int((np.nan_to_num(self.joint_error["all"], nan=np.inf) > LOST_MM).sum())
        return {
            "lost_frames": int(((status & Status.LOST) != 0).sum()),
            "recovered_frames": int(((status & Status.RECOVERED) != 0).sum()),
            "judged_lost_frames": int((confidence == 0).sum()) if known else None,
            "lost_by_truth_frames": truth_lost,
            "confidence": {"mean": _mean(confidence), "min": float(np.nanmin(confidence))} if known else None,
        }


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The evaluation of one results file (:func:`evaluate_results`).

    Attributes
    ----------
    path : Path
    label : str
        A short name for tables (the file's stem unless told otherwise).
    frames : ndarray of int64, shape (F,)
    views : tuple of str
        The U views Eq. 7 averages here.
    runs : dict of str to RunEvaluation
        By label: the main run (``object_context``, ``human`` or ``hand``) first, then ``baseline``
        when the file has one.
    complete : bool
    capture : Path or None
        The capture the masks came from (None: Eq. 7 not recomputed).
    groundtruth : Path or None
    truth_contact : ndarray of shape (F, 2), or None
        True lambda, rho (NaN = no contact) at the results' frames.
    object_centre_error, object_axis_error : ndarray of shape (F,), or None
        Tracked stick against the truth: centre (mm), axis direction (degrees).
    results : Results
        The file read.
    truth_error : ndarray of shape (F,), or None
        Eq. 7 of the *ground-truth* pose (and stick) on the same views and masks: the floor the
        masks' segmentation noise and the model's shape leave to any tracker (None without both
        a capture and a ground truth of the tracker's model).
    """

    path: Path
    label: str
    frames: np.ndarray
    views: tuple[str, ...]
    runs: dict[str, RunEvaluation]
    complete: bool
    capture: Path | None
    groundtruth: Path | None
    truth_contact: np.ndarray | None
    object_centre_error: np.ndarray | None
    object_axis_error: np.ndarray | None
    results: Any = None
    truth_error: np.ndarray | None = None
    reference: ReferenceComparison | None = None
    eq7_heldout: bool = True

    @property
    def main(self) -> RunEvaluation:
        return next(iter(self.runs.values()))  # the main run comes first

    @property
    def baseline(self) -> RunEvaluation | None:
        return self.runs.get("baseline")

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary of the file. Keys (stable; a value is null when not known)::

            file, label, complete, frames, first_frame, last_frame, capture, groundtruth,
            views                       the views Eq. 7 averages
            eq7_heldout                 false when one of them is a tracking view (heldout: none):
                                        Eq. 7 is then not held out
            object: {centre_error_mm: {mean, median}, axis_error_deg: {mean, median}} or null
            groundtruth_eq7: {mean, mean_from_frame_20} or null   Eq. 7 of the true pose: the floor
            runs: {object_context | human | hand: RUN, baseline: RUN (when the file has one)}
            reference: {...}            only with a reference keypoints file (ReferenceComparison.summary);
                                        each RUN then also has reference_error_mm and
                                        reference_joint_error_mm

        where RUN is::

            eq7: {mean, mean_from_frame_20,            recomputed when a capture was read, else stored
                  stored_mean, stored_mean_from_frame_20, recomputed_mean,
                  max_abs_diff}                       max over frames of |stored - recomputed|
            joint_error_mm: {all|torso|arms|hands|legs: {mean, median, mean_from_frame_20}} or null
            joint_error_sight_mm: {along|across: {mean, median}} or null
                                                      all points' error along / across the tracking
                                                      view's lines of sight (its depth / image plane)
            contact_accuracy: {left, right} or null   fraction of frames, state = prob > 0.5
            detection_lag_frames: {left, right} or null   per hand: int or null (no grasp / never detected)
            contact_frames: {left, right}             frames with contact probability > 0.5
            flagged_frames                            frames with a nonzero /human/status
            lost_frames, recovered_frames             frames flagged lost / recovered (human.recovery)
            judged_lost_frames                        frames of stored confidence 0, or null
            lost_by_truth_frames                      frames of mean joint error > 150 mm, or null
            confidence: {mean, min} or null           the loss detector's stored confidence
        """
        frames = self.frames
        obj = None
        if self.object_centre_error is not None:
            obj = {"centre_error_mm": {"mean": _mean(self.object_centre_error),
                                       "median": _median(self.object_centre_error)},
                   "axis_error_deg": {"mean": _mean(self.object_axis_error),
                                      "median": _median(self.object_axis_error)}}
        floor = None
        if self.truth_error is not None:
            late = self.truth_error[frames >= FROM_FRAME]
            floor = {"mean": _mean(self.truth_error), "mean_from_frame_20": _mean(late)}
        out = {
            "file": str(self.path),
            "label": self.label,
            "complete": bool(self.complete),
            "frames": int(frames.shape[0]),
            "first_frame": int(frames[0]) if frames.size else None,
            "last_frame": int(frames[-1]) if frames.size else None,
            "capture": None if self.capture is None else str(self.capture),
            "groundtruth": None if self.groundtruth is None else str(self.groundtruth),
            "views": list(self.views),
            "eq7_heldout": bool(self.eq7_heldout),
            "object": obj,
            "groundtruth_eq7": floor,
            "runs": {name: run.summary(frames) for name, run in self.runs.items()},
        }
        if self.reference is not None:
            reference = self.reference.summary(frames)
            out["reference"] = reference["reference"]
            for name, extra in reference["runs"].items():
                out["runs"][name].update(extra)
        return out


def tracking_models(capture, results) -> tuple[KinematicModel, np.ndarray | None]:
    """The body model and stick cones a run tracked with: the body of the results' ``/subject``
    (``init.shape``'s fit, or the capture's subject it was written from), else for a file from
    before it ``body_model(capture.meta.subject)``; and the stick of ``capture.yaml`` (None when
    the results have no object), as :func:`hoitrack_cli.pipeline.plan_run` builds them.

    Raises
    ------
    ValueError
        The results' parameters are not the model's, or the capture describes no stick.
    """
    from ..models.body import body_model
    from ..models.stick import stick_model

    model = body_model(capture.meta.subject if results.subject is None else results.subject)
    if tuple(model.param_names) != tuple(results.param_names):
        raise ValueError("the results' pose parameters are not the body model's")
    if results.object_matrix is None:
        return model, None
    if capture.meta.object is None:
        raise ValueError(f"{capture.root}: capture.yaml describes no object to render the stick with")
    return model, stick_model(capture.meta.object.length_mm, capture.meta.object.radius_mm).cones


def truth_rows(frames: np.ndarray, truth_frames: np.ndarray) -> np.ndarray:
    """Row index into a ground truth of each results frame, shape (F,); ValueError naming the
    frames the truth lacks."""
    lookup = {int(f): i for i, f in enumerate(np.asarray(truth_frames))}
    missing = [int(f) for f in frames if int(f) not in lookup]
    if missing:
        shown = ", ".join(map(str, missing[:5])) + (" ..." if len(missing) > 5 else "")
        raise ValueError(f"the ground truth has no frame(s) {shown}")
    return np.array([lookup[int(f)] for f in frames], dtype=np.int64)


def tracking_views(results) -> tuple[str, ...]:
    """The views the human was tracked on (the stored config's ``views.human``; ``all``: every
    view of the file), () when the config cannot be read."""
    try:
        human = (yaml.safe_load(results.config_yaml) or {}).get("views", {}).get("human", "cam0")
    except (yaml.YAMLError, AttributeError):
        return ()
    names = tuple(results.views) if human == "all" else (human,) if isinstance(human, str) else tuple(human or ())
    return tuple(v for v in names if v in results.views)


def default_eq7_views(results) -> tuple[str, ...]:
    """The views Eq. 7 averages by default: the file's held-out views, or, when it holds none
    out by ``views.heldout: none``, its tracking views (as the tracker stored ``/eval/error``)."""
    if results.heldout_views:
        return tuple(results.heldout_views)
    try:
        heldout = (yaml.safe_load(results.config_yaml) or {}).get("views", {}).get("heldout")
    except (yaml.YAMLError, AttributeError):
        return ()
    return tracking_views(results) if heldout == "none" else ()


def tracking_view(results) -> str | None:
    """The one view the human was tracked on (the stored config's ``views.human``), or None
    when the config names several (or none can be read)."""
    try:
        human = (yaml.safe_load(results.config_yaml) or {}).get("views", {}).get("human")
    except (yaml.YAMLError, AttributeError):
        return None
    if isinstance(human, list) and len(human) == 1:
        human = human[0]
    return human if isinstance(human, str) else None


def evaluate_results(
    results,
    *,
    capture=None,
    truth=None,
    views: Sequence[str] | None = None,
    label: str | None = None,
    groundtruth_path: Path | None = None,
) -> Evaluation:
    """Evaluate a results file's runs: Eq. 7 recomputed, ground-truth metrics.

    Parameters
    ----------
    results : Results
        From :func:`hoitrack_cli.io.results.read_results`.
    capture : Capture, optional
        The capture the run tracked; its silhouettes, calibration, subject and stick
        dimensions recompute Eq. 7. None: only the stored values.
    truth : GroundTruth, optional
        Adds the 3D joint, object and contact metrics.
    views : sequence of str, optional
        The views Eq. 7 averages (default: the file's held-out views; its tracking views when it
        holds none out, :func:`default_eq7_views`).
    label : str, optional
        The file's name in tables (default: the file's stem).
    groundtruth_path : Path, optional
        Recorded in the summary.

    Raises
    ------
    ValueError
        A view the file does not have, a capture that lacks a frame or view of the results, a
        ground truth without the results' frames or joints.
    """
    chosen = tuple(default_eq7_views(results) if views is None else views)
    unknown = [v for v in chosen if v not in results.views]
    if unknown:
        raise ValueError(f"--views: {', '.join(unknown)} not among the file's views ({', '.join(results.views)})")
    names = [n for n in (RUN_MAIN_NAME, "baseline") if n in results.runs]
    recomputed: dict[str, np.ndarray] = {}
    rows = None if truth is None else truth_rows(results.frames, truth.frames)
    truth_error = None
    if capture is not None and chosen:
        missing = [v for v in chosen if v not in capture.views]
        if missing:
            raise ValueError(f"{capture.root}: no view(s) {', '.join(missing)} in the capture")
        beyond = [int(f) for f in results.frames if not 0 <= int(f) < capture.frame_count]
        if beyond:
            raise ValueError(f"{capture.root}: the capture has no frame {beyond[0]} (it has {capture.frame_count})")
        model, stick_cones = tracking_models(capture, results)
        cameras = [capture.camera(v) for v in chosen]
        masks = ([capture.silhouette(v, int(f)) for v in chosen] for f in results.frames)
        poses = [results.run(n).pose for n in names]
        sticks = None if stick_cones is None else [results.object_matrix] * len(names)
        with_truth = rows is not None and tuple(truth.param_names) == tuple(model.param_names)
        if with_truth:  # the true pose as one more run, in the same pass over the masks
            poses.append(truth.human_pose[rows])
            if sticks is not None:
                sticks.append(results.object_matrix if truth.object_matrix is None else truth.object_matrix[rows])
        per_view = recompute_view_errors(model, cameras, masks, np.stack(poses), None if sticks is None else
                                         np.stack(sticks), stick_cones)
        recomputed = dict(zip(names, per_view))
        if with_truth:
            truth_error = mean_over_views(per_view[-1], chosen, chosen)
    view = tracking_view(results)
    sight_centre = None
    if capture is not None and rows is not None and view in capture.views:
        sight_centre = capture.camera(view).center
    runs = {}
    for name in names:
        run = results.run(name)
        stored_per_view = np.asarray(run.error_per_view)[:, [results.views.index(v) for v in chosen]]
        joint_error = accuracy = lag = sight = None
        if rows is not None:
            groups = ["all"] + [g for g in JOINT_GROUPS if all(n in results.joint_names and n in truth.joint_names
                                                                 for n in JOINT_GROUPS[g])]
            joint_error = {g: joint_errors(run.joints, results.joint_names, truth.joints[rows], truth.joint_names, g)
                           for g in groups}
            accuracy = contact_accuracy(run.contact_prob, truth.contact[rows])
            lag = detection_lag(run.contact_prob, truth.contact[rows], results.frames)
            if sight_centre is not None:
                sight = sight_line_errors(run.joints, results.joint_names, truth.joints[rows], truth.joint_names,
                                          sight_centre)
        per_view = recomputed.get(name)
        runs[results.label(name)] = RunEvaluation(
            name=results.label(name),
            stored_error=mean_over_views(run.error_per_view, results.views, chosen),
            error=None if per_view is None else mean_over_views(per_view, chosen, chosen),
            error_per_view=per_view,
            stored_error_per_view=stored_per_view,
            contact_prob=np.asarray(run.contact_prob),
            status=np.asarray(run.status),
            joint_error=joint_error,
            contact_accuracy=accuracy,
            detection_lag=lag,
            sight_error=sight,
            confidence=np.asarray(run.confidence),
        )
    centre = axis = None
    if rows is not None and results.object_matrix is not None and truth.object_matrix is not None:
        centre, axis = object_errors(results.object_matrix, truth.object_matrix[rows])
    return Evaluation(
        path=Path(results.path), label=label or Path(results.path).stem, frames=np.asarray(results.frames),
        views=chosen, runs=runs, complete=bool(results.complete),
        capture=None if capture is None else Path(capture.root), groundtruth=groundtruth_path,
        truth_contact=None if rows is None else truth.contact[rows],
        object_centre_error=centre, object_axis_error=axis, results=results, truth_error=truth_error,
        eq7_heldout=not set(chosen) & set(tracking_views(results)),
    )


def stored_capture_path(results) -> Path | None:
    """The ``capture`` of a results file's stored config (None when it names none)."""
    try:
        config = yaml.safe_load(results.config_yaml)
    except yaml.YAMLError:
        return None
    capture = config.get("capture") if isinstance(config, dict) else None
    return Path(capture) if isinstance(capture, str) and capture else None


def open_results(path: str | Path, *, capture: str | Path | None = None, allow_incomplete: bool = False):
    """Read a results file and open the capture it tracked.

    Parameters
    ----------
    path : str or Path
    capture : str or Path, optional
        The capture folder (default: the ``capture`` of the file's stored config).
    allow_incomplete : bool
        Accept an interrupted run (its frames written).

    Returns
    -------
    results : Results
    capture : Capture

    Raises
    ------
    ResultsFileError
        A bad, incomplete (unless ``allow_incomplete``) or foreign results file.
    CaptureError
        The capture cannot be found or opened.
    """
    from ..core.errors import CaptureError
    from ..io.capture import Capture
    from ..io.results import ResultsFileError, read_results

    results = read_results(path, allow_incomplete=True)
    if not results.complete and not allow_incomplete:
        raise ResultsFileError(
            f"{results.path}: incomplete run ({results.n_frames} frames written; interrupted?): pass "
            "--allow-incomplete to use the frames written, or finish it with 'hoitrack track CONFIG --resume'"
        )
    if capture is None:
        capture = stored_capture_path(results)
        if capture is None:
            raise CaptureError(f"{results.path}: the stored config names no capture; give --capture DIR")
        if not Path(capture).is_dir():
            raise CaptureError(f"{capture}: the capture the run tracked (stored config) is not there; "
                               "give --capture DIR")
    return results, Capture.open(capture)


def load_evaluation(
    path: str | Path,
    *,
    capture: str | Path | None = None,
    groundtruth: str | Path | None = None,
    views: Sequence[str] | None = None,
    allow_incomplete: bool = False,
    label: str | None = None,
    reference: str | Path | None = None,
    reference_up: str = "auto",
    reference_units: str = "auto",
    reference_person: int | None = None,
) -> Evaluation:
    """Read a results file, its capture and ground truth, and evaluate it (:func:`evaluate_results`).

    Parameters
    ----------
    path : str or Path
        The results file.
    capture : str or Path, optional
        The capture folder (default: the ``capture`` of the file's stored config).
    groundtruth : str or Path, optional
        A ground-truth file (default: the capture's ``groundtruth.h5``, when it has one).
    views : sequence of str, optional
        The views Eq. 7 averages (default: the file's held-out views; its tracking views when it
        holds none out, :func:`default_eq7_views`).
    allow_incomplete : bool
        Evaluate the frames an interrupted run wrote.
    label : str, optional
        The file's name in tables (default: its stem).
    reference : str or Path, optional
        Another tracker's 3D keypoints (TRC, Anipose CSV, EasyMocap JSON; read with
        ``reference_up``, ``reference_units``, ``reference_person`` by
        :func:`hoitrack_cli.io.keypoints.read_keypoints`): adds :func:`reference_comparison`.

    Raises
    ------
    ResultsFileError
        A bad, incomplete (unless ``allow_incomplete``) or foreign results file.
    CaptureError
        The capture cannot be found or opened, or does not fit the results; a bad ground truth.
    InputError
        A malformed reference file, or one that shares no frame or joint with the run.
    """
    import dataclasses

    from ..core.errors import CaptureError
    from ..io.keypoints import read_keypoints
    from ..io.results import read_groundtruth

    keypoints = None
    if reference is not None:
        keypoints = read_keypoints(reference, up=reference_up, units=reference_units, person=reference_person)

    results, opened = open_results(path, capture=capture, allow_incomplete=allow_incomplete)
    gt_path = Path(groundtruth) if groundtruth is not None else opened.groundtruth
    truth = read_groundtruth(gt_path) if gt_path is not None else None
    try:
        evaluation = evaluate_results(results, capture=opened, truth=truth, views=views, label=label,
                                      groundtruth_path=gt_path)
    except ValueError as exc:
        raise CaptureError(f"{results.path}: {exc}") from None
    if keypoints is not None:
        evaluation = dataclasses.replace(evaluation, reference=reference_comparison(results, keypoints))
    return evaluation


# --------------------------------------------------------------------------------------------
# Against another tracker's keypoints (``evaluate --reference``)

REFERENCE_NOTE = ("joint centres differ between trackers and from body40's (a COCO hip is not exactly body40's "
                  "hip joint): these errors include that difference")


@dataclass(frozen=True, eq=False)
class ReferenceComparison:
    """A results file's joints against another tracker's keypoints (:func:`reference_comparison`).

    Attributes
    ----------
    path : Path
    format : str
        ``trc``, ``anipose`` or ``easymocap``.
    joints : tuple of str, length K
        The body40 points compared: those the run stores and the file maps to
        (:func:`hoitrack_cli.io.keypoints.body40_names`), in the run's order.
    file_names : tuple of str, length K
        The file's name of each.
    left_out : tuple of str
        The file's points not compared: no body40 meaning, or only an approximate one (``kp_*``).
    not_in_file : tuple of str
        The run's points the file has no counterpart for.
    frames_compared : int
        Results frames the file has (frame index ``f`` of the file is capture frame ``f``).
    errors : dict of str to ndarray of shape (F, K)
        Per run label, the distance (mm) of each point per results frame; NaN where the file
        lacks the frame or the point.
    """

    path: Path
    format: str
    joints: tuple[str, ...]
    file_names: tuple[str, ...]
    left_out: tuple[str, ...]
    not_in_file: tuple[str, ...]
    frames_compared: int
    errors: dict[str, np.ndarray]

    def group_errors(self, run: str) -> dict[str, np.ndarray]:
        """Per frame, the mean over the compared points of ``all`` and of each
        :data:`JOINT_GROUPS` key that has any (NaN where a frame has none), mm."""
        out = {}
        for group in ("all", *JOINT_GROUPS):
            columns = [k for k, n in enumerate(self.joints) if group == "all" or n in JOINT_GROUPS[group]]
            if columns:
                out[group] = _nanmean_rows(self.errors[run][:, columns])
        return out

    def summary(self, frames: np.ndarray) -> dict[str, Any]:
        """``{reference: ..., runs: {run: ...}}``: the file summary's ``reference`` and each run's ``reference_error_mm`` (``{all|torso|arms|
        hands|legs: {mean, median, mean_from_frame_20}}``, groups with a compared point) and
        ``reference_joint_error_mm`` (``{joint: {mean, median}}``)."""
        late = np.asarray(frames) >= FROM_FRAME
        runs = {}
        for run, errors in self.errors.items():
            runs[run] = {
                "reference_error_mm": {g: {"mean": _mean(e), "median": _median(e), "mean_from_frame_20": _mean(e[late])}
                                       for g, e in self.group_errors(run).items()},
                "reference_joint_error_mm": {n: {"mean": _mean(errors[:, k]), "median": _median(errors[:, k])}
                                             for k, n in enumerate(self.joints)},
            }
        return {
            "reference": {"file": str(self.path), "format": self.format, "joints": list(self.joints),
                          "file_names": dict(zip(self.joints, self.file_names)), "left_out": list(self.left_out),
                          "not_in_file": list(self.not_in_file), "frames_compared": self.frames_compared,
                          "note": REFERENCE_NOTE},
            "runs": runs,
        }


def reference_comparison(results, keypoints) -> ReferenceComparison:
    """Compare every run of a results file with another tracker's keypoints.

    The file's points are mapped to body40's (:func:`hoitrack_cli.io.keypoints.body40_names`);
    those the run also stores are compared (approximate ``kp_*`` head points are not). Results
    frame ``f`` is compared with the file's frame index ``f``.

    Raises
    ------
    InputError
        Naming the file: no joint or no frame in common with the run.
    """
    from ..core.errors import InputError
    from ..io.keypoints import APPROXIMATE, body40_names

    mapped, _ = body40_names(keypoints.names)
    run_names = list(results.joint_names)
    by_target = {t: n for n, t in mapped.items() if t not in APPROXIMATE}
    joints = tuple(n for n in run_names if n in by_target)
    left_out = tuple(n for n in keypoints.names if n not in mapped or mapped[n] not in joints)
    if not joints:
        raise InputError(f"{keypoints.path}: no point of the file means one of the run's joints "
                         f"(the file's points: {', '.join(keypoints.names[:12])}; see hoitrack_cli/io/keypoints.py)")
    frames = np.asarray(results.frames)
    lookup = {int(f): i for i, f in enumerate(keypoints.frames)}
    rows = np.array([lookup.get(int(f), -1) for f in frames])
    if not np.any(rows >= 0):
        raise InputError(f"{keypoints.path}: no frame in common with {results.path} (its frames {int(frames[0])} to "
                         f"{int(frames[-1])}; the file's {int(keypoints.frames[0])} to {int(keypoints.frames[-1])})")
    columns = [list(keypoints.names).index(by_target[n]) for n in joints]
    theirs = np.full((frames.size, len(joints), 3), np.nan)
    theirs[rows >= 0] = keypoints.positions[rows[rows >= 0]][:, columns]
    errors = {}
    for name in (n for n in (RUN_MAIN_NAME, "baseline") if n in results.runs):
        ours = np.asarray(results.run(name).joints, dtype=np.float64)[:, [run_names.index(n) for n in joints]]
        errors[results.label(name)] = np.linalg.norm(ours - theirs, axis=-1)
    return ReferenceComparison(
        path=Path(keypoints.path), format=keypoints.format, joints=joints,
        file_names=tuple(by_target[n] for n in joints), left_out=left_out,
        not_in_file=tuple(n for n in run_names if n not in joints), frames_compared=int(np.sum(rows >= 0)),
        errors=errors)


def _nanmean_rows(values: np.ndarray) -> np.ndarray:
    finite = np.isfinite(values)
    count = finite.sum(axis=1)
    total = np.where(finite, values, 0.0).sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def reference_joint_table(summaries: Sequence[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Per joint, the mean error (mm) against the reference of every run of every summary that has
    one: rows the joints compared (``joint (file's name)``), columns as :func:`summary_table`."""
    columns, joints, names = [], [], {}
    for s in summaries:
        if "reference" not in s:
            continue
        for j in s["reference"]["joints"]:
            if j not in joints:
                joints.append(j)
                names[j] = s["reference"]["file_names"][j]
        for run in s["runs"]:
            title = run.replace("_", " ") if len(summaries) == 1 else (
                s["label"] if run != BASELINE_LABEL else f"{s['label']} {run}")
            columns.append((title, s["runs"][run].get("reference_joint_error_mm", {})))
    header = ["joint (reference name)"] + [c[0] for c in columns]
    rows = [[f"{j} ({names[j]})"] + [_format(_get(c[1], (j, "mean")), ".1f") for c in columns] for j in joints]
    return header, rows


# --------------------------------------------------------------------------------------------
# Comparing runs

TABLE_ROWS = (
    # (label, key path into a run summary, or into the file's for FILE_KEYS; is an error; format)
    ("Eq. 7 mean", ("eq7", "mean"), True, ".3f"),
    ("Eq. 7 mean, frames >= 20", ("eq7", "mean_from_frame_20"), True, ".3f"),
    ("Eq. 7 stored mean", ("eq7", "stored_mean"), True, ".3f"),
    ("Eq. 7 max |stored - recomputed|", ("eq7", "max_abs_diff"), False, ".1e"),
    ("Eq. 7 of the true pose, mean", ("groundtruth_eq7", "mean"), False, ".3f"),
    ("Eq. 7 of the true pose, frames >= 20", ("groundtruth_eq7", "mean_from_frame_20"), False, ".3f"),
    ("3D joint error mm, mean", ("joint_error_mm", "all", "mean"), True, ".1f"),
    ("3D joint error mm, median", ("joint_error_mm", "all", "median"), True, ".1f"),
    ("  torso, mean", ("joint_error_mm", "torso", "mean"), True, ".1f"),
    ("  arms, mean", ("joint_error_mm", "arms", "mean"), True, ".1f"),
    ("  hands, mean", ("joint_error_mm", "hands", "mean"), True, ".1f"),
    ("  legs, mean", ("joint_error_mm", "legs", "mean"), True, ".1f"),
    ("  along the tracking view's sight lines, mean", ("joint_error_sight_mm", "along", "mean"), True, ".1f"),
    ("  across them (its image plane), mean", ("joint_error_sight_mm", "across", "mean"), True, ".1f"),
    ("3D error vs reference mm, mean", ("reference_error_mm", "all", "mean"), True, ".1f"),
    ("3D error vs reference mm, median", ("reference_error_mm", "all", "median"), True, ".1f"),
    ("  torso, mean (reference)", ("reference_error_mm", "torso", "mean"), True, ".1f"),
    ("  arms, mean (reference)", ("reference_error_mm", "arms", "mean"), True, ".1f"),
    ("  hands, mean (reference)", ("reference_error_mm", "hands", "mean"), True, ".1f"),
    ("  legs, mean (reference)", ("reference_error_mm", "legs", "mean"), True, ".1f"),
    ("contact accuracy, left", ("contact_accuracy", "left"), False, ".3f"),
    ("contact accuracy, right", ("contact_accuracy", "right"), False, ".3f"),
    ("detection lag frames, left", ("detection_lag_frames", "left"), False, "d"),
    ("detection lag frames, right", ("detection_lag_frames", "right"), False, "d"),
    ("flagged frames", ("flagged_frames",), False, "d"),
    ("frames lost (joint error > 150 mm)", ("lost_by_truth_frames",), False, "d"),
    ("frames judged lost (confidence 0)", ("judged_lost_frames",), False, "d"),
    ("frames flagged lost (human.recovery)", ("lost_frames",), False, "d"),
    ("  of which recovered", ("recovered_frames",), False, "d"),
    ("confidence, mean", ("confidence", "mean"), False, ".3f"),
    ("stick centre error mm, median", ("object", "centre_error_mm", "median"), False, ".1f"),
    ("stick centre error mm, mean", ("object", "centre_error_mm", "mean"), False, ".1f"),
    ("stick axis error deg, median", ("object", "axis_error_deg", "median"), False, ".2f"),
    ("stick axis error deg, mean", ("object", "axis_error_deg", "mean"), False, ".2f"),
)
"""The rows of :func:`summary_table`; the ``is an error`` ones get ratios."""

FILE_KEYS = ("object", "groundtruth_eq7")
"""Table key paths that start with these read the file's summary, not a run's."""

COMPARED = ("eq7.mean", "eq7.mean_from_frame_20", "joint_error_mm.all.mean", "joint_error_mm.arms.mean")
"""The errors whose ratios :func:`comparisons` reports, as dotted key paths into a run summary."""


def _get(mapping: Any, keys: Sequence[str]) -> Any:
    for key in keys:
        if not isinstance(mapping, dict) or key not in mapping:
            return None
        mapping = mapping[key]
    return mapping


def _ratio(value: Any, reference: Any) -> float | None:
    if not isinstance(value, (int, float)) or not isinstance(reference, (int, float)) or reference == 0:
        return None
    return float(value) / float(reference)


def comparisons(summaries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Pairs of runs compared, with the ratios of their errors (``run / reference``).

    Within each file that has a baseline: the main run (``object_context``) against ``baseline``.
    With several files: each later file's main run against the first file's.

    Parameters
    ----------
    summaries : sequence of dict
        :meth:`Evaluation.summary` of each file.

    Returns
    -------
    list of dict
        Each ``{run, reference, ratios: {key: float or null}}``; ``run`` and ``reference`` are
        ``"<label>:<run name>"``, keys are :data:`COMPARED`.
    """
    pairs = []
    for s in summaries:
        if "baseline" in s["runs"]:
            pairs.append(((s, _main_label(s)), (s, "baseline")))
    for s in summaries[1:]:
        pairs.append(((s, _main_label(s)), (summaries[0], _main_label(summaries[0]))))
    out = []
    for (a, ra), (b, rb) in pairs:
        ratios = {key: _ratio(_get(a["runs"][ra], key.split(".")), _get(b["runs"][rb], key.split(".")))
                  for key in COMPARED}
        out.append({"run": f"{a['label']}:{ra}", "reference": f"{b['label']}:{rb}", "ratios": ratios})
    return out


def summary_table(summaries: Sequence[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """The side-by-side table of runs, as text cells.

    Columns: the metric, one per run (``object context`` / ``baseline`` for one file;
    ``<label>`` / ``<label> baseline`` for several), then one ratio column per comparison
    (:func:`comparisons`), filled on the error rows. Rows: :data:`TABLE_ROWS` that have a value
    in at least one run.

    Returns
    -------
    header : list of str
    rows : list of list of str
    """
    columns = []
    for s in summaries:
        for name in s["runs"]:
            if len(summaries) == 1:
                title = name.replace("_", " ")
            else:
                title = s["label"] if name != BASELINE_LABEL else f"{s['label']} {name}"
            columns.append((title, s, name))
    pairs = comparisons(summaries)
    header = ["metric"] + [c[0] for c in columns]
    for p in pairs:
        if len(summaries) == 1:
            header.append("ratio")
        else:
            header.append(f"ratio {_short(p['run'])} / {_short(p['reference'])}")
    by_key = {f"{s['label']}:{name}": (s, name) for s in summaries for name in s["runs"]}
    rows = []
    for label, keys, is_error, spec in TABLE_ROWS:
        values = [_cell_value(s, name, keys) for _, s, name in columns]
        if all(v is None for v in values):
            continue
        row = [label] + [_format(v, spec) for v in values]
        for p in pairs:
            if not is_error:
                row.append("")
                continue
            (sa, na), (sb, nb) = by_key[p["run"]], by_key[p["reference"]]
            ratio = _ratio(_cell_value(sa, na, keys), _cell_value(sb, nb, keys))
            row.append("-" if ratio is None else f"{ratio:.2f}")
        rows.append(row)
    return header, rows


def _short(name: str) -> str:
    label, run = name.rsplit(":", 1)
    return label if run != BASELINE_LABEL else f"{label} {run}"


def _main_label(summary: dict[str, Any]) -> str:
    """The label of a file summary's main run (``object_context``, ``human``, ``hand``): its first."""
    return next(iter(summary["runs"]))


def _cell_value(summary: dict[str, Any], run: str, keys: Sequence[str]) -> Any:
    if keys[0] in FILE_KEYS:
        return _get(summary, keys)
    return _get(summary["runs"][run], keys)


def _format(value: Any, spec: str) -> str:
    if value is None or isinstance(value, bool):
        return "-" if value is None else ("yes" if value else "no")
    value = float(value)
    if not np.isfinite(value):
        return "-"
    if spec == "d":
        return str(int(round(value)))
    if spec == ".1e" and value == 0:
        return "0"
    return format(value, spec)


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain-text table: the first column left-aligned, the others right-aligned."""
    table = [list(header)] + [list(r) for r in rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines = []
    for k, row in enumerate(table):
        cells = [row[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(row[1:], widths[1:])]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _mean(values: np.ndarray) -> float | None:
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def _median(values: np.ndarray) -> float | None:
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else None
