"""The tracking pipeline of the CVPR paper (Section 5): first the object, then the human.

Two stages, each a function over a sequence of frames:

- :func:`track_object`: the stick tracked with an annealed particle filter on all selected views
  against the object masks, Eq. 3 averaged over views (see :mod:`hoitrack_cli.tracking.likelihood`);
- :func:`track_human`: the body on one view, the contact points lambda, rho in the state, Eq. 4
  propagation and the Eq. 5-6 constraints by rejection sampling
  (:func:`hoitrack_cli.tracking.contact.constrained_proposal`); without object context, the baseline.

Each stage is a filter object stepped one frame at a time (:class:`ObjectFilter`,
:class:`HumanFilter`) whose particle set can be saved and restored, so a run over a capture
(:mod:`hoitrack_cli.pipeline`) can resume exactly; :func:`track_object` and :func:`track_human`
run them over a whole sequence.

Pure computation: observed masks come in as :class:`~hoitrack_cli.render.spans.ObservedMask` per view,
progress goes out through a callback; the CLI and the results writer do the files.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.camera import Camera
from ..models.kinematic import forward_kinematics
from ..models.stick import STICK_ROLL_INDEX, stick_model, stick_pose_to_matrix
from ..render.spans import DEFAULT_RING_POINTS, ObservedMask
from .apf import AnnealingSchedule, anneal, particle_set_state, restore_particle_set
from .chamfer import chamfer_terms, chamfer_views
from .contact import (
    DEFAULT_MAX_TRIES,
    FLIP_PROBABILITY,
    FLIP_WITHIN_MM,
    PENETRATION_TOLERANCE_MM,
    constrained_proposal,
    contact_errors,
    contact_probability,
)
from .likelihood import silhouette_errors
from .partition import anneal_partitioned, body_partitions, evaluations_per_frame
from .refine import refine_body_pose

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


class ObjectFilter:
    """The object APF, stepped one frame at a time; its state is the weighted particle set.

    Parameters
    ----------
    cameras : sequence of C cameras
    initial_pose : ndarray of shape (6,)
        The stick pose at the first frame: all particles start there and the first frame's
        diffusion spreads them.
    length, radius : float
        The stick's dimensions, mm.
    settings : ObjectSettings

    Attributes
    ----------
    particles : ndarray of shape (P, 6)
    weights : ndarray of shape (P,), or None
        None while the set is unweighted (before the first frame).
    """

    def __init__(self, cameras: Sequence[Camera], initial_pose: np.ndarray, length: float, radius: float,
                 settings: ObjectSettings = ObjectSettings()) -> None:
        self.cameras = list(cameras)
        self.length = float(length)
        self.radius = float(radius)
        self.settings = settings
        self.schedule = AnnealingSchedule(layers=settings.layers)
        pose = np.asarray(initial_pose, dtype=np.float64)
        if pose.shape != (6,) or not np.isfinite(pose).all():
            raise ValueError(f"initial_pose must be 6 finite values, got shape {pose.shape}")
        self.particles = np.repeat(pose[None], settings.particles, axis=0)
        self.weights: np.ndarray | None = None

    def step(self, observed: Sequence[ObservedMask], rng: np.random.Generator) -> ObjectFrame:
        """Anneal one frame against the C object masks ``observed``."""
        error_fn = object_error_function(self.cameras, observed, self.length, self.radius, self.settings.ring_points)
        result = anneal(self.particles, self.settings.motion_std, error_fn, self.schedule, rng, weights=self.weights)
        self.particles, self.weights = result.particles, result.weights
        estimate = result.estimate
        return ObjectFrame(estimate, stick_pose_to_matrix(estimate), float(result.ess[-1]),
                           float(error_fn(estimate[None])[0]))

    def state(self) -> dict[str, np.ndarray]:
        """The particle set, to restore a resumed run exactly (:meth:`restore`)."""
        return particle_set_state(self.particles, self.weights)

    def restore(self, state: dict[str, np.ndarray]) -> None:
        self.particles, self.weights = restore_particle_set(state, self.particles.shape)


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
    length, radius : float
        mm.
    rng : numpy.random.Generator
        One stream for the whole sequence (the run over a capture uses one per frame instead).
    settings : ObjectSettings
    progress : callable, optional
        ``progress(frame_index, frame_result)`` after each frame.
    """
    tracker = ObjectFilter(cameras, initial_pose, length, radius, settings)
    results = []
    for index, observed in enumerate(frames):
        results.append(tracker.step(observed, rng))
        if progress is not None:
            progress(index, results[-1])
    return results


# --------------------------------------------------------------------------------------------
# The human stage: one view, contact states in the state (Section 4.2)


HUMAN_SEARCHES = ("paper", "partitioned")
# The partitioned search's budget: 100 (temporal layer) + 100 x 3 + 4 x 50 x 3 = 1000 evaluations
# a frame, the paper's 100 x 10.
DEFAULT_PARTITIONS = (("trunk", 100, 3), ("l_arm", 50, 3), ("r_arm", 50, 3), ("l_leg", 50, 3), ("r_leg", 50, 3))


@dataclass(frozen=True)
class HumanSettings:
    """The human filter: the paper's 100 particles and 10 layers on one view.

    ``object_context=False`` is the paper's baseline: the same filter without contact states,
    constraints or interpenetration tests. ``render_object`` adds the tracked stick to each
    particle's silhouette (Section 4.1's joint rendering): the observed silhouettes contain the
    stick, and a body rendered alone is drawn towards its pixels (on grasp, seeds 0-5, the
    median arm-joint error fell from 108 to 68 mm with it). The baseline never renders it: it
    knows no object. ``flip_probability`` and ``flip_within_mm``: the depth flips of a free arm
    whose mirror image lands at the stick (:mod:`hoitrack_cli.tracking.contact`'s notes; 0 turns them
    off, the paper's proposal).

    ``search``: ``"paper"`` is the plain APF, ``particles`` x ``layers`` over the whole body;
    ``"partitioned"`` is :mod:`hoitrack_cli.tracking.partition`'s search: one whole-body temporal
    layer of ``particles`` (``layers`` unused), then each partition of ``partitions``
    (``(name, particles, layers)`` for trunk, l_arm, r_arm, l_leg, r_leg, in search order).

    ``chamfer_weight`` (>= 0, dimensionless): the error is ``(1 - IoU) + chamfer_weight x`` the
    silhouette-boundary chamfer term (:mod:`hoitrack_cli.tracking.chamfer`: pixels over
    ``sqrt(|D|)``), averaged over the views; 0 is Eq. 3 alone, bit for bit. ``refine_steps``
    (>= 0): Levenberg-Marquardt steps on the chamfer residuals after the annealing
    (:mod:`hoitrack_cli.tracking.refine`); an accepted refinement replaces the estimate and
    moves every particle by the same offset (:meth:`HumanFilter.step`); 0: none.
    """

    particles: int = 100
    layers: int = 10
    object_context: bool = True
    p_letgo: float = 0.01
    threshold_mm: float = 100.0
    slide_sigma_mm: float = 10.0
    tolerance_mm: float = PENETRATION_TOLERANCE_MM
    max_tries: int = DEFAULT_MAX_TRIES
    render_object: bool = True
    move_with_object: bool = True
    flip_probability: float = FLIP_PROBABILITY
    flip_within_mm: float = FLIP_WITHIN_MM
    ring_points: int = DEFAULT_RING_POINTS
    search: str = "paper"
    partitions: tuple[tuple[str, int, int], ...] = DEFAULT_PARTITIONS
    chamfer_weight: float = 0.0
    refine_steps: int = 0

    def __post_init__(self) -> None:
        if self.search not in HUMAN_SEARCHES:
            raise ValueError(f"search: expected one of {list(HUMAN_SEARCHES)}, got {self.search!r}")
        if not (np.isfinite(self.chamfer_weight) and self.chamfer_weight >= 0):
            raise ValueError(f"chamfer_weight: must be finite and >= 0, got {self.chamfer_weight!r}")
        if isinstance(self.refine_steps, bool) or int(self.refine_steps) != self.refine_steps or self.refine_steps < 0:
            raise ValueError(f"refine_steps: must be an integer >= 0, got {self.refine_steps!r}")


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
    degenerate : bool
        Some layer had no particle with a finite error (uniform weights there).
    empty : bool
        The tracking view's silhouette was empty (no measurement: the prediction is kept).
    evaluations : int
        Particles passed to the error function over the frame's layers (the paper: 100 x 10).
    """

    pose: np.ndarray
    contact: np.ndarray
    contact_prob: np.ndarray
    ess: float
    rejections: int
    at_bound: int
    error: float
    degenerate: bool = False
    empty: bool = False
    evaluations: int = 0


def human_error_function(model, camera: Camera | Sequence[Camera], observed: ObservedMask | Sequence[ObservedMask],
                         ring_points: int = DEFAULT_RING_POINTS,
                         stick: tuple[np.ndarray, np.ndarray] | None = None,
                         chamfer_weight: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
    """Eq. 3's ``1 - IoU`` of the body silhouette in the tracking view, for particles (P, D + 2) -> (P,).

    Parameters
    ----------
    camera, observed : a camera and its silhouette, or sequences of C of them
        The tracking view (the paper: one); with several, the mean over them.
    stick : (matrix (4, 4), cones (1, 4)), optional
        The tracked stick, rendered with every particle's body (joint rendering, Section 4.1).
        None: the body alone.
    chamfer_weight : float
        > 0 adds ``chamfer_weight x`` the chamfer term of each view
        (:func:`hoitrack_cli.tracking.chamfer.chamfer_terms`) to its ``1 - IoU`` before the mean.
    """
    cameras = [camera] if isinstance(camera, Camera) else list(camera)
    masks = [observed] if isinstance(observed, ObservedMask) else list(observed)
    rendered = model.rendered
    cones = model.cones[rendered]
    if stick is not None:
        cones = np.concatenate([cones, stick[1]])

    def errors(particles: np.ndarray) -> np.ndarray:
        transforms = forward_kinematics(model, particles[:, : model.n_params])[:, rendered]
        if stick is not None:
            stick_part = np.broadcast_to(stick[0], (transforms.shape[0], 1, 4, 4))
            transforms = np.concatenate([transforms, stick_part], axis=1)
        transforms = np.ascontiguousarray(transforms)
        per_view = silhouette_errors(cameras, masks, transforms, cones, ring_points)
        if chamfer_weight > 0:
            per_view = per_view + chamfer_weight * chamfer_terms(cameras, views, transforms, cones)
        return per_view.mean(axis=1)

    views = chamfer_views(masks) if chamfer_weight > 0 else None
    return errors


class HumanFilter:
    """The human APF on one view, stepped one frame at a time (Sections 3-4).

    The state is ``(P, D + 2)``: body parameters, then lambda, rho (NaN = no contact).

    Parameters
    ----------
    model : KinematicModel
        The tracker's body model (body40 with the capture's subject dimensions).
    camera : Camera or sequence of Camera
        The tracking view (the paper: one); with several, Eq. 3 averages over them.
    initial_pose : ndarray of shape (D,)
    initial_contact : ndarray of shape (2,)
        lambda, rho at the first frame (NaN = no contact), as the paper initialises the true
        contact state; ignored without object context.
    motion_std : ndarray of shape (D,)
        Eq. 2's per-frame std (the motion model at the capture's frame rate).
    stick_length, stick_radius : float or None
        mm; may be None without object context.
    settings : HumanSettings
    """

    def __init__(self, model, camera: Camera, initial_pose: np.ndarray, initial_contact: np.ndarray,
                 motion_std: np.ndarray, stick_length: float | None, stick_radius: float | None,
                 settings: HumanSettings = HumanSettings()) -> None:
        self.model = model
        self.camera = camera
        self.settings = settings
        self.dim = model.n_params
        self.stick_length = stick_length
        self.stick_radius = stick_radius
        std = np.asarray(motion_std, dtype=np.float64)
        if std.shape != (self.dim,):
            raise ValueError(f"Invalid motion_std shape {std.shape}: expected ({self.dim},).")
        self.std = np.concatenate([std, [0.0, 0.0]])
        half = (stick_length or 1.0) / 2.0
        self.limits = np.concatenate([model.limits, [[-half, half], [-half, half]]])
        contact = np.asarray(initial_contact, dtype=np.float64) if settings.object_context else np.full(2, np.nan)
        state = np.concatenate([np.asarray(initial_pose, dtype=np.float64), contact])
        self.partitions = None
        if settings.search == "partitioned":
            self.partitions = body_partitions(model.param_names, {n: (p, a) for n, p, a in settings.partitions})
        count = settings.particles if self.partitions is None else self.partitions[-1].particles
        self.particles = np.repeat(state[None], count, axis=0)
        self.weights: np.ndarray | None = None
        self.schedule = AnnealingSchedule(layers=settings.layers)
        self.proposal = None
        self.refined_frames = 0

    @property
    def evaluations_per_frame(self) -> int:
        """Error-function evaluations per frame (the paper's search: particles x layers)."""
        if self.partitions is None:
            return self.settings.particles * self.settings.layers
        return evaluations_per_frame(self.settings.particles, self.partitions)

    def step(self, observed: ObservedMask | Sequence[ObservedMask], stick_matrix: np.ndarray | None,
             rng: np.random.Generator) -> HumanFrame:
        """Anneal one frame against the tracking view's silhouette (one per camera), with this
        frame's stick transform (4, 4) as context (ignored without object context)."""
        settings = self.settings
        stick = stick_matrix if settings.object_context else None
        if self.proposal is None:  # built on the first frame, which supplies the first stick pose
            self.proposal = _human_proposal(self.model, stick, self.stick_length, self.stick_radius, settings,
                                            _first_camera(self.camera).center)
        self.proposal.start_frame(stick)
        error_fn = self.error_function(observed, stick_matrix)
        result = self._anneal(error_fn, rng)
        self.particles, self.weights = result.particles, result.weights
        masks = [observed] if isinstance(observed, ObservedMask) else list(observed)
        frame = _human_estimate(self.particles, self.weights, self.dim, result, self.proposal, error_fn,
                                empty=all(m.area == 0 for m in masks))
        if settings.refine_steps > 0 and not frame.empty:
            frame = self._refine(frame, masks, stick, error_fn)
        return frame

    def _refine(self, frame: HumanFrame, masks: Sequence[ObservedMask], stick: np.ndarray | None,
                error_fn) -> HumanFrame:
        """``settings.refine_steps`` Levenberg-Marquardt steps on the chamfer from the annealed
        estimate (:mod:`hoitrack_cli.tracking.refine`). Kept only when it does not raise this filter's
        own error and every held hand still meets Eq. 6 (E < T_E); then every particle moves by the
        same offset (clipped into the limits), so the set's mean follows and the next frame predicts
        from the refined pose instead of redoing the same correction. ``refined_frames`` counts them."""
        settings = self.settings
        cameras = [self.camera] if isinstance(self.camera, Camera) else list(self.camera)
        rendered_stick = None
        if stick is not None and settings.render_object:
            rendered_stick = (np.asarray(stick, dtype=np.float64), stick_model(self.stick_length, self.stick_radius).cones)
        refined = refine_body_pose(self.model, cameras, chamfer_views(masks), frame.pose, settings.refine_steps,
                                   rendered_stick).x
        error = float(error_fn(np.concatenate([refined, frame.contact])[None])[0])
        held = np.isfinite(frame.contact)
        if held.any():
            e = contact_errors(self.model, refined[None], frame.contact[None], stick, self.stick_radius)[0]
            if not (e[held] < settings.threshold_mm).all():
                return frame
        if not error <= frame.error:
            return frame
        limits = self.limits[: self.dim]
        self.particles[:, : self.dim] = np.clip(self.particles[:, : self.dim] + (refined - frame.pose),
                                                limits[:, 0], limits[:, 1])
        self.refined_frames += 1
        return dataclasses.replace(frame, pose=refined, error=error)

    def error_function(self, observed: ObservedMask | Sequence[ObservedMask],
                       stick_matrix: np.ndarray | None) -> Callable[[np.ndarray], np.ndarray]:
        """The error this filter weights by on a frame's tracking-view silhouettes, with the stick
        (4, 4) rendered with the body when it does so: particles (P, D [+ 2]) -> (P,)."""
        settings = self.settings
        stick = stick_matrix if settings.object_context else None
        rendered_stick = None
        if stick is not None and settings.render_object:
            rendered_stick = (np.asarray(stick, dtype=np.float64), stick_model(self.stick_length, self.stick_radius).cones)
        return human_error_function(self.model, self.camera, observed, settings.ring_points, rendered_stick,
                                    chamfer_weight=settings.chamfer_weight)

    def reseed(self, pose: np.ndarray, contact: np.ndarray) -> None:
        """Replace the particle set by ``pose`` (D,) and ``contact`` (2,; NaN = none) in every
        particle, with uniform weights (not None: a run resumed from the saved set must resample
        it as the uninterrupted run does); the next frame's diffusion spreads it (a lost body
        re-initialised, :mod:`hoitrack_cli.init.recovery`)."""
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (self.dim,) or not np.isfinite(pose).all():
            raise ValueError(f"pose must be {self.dim} finite values, got shape {pose.shape}")
        contact = np.asarray(contact, dtype=np.float64) if self.settings.object_context else np.full(2, np.nan)
        if contact.shape != (2,):
            raise ValueError(f"contact must be 2 values (lambda, rho), got shape {contact.shape}")
        state = np.concatenate([pose, contact])
        count = self.particles.shape[0]
        self.particles = np.repeat(state[None], count, axis=0)
        self.weights = np.full(count, 1.0 / count)

    def _anneal(self, error_fn, rng: np.random.Generator):
        """One frame of the configured search (``settings.search``)."""
        if self.partitions is None:
            return anneal(self.particles, self.std, error_fn, self.schedule, rng, weights=self.weights,
                          limits=self.limits, propose=self.proposal)
        return anneal_partitioned(self.particles, self.std, error_fn, self.settings.particles, self.partitions, rng,
                                  weights=self.weights, limits=self.limits, propose=self.proposal)

    def state(self) -> dict[str, np.ndarray]:
        """The particle set, to restore a resumed run exactly (:meth:`restore`)."""
        return particle_set_state(self.particles, self.weights)

    def restore(self, state: dict[str, np.ndarray]) -> None:
        self.particles, self.weights = restore_particle_set(state, self.particles.shape)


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
    """Track the body on one view through a sequence (see :class:`HumanFilter` for the parameters).

    ``frames`` are the tracking view's silhouettes, ``stick_matrices`` the object stage's stick
    transforms (4, 4) per frame; ``rng`` is one stream for the whole sequence.
    """
    tracker = HumanFilter(model, camera, initial_pose, initial_contact, motion_std, stick_length, stick_radius,
                          settings)
    results = []
    for index, (observed, stick) in enumerate(zip(frames, stick_matrices)):
        results.append(tracker.step(observed, stick, rng))
        if progress is not None:
            progress(index, results[-1])
    return results


def _first_camera(camera: Camera | Sequence[Camera]) -> Camera:
    """The tracking view (the first, with several): the view whose depth ambiguity flips undo."""
    return camera if isinstance(camera, Camera) else list(camera)[0]


def _human_proposal(model, stick, stick_length, stick_radius, settings: HumanSettings, camera_centre: np.ndarray):
    if not settings.object_context:
        return constrained_proposal(model, None, None, None, object_context=False)
    return constrained_proposal(model, stick, stick_length, stick_radius, p_letgo=settings.p_letgo,
                                threshold_mm=settings.threshold_mm, slide_sigma_mm=settings.slide_sigma_mm,
                                tolerance_mm=settings.tolerance_mm, max_tries=settings.max_tries,
                                project=settings.move_with_object, camera_centre=camera_centre,
                                flip_probability=settings.flip_probability, flip_within_mm=settings.flip_within_mm)


def _human_estimate(particles, weights, dim, result, proposal, error_fn, empty: bool) -> HumanFrame:
    pose = np.average(particles[:, :dim], axis=0, weights=weights)
    prob = contact_probability(particles[:, dim:], weights)
    contact = np.full(2, np.nan)
    for k in range(2):
        held = np.isfinite(particles[:, dim + k])
        if prob[k] > 0.5:
            contact[k] = np.average(particles[held, dim + k], weights=weights[held])
    error = float(error_fn(np.concatenate([pose, contact])[None])[0])
    stats = proposal.stats
    return HumanFrame(pose, contact, prob, float(result.ess[-1]), int(stats.rejections), int(stats.at_bound), error,
                      degenerate=bool(result.degenerate.any()), empty=bool(empty),
                      evaluations=int(result.n_evaluations))
