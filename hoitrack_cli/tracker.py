"""The tracking pipeline of the CVPR paper (Section 5): first the object, then the human.

This module holds the **object stage** so far: the stick tracked with an annealed particle filter
on all selected views against the object masks, Eq. 3 averaged over views (see
:mod:`hoitrack_cli.likelihood`). The human stage (one view, contact states, Eq. 4-6) builds on
it in issue 4.

Pure computation: observed masks come in as :class:`~hoitrack_cli.render.ObservedMask` per view,
progress goes out through a callback; the CLI and the results writer do the files.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .apf import AnnealingSchedule, anneal
from .camera import Camera
from .likelihood import silhouette_errors
from .models.stick import STICK_ROLL_INDEX, stick_model, stick_pose_to_matrix
from .render import DEFAULT_RING_POINTS, ObservedMask

# Per-frame motion std of the stick at 30 fps (Eq. 2 with a diagonal C): centre 25 mm, azimuth
# and tilt 0.08 rad; roll, unobservable in a silhouette, gets none. Chosen to cover a stick
# swung in a walking hand (up to ~40 mm and ~0.1 rad a frame in the sample captures); the
# annealing layers then shrink it.
STICK_MOTION_STD_30FPS = np.array([25.0, 25.0, 25.0, 0.08, 0.08, 0.0])


@dataclass(frozen=True)
class ObjectSettings:
    """The object filter: the paper's 500 particles and 10 layers on all views."""

    particles: int = 500
    layers: int = 10
    motion_std: np.ndarray = field(default_factory=lambda: STICK_MOTION_STD_30FPS.copy())
    ring_points: int = DEFAULT_RING_POINTS

    def __post_init__(self) -> None:
        std = np.asarray(self.motion_std, dtype=np.float64)
        if std.shape != (6,) or np.any(std < 0):
            raise ValueError(f"motion_std must be 6 non-negative values, got {self.motion_std!r}")
        if std[STICK_ROLL_INDEX] != 0:
            raise ValueError("the stick's roll is unobservable and must get no motion noise")
        object.__setattr__(self, "motion_std", std)


@dataclass(frozen=True)
class ObjectFrame:
    """The object filter's answer for one frame.

    Attributes
    ----------
    pose : ndarray of shape (6,)
        Weighted-mean stick pose.
    matrix : ndarray of shape (4, 4)
    ess : float
        Effective sample size after the last layer's weighting.
    error : float
        Mean over views of 1 - IoU of the estimate's silhouette.
    """

    pose: np.ndarray
    matrix: np.ndarray
    ess: float
    error: float


def object_error_function(cameras: Sequence[Camera], observed: Sequence[ObservedMask], length: float,
                          radius: float, ring_points: int = DEFAULT_RING_POINTS) -> Callable[[np.ndarray], np.ndarray]:
    """Mean over views of ``1 - IoU`` for stick poses (P, 6) -> (P,)."""
    cones = stick_model(length, radius).cones

    def errors(poses: np.ndarray) -> np.ndarray:
        transforms = stick_pose_to_matrix(poses)[:, None]
        return silhouette_errors(cameras, observed, transforms, cones, ring_points).mean(axis=1)

    return errors


def track_object(
    cameras: Sequence[Camera],
    frames: Iterable[Sequence[ObservedMask]],
    initial_pose: np.ndarray,
    length: float,
    radius: float,
    rng: np.random.Generator,
    settings: ObjectSettings = ObjectSettings(),
    progress: Callable[[int, ObjectFrame], None] | None = None,
) -> list[ObjectFrame]:
    """Track the stick through a sequence of frames (the object APF of Section 5).

    Parameters
    ----------
    cameras : sequence of C cameras
    frames : iterable of sequences of C observed object masks, one per frame
    initial_pose : ndarray of shape (6,)
        The stick pose at the first frame (from ground truth or an initialiser): all particles
        start there and the first frame's diffusion spreads them.
    length, radius : float
        The stick's dimensions, mm.
    rng : numpy.random.Generator
    settings : ObjectSettings
    progress : callable, optional
        ``progress(frame_index, frame_result)`` after each frame.
    """
    schedule = AnnealingSchedule(layers=settings.layers)
    particles = np.repeat(np.asarray(initial_pose, dtype=np.float64)[None], settings.particles, axis=0)
    weights = None
    results = []
    for index, observed in enumerate(frames):
        error_fn = object_error_function(cameras, observed, length, radius, settings.ring_points)
        result = anneal(particles, settings.motion_std, error_fn, schedule, rng, weights=weights)
        particles, weights = result.particles, result.weights
        estimate = result.estimate
        frame = ObjectFrame(estimate, stick_pose_to_matrix(estimate), float(result.ess[-1]),
                            float(error_fn(estimate[None])[0]))
        results.append(frame)
        if progress is not None:
            progress(index, frame)
    return results
