"""The tracking pipeline of the CVPR paper (Section 5): first the object, then the human.

Two stages, each a function over a sequence of frames:

- :func:`track_object`: the stick tracked with an annealed particle filter on all selected views
  against the object masks, Eq. 3 averaged over views (see :mod:`hoitrack_cli.likelihood`);
- :func:`track_human`: the body on one view, the contact points lambda, rho in the state, Eq. 4
  propagation and the Eq. 5-6 constraints by rejection sampling
  (:func:`hoitrack_cli.contact.constrained_proposal`); without object context, the baseline.

The run over a capture (config, held-out error of Eq. 7, results file, CLI) is issue 4's.

Pure computation: observed masks come in as :class:`~hoitrack_cli.render.ObservedMask` per view,
progress goes out through a callback; the CLI and the results writer do the files.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .apf import AnnealingSchedule, anneal
from .camera import Camera
from .contact import constrained_proposal, contact_probability
from .likelihood import silhouette_errors
from .models.kinematic import forward_kinematics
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


# --------------------------------------------------------------------------------------------
# The human stage: one view, contact states in the state (Section 4.2)


@dataclass(frozen=True)
class HumanSettings:
    """The human filter: the paper's 100 particles and 10 layers on one view.

    ``object_context=False`` is the paper's baseline: the same filter without contact states,
    constraints or interpenetration tests.
    """

    particles: int = 100
    layers: int = 10
    object_context: bool = True
    p_letgo: float = 0.01
    threshold_mm: float = 100.0
    slide_sigma_mm: float = 10.0
    ring_points: int = DEFAULT_RING_POINTS


@dataclass(frozen=True)
class HumanFrame:
    """The human filter's answer for one frame.

    Attributes
    ----------
    pose : ndarray of shape (D,)
        Weighted-mean body parameters.
    contact : ndarray of shape (2,)
        lambda, rho (mm): the weighted mean over the particles in contact, for a hand whose
        contact probability exceeds 0.5; NaN otherwise.
    contact_prob : ndarray of shape (2,)
    ess : float
    rejections : int
        Samples rejected by the constraints over the frame's layers.
    at_bound : int
        Particle draws that hit the rejection bound (the frame is then flagged).
    error : float
        1 - IoU of the estimate in the tracking view.
    """

    pose: np.ndarray
    contact: np.ndarray
    contact_prob: np.ndarray
    ess: float
    rejections: int
    at_bound: int
    error: float


def human_error_function(model, camera: Camera, observed: ObservedMask,
                         ring_points: int = DEFAULT_RING_POINTS) -> Callable[[np.ndarray], np.ndarray]:
    """Eq. 3's ``1 - IoU`` of the body silhouette in the tracking view, for particles (P, D + 2) -> (P,).

    The stick is not rendered with the body: as in the paper's experiments (Section 5), the thin
    stick barely changes the silhouette, so the likelihood uses the body alone.
    """
    rendered = model.rendered
    cones = model.cones[rendered]

    def errors(particles: np.ndarray) -> np.ndarray:
        transforms = np.ascontiguousarray(forward_kinematics(model, particles[:, : model.n_params])[:, rendered])
        return silhouette_errors([camera], [observed], transforms, cones, ring_points)[:, 0]

    return errors


def track_human(
    model,
    camera: Camera,
    frames: Iterable[ObservedMask],
    stick_matrices: Iterable[np.ndarray | None],
    initial_pose: np.ndarray,
    initial_contact: np.ndarray,
    motion_std: np.ndarray,
    stick_length: float,
    stick_radius: float,
    rng: np.random.Generator,
    settings: HumanSettings = HumanSettings(),
    progress: Callable[[int, HumanFrame], None] | None = None,
) -> list[HumanFrame]:
    """Track the body on one view, with the tracked stick as context (Sections 3-4).

    Parameters
    ----------
    model : KinematicModel
        The tracker's body model (body40 with the capture's subject dimensions).
    camera : Camera
        The single tracking view.
    frames : iterable of ObservedMask
        The tracking view's silhouettes.
    stick_matrices : iterable of (4, 4) arrays
        The object stage's stick transform per frame (ignored without object context).
    initial_pose : ndarray of shape (D,)
    initial_contact : ndarray of shape (2,)
        lambda, rho at the first frame (NaN = no contact), as the paper initialises the true
        contact state.
    motion_std : ndarray of shape (D,)
        Eq. 2's per-frame std (the motion model at the capture's frame rate).
    """
    dim = model.n_params
    half = stick_length / 2.0
    std = np.concatenate([np.asarray(motion_std, dtype=np.float64), [0.0, 0.0]])
    limits = np.concatenate([model.limits, [[-half, half], [-half, half]]])
    contact = np.asarray(initial_contact, dtype=np.float64) if settings.object_context else np.full(2, np.nan)
    state = np.concatenate([np.asarray(initial_pose, dtype=np.float64), contact])
    particles = np.repeat(state[None], settings.particles, axis=0)
    schedule = AnnealingSchedule(layers=settings.layers)
    weights = None
    results = []
    proposal = None
    for index, (observed, stick) in enumerate(zip(frames, stick_matrices)):
        if not settings.object_context:
            stick = None
        if proposal is None:  # built on the first frame, which supplies the first stick pose
            proposal = _human_proposal(model, stick, stick_length, stick_radius, settings)
        proposal.start_frame(stick)
        error_fn = human_error_function(model, camera, observed, settings.ring_points)
        result = anneal(particles, std, error_fn, schedule, rng, weights=weights, limits=limits, propose=proposal)
        particles, weights = result.particles, result.weights
        frame = _human_estimate(particles, weights, dim, result, proposal, error_fn)
        results.append(frame)
        if progress is not None:
            progress(index, frame)
    return results


def _human_proposal(model, stick, stick_length, stick_radius, settings: HumanSettings):
    if not settings.object_context:
        return constrained_proposal(model, None, None, None, object_context=False)
    return constrained_proposal(model, stick, stick_length, stick_radius, p_letgo=settings.p_letgo,
                                threshold_mm=settings.threshold_mm, slide_sigma_mm=settings.slide_sigma_mm)


def _human_estimate(particles, weights, dim, result, proposal, error_fn) -> HumanFrame:
    pose = np.average(particles[:, :dim], axis=0, weights=weights)
    prob = contact_probability(particles[:, dim:], weights)
    contact = np.full(2, np.nan)
    for k in range(2):
        held = np.isfinite(particles[:, dim + k])
        if prob[k] > 0.5:
            contact[k] = np.average(particles[held, dim + k], weights=weights[held])
    error = float(error_fn(np.concatenate([pose, contact])[None])[0])
    stats = proposal.stats
    return HumanFrame(pose, contact, prob, float(result.ess[-1]), int(stats.rejections), int(stats.at_bound), error)
