"""Re-initialise a lost body locally from the current silhouettes (issue 16, item 6).

When the confidence of :mod:`hoitrack_cli.tracking.confidence` says the body is lost, the run
searches the current frame again with the bootstrap's machinery (:mod:`hoitrack_cli.init.bootstrap`:
the staged, partitioned annealing of :data:`~hoitrack_cli.init.bootstrap.STAGES` on the error of
the human tracker), on the tracking views only -- so the held-out views stay held out -- and
*locally*: from a few starts near where the body was, at a fraction of the bootstrap's std, with a
smaller budget than the first frame's search:

1. **starts** (:func:`recovery_starts`): the last pose judged good; with two tracking views or
   more also the lost estimate itself (a loss of one limb keeps the rest right) and the last
   good pose moved to the x, y of the current visual hull's centroid (the tracking views' body
   masks: silhouettes minus the stick's masks). With one view only the last good pose: the hull
   is a cone through the rig's box whose centroid says nothing about depth, and a lost estimate
   off in depth fits its one view as well as the truth does (on walk_stick's cam0, knocked 300 mm
   and 90 degrees at frame 10, starting from it too gave a recovered pose 285 mm off at the fit
   of a good frame; the last good pose is the only start whose depth is known).
2. **choice**: each start goes through the first stage (root and trunk) alone; the start with
   the lowest error goes on, its weighted set through the remaining stages
   (:func:`hoitrack_cli.init.bootstrap.anneal_stages`), every stage at ``std_factor`` times the
   bootstrap's std.
3. the weighted mean of the final set, or its best particle when that is better
   (:func:`~hoitrack_cli.init.bootstrap.best_of_set`).

The caller compares the result's error with the lost estimate's and keeps the better one. The
contact state of the new pose (:func:`recovered_contact`): a hand that held the stick before the
loss keeps its contact coordinate, its arm moved onto the stick by Eq. 5's ``K``
(:func:`hoitrack_cli.tracking.contact.project_onto_contacts`), when that costs at most
:data:`KEEP_CONTACT_TOLERANCE` of error (a search that does not know the contact can leave the
hand a few cm off the stick, and the capture test would then drop a grasp the person never let
go of); every other hand gets Eq. 4's capture test, as at the first frame.

Cost: ``starts x particles x layers`` for the choice and ``(len(STAGES) - 1) x particles x
layers`` after it: with the defaults (3 starts, 200 particles, 4 layers) 2,400 + 6,400
evaluations, about nine frames of the tracker's 1,000.

Conventions: world mm, Z up; masks bool (H, W); poses (D,) model parameters. Shapes: C views,
D parameters. Pure array code: no file I/O.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..core.camera import Camera
from ..models.kinematic import KinematicModel, forward_kinematics
from ..render.hull import visual_hull
from ..tracking.contact import hand_stick_distances, project_onto_contacts
from .bootstrap import STAGES, anneal_stages, best_of_set

HULL_VOXEL_MM = 40.0
"""The voxel of the recovery's visual hull: only its centroid is used."""

KEEP_CONTACT_TOLERANCE = 0.02
"""The error (mean ``1 - IoU``) a recovered pose may lose for its held hands to keep their grasp."""


@dataclass(frozen=True)
class RecoveryReport:
    """What the local re-initialisation found.

    Attributes
    ----------
    error : float
        The error (the tracker's, on the tracking views) of the recovered pose.
    start_errors : tuple of float
        Each start's error after the first stage, in :func:`recovery_starts` order.
    chosen : int
        The start that went on.
    evaluations : int
    seconds : float
    """

    error: float
    start_errors: tuple[float, ...]
    chosen: int
    evaluations: int
    seconds: float


def recovery_starts(model: KinematicModel, last_good: np.ndarray, lost: np.ndarray,
                    cameras: Sequence[Camera], body_masks: Sequence[np.ndarray] | None,
                    bounds: tuple[np.ndarray, np.ndarray] | None = None) -> list[np.ndarray]:
    """The poses (D,) the search starts from (see the module docstring, step 1).

    Parameters
    ----------
    model : KinematicModel
    last_good, lost : ndarray of shape (D,)
        The last pose judged good, the lost estimate.
    cameras : sequence of C cameras
        The tracking views.
    body_masks : sequence of C bool arrays (H, W), or None
        Their silhouettes minus the stick; None (or one view): no hull start.
    bounds : (lower (3,), upper (3,)), optional
        The hull's carving box (the rig's); default that of ``cameras``.
    """
    limits = model.limits
    starts = [np.clip(np.asarray(p, dtype=np.float64), limits[:, 0], limits[:, 1]) for p in (last_good, lost)]
    if len(cameras) < 2:
        return starts[:1]
    if body_masks is not None:
        tolerance = 1 if len(cameras) > 2 else 0
        hull = visual_hull(list(cameras), [np.asarray(m, dtype=bool) for m in body_masks], HULL_VOXEL_MM,
                           tolerance=tolerance, bounds=bounds)
        if len(hull.points):
            moved = starts[0].copy()
            moved[model.root_translation[:2]] = hull.centre[:2]
            starts.append(np.clip(moved, limits[:, 0], limits[:, 1]))
    return starts


def recover_pose(model: KinematicModel, error_fn, starts: Sequence[np.ndarray], rng: np.random.Generator,
                 particles: int = 200, layers: int = 4, std_factor: float = 0.5,
                 stages: Sequence[tuple[Sequence[str] | None, float]] = STAGES) -> tuple[np.ndarray, RecoveryReport]:
    """Search one frame locally from ``starts`` (see the module docstring, steps 2 and 3).

    Parameters
    ----------
    model : KinematicModel
    error_fn : callable
        Poses (P, D) -> errors (P,): the tracker's error on the tracking views.
    starts : sequence of ndarray of shape (D,)
    rng : numpy.random.Generator
    particles, layers : int
        Of every stage.
    std_factor : float
        On the bootstrap's :data:`~hoitrack_cli.init.bootstrap.SEARCH_STD` (> 0).
    stages : sequence of (groups or None, factor)
        The first is the choice stage; at least two.

    Returns
    -------
    pose : ndarray of shape (D,)
        Within the model's joint limits.
    report : RecoveryReport
    """
    began = time.perf_counter()
    if not starts:
        raise ValueError("starts: needs at least one pose")
    if len(stages) < 2:
        raise ValueError("stages: needs the choice stage and at least one more")
    if not std_factor > 0:
        raise ValueError(f"std_factor: must be > 0, got {std_factor}")
    for name, value, low in (("particles", particles, 2), ("layers", layers, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    evaluations = 0
    first = []
    for start in starts:
        result, n = anneal_stages(model, error_fn, np.repeat(np.asarray(start, dtype=np.float64)[None], particles,
                                                             axis=0), None, stages[:1], layers, rng, std_factor)
        evaluations += n
        first.append(result)
    start_errors = tuple(float(r.errors.min()) for r in first)
    chosen = int(np.argmin(start_errors))
    result, n = anneal_stages(model, error_fn, first[chosen].particles, first[chosen].weights, stages[1:], layers,
                              rng, std_factor)
    evaluations += n
    pose, error = best_of_set(result, error_fn, model.limits)
    return pose, RecoveryReport(error=error, start_errors=start_errors, chosen=chosen, evaluations=evaluations,
                                seconds=time.perf_counter() - began)


def capture_test(model: KinematicModel, pose: np.ndarray, stick_matrix: np.ndarray, stick_length: float,
                 stick_radius: float, threshold_mm: float) -> np.ndarray:
    """Eq. 4's capture test on one pose (D,): lambda, rho (2,) of a hand within ``threshold_mm``
    of the stick (4, 4), NaN for the others."""
    transforms = forward_kinematics(model, np.asarray(pose, dtype=np.float64)[None])
    distance, coordinate = hand_stick_distances(model, transforms, stick_matrix, stick_length, stick_radius)
    return np.where(distance[0] < threshold_mm, coordinate[0], np.nan)


def recovered_contact(model: KinematicModel, pose: np.ndarray, held: np.ndarray, error_fn,
                      stick_matrix: np.ndarray, stick_length: float, stick_radius: float, threshold_mm: float,
                      motion_std: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The recovered pose's contact state (see the module docstring).

    Parameters
    ----------
    pose : ndarray of shape (D,)
    held : ndarray of shape (2,)
        lambda, rho before the loss (NaN = free hand).
    error_fn : callable
        The tracker's error, particles (P, D + 2) -> (P,).
    stick_matrix : ndarray of shape (4, 4)
    motion_std : ndarray of shape (D,)
        Eq. 2's std: the metric of Eq. 5's least change.

    Returns
    -------
    pose : ndarray of shape (D,)
    contact : ndarray of shape (2,)
    error : float
    """
    free = capture_test(model, pose, stick_matrix, stick_length, stick_radius, threshold_mm)
    error = float(error_fn(np.concatenate([pose, free])[None])[0])
    held = np.asarray(held, dtype=np.float64)
    if not np.isfinite(held).any():
        return pose, free, error
    moved = project_onto_contacts(model, pose[None], held[None], stick_matrix, stick_radius, model.limits,
                                  np.asarray(motion_std, dtype=np.float64))[0]
    contact = np.where(np.isfinite(held), held,
                       capture_test(model, moved, stick_matrix, stick_length, stick_radius, threshold_mm))
    moved_error = float(error_fn(np.concatenate([moved, contact])[None])[0])
    if moved_error <= error + KEEP_CONTACT_TOLERANCE:
        return moved, contact, moved_error
    return pose, free, error


__all__ = ["HULL_VOXEL_MM", "KEEP_CONTACT_TOLERANCE", "RecoveryReport", "capture_test", "recover_pose",
           "recovered_contact", "recovery_starts"]
