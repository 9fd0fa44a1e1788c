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
from ..models.body import lowest_points
from ..models.kinematic import forward_kinematics
from ..models.stick import STICK_ROLL_INDEX, stick_model, stick_pose_to_matrix
from ..render.pyramid import MaskPyramid, full_resolution
from ..render.spans import DEFAULT_RING_POINTS, ObservedMask
from .apf import AnnealingSchedule, anneal, particle_set_state, restore_particle_set
from .chamfer import ChamferView, chamfer_terms, chamfer_views
from .contact import (
    DEFAULT_MAX_TRIES,
    FLIP_PROBABILITY,
    FLIP_WITHIN_MM,
    PENETRATION_TOLERANCE_MM,
    constrained_proposal,
    contact_errors,
    contact_probability,
)
from .likelihood import pyramid_schedule, silhouette_errors
from .motion import (
    DEFAULT_PREDICT_DAMPING,
    PREDICTIONS,
    angular_mask,
    predicted_columns,
    shift_particles,
    velocity_shift,
)
from .partition import (
    anneal_partitioned,
    body_partitions,
    evaluations_per_frame,
    partitioned_pyramid_schedule,
)
from .refine import refine_body_pose

# Per-frame motion std of the stick at 30 fps (Eq. 2 with a diagonal C): centre 25 mm, azimuth
# and tilt 0.08 rad; roll, unobservable in a silhouette, gets none. Chosen to cover a stick
# swung in a walking hand (up to ~40 mm and ~0.1 rad a frame in the sample captures); the
# annealing layers then shrink it.
STICK_MOTION_STD_30FPS = np.array([25.0, 25.0, 25.0, 0.08, 0.08, 0.0])


@dataclass(frozen=True)
class ObjectSettings:
    """The object filter: the paper's 500 particles and 10 layers on all views.

    ``pyramid_level`` (0 = off, the paper's filter bit for bit) and ``pyramid_fine_layers``
    (>= 1): coarse to fine, the annealing layers before the last ``pyramid_fine_layers`` are
    weighted on the masks and cameras reduced ``2^pyramid_level`` times
    (:mod:`hoitrack_cli.render.pyramid`; the observed masks must then be :class:`MaskPyramid`
    holding that level); the last ones and the estimate's error at full resolution.
    """

    particles: int = 500
    layers: int = 10
    motion_std: np.ndarray = field(default_factory=lambda: STICK_MOTION_STD_30FPS.copy())
    ring_points: int = DEFAULT_RING_POINTS
    pyramid_level: int = 0
    pyramid_fine_layers: int = 1

    def __post_init__(self) -> None:
        _check_pyramid(self.pyramid_level, self.pyramid_fine_layers, self.layers)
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


def object_error_function(cameras: Sequence[Camera], observed: Sequence[ObservedMask | MaskPyramid], length: float,
                          radius: float, ring_points: int = DEFAULT_RING_POINTS,
                          level: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """Mean over views of ``1 - IoU`` for stick poses (P, 6) -> (P,), on mask pyramid ``level``
    (0: full resolution; k > 0 needs every observation to be a :class:`MaskPyramid`)."""
    cones = stick_model(length, radius).cones

    def errors(poses: np.ndarray) -> np.ndarray:
        transforms = stick_pose_to_matrix(poses)[:, None]
        return silhouette_errors(cameras, observed, transforms, cones, ring_points, level=level).mean(axis=1)

    return errors


def _check_pyramid(level, fine_layers, layers: int) -> None:
    """``pyramid_level`` and ``pyramid_fine_layers`` of a filter of ``layers`` layers."""
    for name, value in (("pyramid_level", level), ("pyramid_fine_layers", fine_layers)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"{name}: must be an integer >= 0, got {value!r}")
    if not 1 <= fine_layers <= layers:
        raise ValueError(f"pyramid_fine_layers: must be in 1..layers ({layers}), got {fine_layers!r}")
    pyramid_schedule(layers, level, fine_layers)


def layer_error_functions(make: Callable[[int], Callable], full: Callable, schedule: Sequence[int]):
    """The error function of each annealing layer: ``make(level)`` once per level of
    ``schedule``, ``full`` for level 0. All levels 0: ``full`` itself (one function for every
    layer, the unchanged filter)."""
    if not any(schedule):
        return full
    by_level = {level: full if level == 0 else make(level) for level in set(schedule)}
    return [by_level[level] for level in schedule]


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
        """Anneal one frame against the C object masks ``observed`` (:class:`MaskPyramid` with a
        ``pyramid_level``)."""
        settings = self.settings

        def at_level(level: int):
            return object_error_function(self.cameras, observed, self.length, self.radius, settings.ring_points, level)

        error_fn = at_level(0)
        schedule = pyramid_schedule(settings.layers, settings.pyramid_level, settings.pyramid_fine_layers)
        result = anneal(self.particles, settings.motion_std, layer_error_functions(at_level, error_fn, schedule),
                        self.schedule, rng, weights=self.weights)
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
FLOOR_MM = 10.0
"""The unit of ``floor_weight``: a body this far below the floor costs ``floor_weight``."""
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

    ``pyramid_level`` (0 = off, bit for bit) and ``pyramid_fine_layers`` (>= 1): coarse to fine
    as in :class:`ObjectSettings`; the ``1 - IoU`` of the layers before the last
    ``pyramid_fine_layers`` on the mask pyramid's level (the chamfer term stays at full
    resolution), the estimate's error at full resolution. ``search: partitioned``: the temporal
    layer coarse and each partition's last ``pyramid_fine_layers`` layers at full resolution
    (:func:`hoitrack_cli.tracking.partition.partitioned_pyramid_schedule`).

    ``predict``: ``"none"`` is Eq. 2 as the paper has it, a zero-order random walk around each
    particle's last value, bit for bit. ``"velocity"``: before a frame's temporal layer every
    particle's body moves by ``predict_damping x (estimate_{t-1} - estimate_{t-2})``, the
    filter's own last two reported estimates (:func:`hoitrack_cli.tracking.motion.velocity_shift`;
    root angles wrap-aware), reflected into the limits as the diffusion is; lambda, rho are not
    moved. Before two estimates exist, and on the first frame after :meth:`HumanFilter.reseed`,
    there is no shift. The shift comes before the temporal layer's proposal, so Eq. 4's
    transitions, Eq. 5's ``K`` (the held arms moved onto this frame's stick) and the rejection
    sampling of Eq. 5-6 apply to the shifted set as to an unshifted one.
    ``"root_velocity"``: the same for the root's six parameters only (the joints' steps carry
    more of the estimates' noise than motion: :func:`hoitrack_cli.tracking.motion.predicted_columns`).
    ``predict_damping`` in [0, 1] (default :data:`~hoitrack_cli.tracking.motion.DEFAULT_PREDICT_DAMPING`).
    ``predict_widen`` (>= 0, default 0 = off): the adaptive variant, the frame's temporal std of
    each predicted parameter becomes ``sqrt(std^2 + (predict_widen x |step|)^2)``, ``step`` the
    undamped last step: a fast motion, whose speed may change by more than Eq. 2's std, is
    searched more widely; a still one keeps Eq. 2's std.

    ``floor_weight`` (>= 0, default 0 = off, bit for bit): every millimetre the body's lowest
    point lies below the floor (z = 0) adds ``floor_weight / FLOOR_MM`` to a particle's error
    (:func:`human_error_function`): no body goes through the floor, but a silhouette's shadow
    under the feet draws the legs into it.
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
    pyramid_level: int = 0
    pyramid_fine_layers: int = 1
    predict: str = "none"
    predict_damping: float = DEFAULT_PREDICT_DAMPING
    predict_widen: float = 0.0
    floor_weight: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.floor_weight) and self.floor_weight >= 0):
            raise ValueError(f"floor_weight: must be finite and >= 0, got {self.floor_weight!r}")
        if self.predict not in PREDICTIONS:
            raise ValueError(f"predict: expected one of {list(PREDICTIONS)}, got {self.predict!r}")
        if not 0.0 <= self.predict_damping <= 1.0:
            raise ValueError(f"predict_damping: must be in [0, 1], got {self.predict_damping!r}")
        if not (np.isfinite(self.predict_widen) and self.predict_widen >= 0):
            raise ValueError(f"predict_widen: must be finite and >= 0, got {self.predict_widen!r}")
        if self.search not in HUMAN_SEARCHES:
            raise ValueError(f"search: expected one of {list(HUMAN_SEARCHES)}, got {self.search!r}")
        if not (np.isfinite(self.chamfer_weight) and self.chamfer_weight >= 0):
            raise ValueError(f"chamfer_weight: must be finite and >= 0, got {self.chamfer_weight!r}")
        if isinstance(self.refine_steps, bool) or int(self.refine_steps) != self.refine_steps or self.refine_steps < 0:
            raise ValueError(f"refine_steps: must be an integer >= 0, got {self.refine_steps!r}")
        _check_pyramid(self.pyramid_level, self.pyramid_fine_layers,
                       self.layers if self.search == "paper" else min(p[2] for p in self.partitions))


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
                         chamfer_weight: float = 0.0, level: int = 0,
                         floor_weight: float = 0.0,
                         chamfer: Sequence[ChamferView] | None = None) -> Callable[[np.ndarray], np.ndarray]:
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
    level : int
        Mask pyramid level of the ``1 - IoU`` (0: full resolution; k > 0 needs :class:`MaskPyramid`
        observations); the chamfer term is at full resolution.
    floor_weight : float
        > 0 adds ``floor_weight`` per :data:`FLOOR_MM` the body's lowest point lies below the
        floor (z = 0), after the mean over views.
    chamfer : sequence of C ChamferView, optional
        The views' chamfer maps (:func:`~hoitrack_cli.tracking.chamfer.chamfer_views` of the
        full-resolution ``observed``) when the caller made them already; else made here when
        ``chamfer_weight > 0``.
    """
    cameras = [camera] if isinstance(camera, Camera) else list(camera)
    masks = _as_list(observed)
    rendered = model.rendered
    cones = model.cones[rendered]
    n_body = len(rendered)  # the body's parts; the stick (after them) may touch the floor
    if stick is not None:
        cones = np.concatenate([cones, stick[1]])

    def errors(particles: np.ndarray) -> np.ndarray:
        transforms = forward_kinematics(model, particles[:, : model.n_params])[:, rendered]
        if stick is not None:
            stick_part = np.broadcast_to(stick[0], (transforms.shape[0], 1, 4, 4))
            transforms = np.concatenate([transforms, stick_part], axis=1)
        transforms = np.ascontiguousarray(transforms)
        per_view = silhouette_errors(cameras, masks, transforms, cones, ring_points, level=level)
        if chamfer_weight > 0:
            per_view = per_view + chamfer_weight * chamfer_terms(cameras, views, transforms, cones)
        error = per_view.mean(axis=1)
        if floor_weight > 0:
            below = np.maximum(0.0, -lowest_points(transforms[:, :n_body], cones[:n_body]))
            error = error + floor_weight * below / FLOOR_MM
        return error

    views = None
    if chamfer_weight > 0:
        views = chamfer_views(_full_resolution(masks)) if chamfer is None else list(chamfer)
    return errors


def _as_list(observed) -> list:
    """One observation (ObservedMask or MaskPyramid) or a sequence of them, as a list."""
    return [observed] if isinstance(observed, (ObservedMask, MaskPyramid)) else list(observed)


def _full_resolution(masks: Sequence[ObservedMask | MaskPyramid]) -> list[ObservedMask]:
    """Level 0 of each observation."""
    return [full_resolution(m) for m in masks]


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
        # The last two reported estimates (rows t-2, t-1; NaN = none yet) for settings.predict.
        self.history = np.full((2, self.dim), np.nan)
        self.periodic = angular_mask(model.param_names) & ~np.isfinite(model.limits).any(axis=1)
        self.predicted = predicted_columns(settings.predict, model.param_names)

    @property
    def evaluations_per_frame(self) -> int:
        """Error-function evaluations per frame (the paper's search: particles x layers)."""
        if self.partitions is None:
            return self.settings.particles * self.settings.layers
        return evaluations_per_frame(self.settings.particles, self.partitions)

    @property
    def uses_chamfer(self) -> bool:
        """Whether :meth:`step` needs the tracking views' chamfer maps (the chamfer term or the
        refinement); a caller may then make them beforehand (``step(chamfer=...)``)."""
        return self.settings.chamfer_weight > 0 or self.settings.refine_steps > 0

    def step(self, observed: ObservedMask | Sequence[ObservedMask], stick_matrix: np.ndarray | None,
             rng: np.random.Generator, chamfer: Sequence[ChamferView] | None = None) -> HumanFrame:
        """Anneal one frame against the tracking view's silhouette (one per camera), with this
        frame's stick transform (4, 4) as context (ignored without object context).

        ``chamfer``: :func:`~hoitrack_cli.tracking.chamfer.chamfer_views` of the full-resolution
        ``observed``, when the caller made them already (the pipeline makes them with the frame's
        other inputs, on its worker thread); None: made here when :attr:`uses_chamfer`."""
        settings = self.settings
        stick = stick_matrix if settings.object_context else None
        if self.proposal is None:  # built on the first frame, which supplies the first stick pose
            self.proposal = _human_proposal(self.model, stick, self.stick_length, self.stick_radius, settings,
                                            _first_camera(self.camera).center)
        self.proposal.start_frame(stick)
        masks = _full_resolution(_as_list(observed))
        if chamfer is None and self.uses_chamfer:
            chamfer = chamfer_views(masks)  # once a frame, for every layer's error and the refinement
        error_fn = self.error_function(observed, stick_matrix, chamfer=chamfer)
        std = self._predict()
        result = self._anneal(self._layer_error_functions(observed, stick_matrix, error_fn, chamfer), rng, std)
        self.particles, self.weights = result.particles, result.weights
        frame = _human_estimate(self.particles, self.weights, self.dim, result, self.proposal, error_fn,
                                empty=all(m.area == 0 for m in masks))
        if settings.refine_steps > 0 and not frame.empty:
            frame = self._refine(frame, chamfer, stick, error_fn)
        self.history = np.stack([self.history[1], frame.pose])
        return frame

    def _predict(self) -> np.ndarray:
        """``settings.predict``: shift the particle set by the damped last step of the estimates
        (:class:`HumanSettings`); nothing before two estimates exist. Returns the frame's temporal
        std (D + 2,): Eq. 2's, widened by ``predict_widen x |step|`` in quadrature on the
        predicted columns."""
        settings = self.settings
        if settings.predict == "none" or not np.isfinite(self.history).all():
            return self.std
        step = velocity_shift(self.history[0], self.history[1], 1.0, self.periodic)
        step[~self.predicted] = 0.0
        self.particles = shift_particles(self.particles, settings.predict_damping * step, self.limits[: self.dim])
        if settings.predict_widen == 0:
            return self.std
        return np.concatenate([np.hypot(self.std[: self.dim], settings.predict_widen * np.abs(step)),
                               self.std[self.dim:]])

    def _refine(self, frame: HumanFrame, chamfer: Sequence[ChamferView], stick: np.ndarray | None,
                error_fn) -> HumanFrame:
        """``settings.refine_steps`` Levenberg-Marquardt steps on the chamfer from the annealed
        estimate (:mod:`hoitrack_cli.tracking.refine`). Kept only when it does not raise this filter's
        own error and every held hand still meets Eq. 6 (E < T_E); then every particle moves by the
        same offset (clipped into the limits), so the set's mean follows and the next frame predicts
        from the refined pose instead of redoing the same correction. ``refined_frames`` counts them."""
        settings = self.settings
        cameras = [self.camera] if isinstance(self.camera, Camera) else list(self.camera)
        rendered_stick = self._rendered_stick(stick)
        refined = refine_body_pose(self.model, cameras, chamfer, frame.pose, settings.refine_steps,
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

    def _rendered_stick(self, stick: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
        """(matrix (4, 4), cones (1, 4)) of the stick drawn with every particle's body when
        ``render_object`` is on (Section 4.1's joint rendering), else None; ``stick`` is None
        without object context."""
        if stick is None or not self.settings.render_object:
            return None
        return np.asarray(stick, dtype=np.float64), stick_model(self.stick_length, self.stick_radius).cones

    def error_function(self, observed: ObservedMask | Sequence[ObservedMask],
                       stick_matrix: np.ndarray | None, level: int = 0,
                       chamfer: Sequence[ChamferView] | None = None) -> Callable[[np.ndarray], np.ndarray]:
        """The error this filter weights by on a frame's tracking-view silhouettes, with the stick
        (4, 4) rendered with the body when it does so: particles (P, D [+ 2]) -> (P,); on mask
        pyramid ``level`` (0: full resolution, the estimate's error); ``chamfer``: the views'
        chamfer maps if made already (:meth:`step`)."""
        settings = self.settings
        stick = stick_matrix if settings.object_context else None
        rendered_stick = self._rendered_stick(stick)
        return human_error_function(self.model, self.camera, observed, settings.ring_points, rendered_stick,
                                    chamfer_weight=settings.chamfer_weight, level=level,
                                    floor_weight=settings.floor_weight, chamfer=chamfer)

    def _layer_error_functions(self, observed, stick_matrix: np.ndarray | None, full: Callable, chamfer=None):
        """Each annealing layer's error function (``settings.pyramid_level``; ``full`` when 0)."""
        settings = self.settings
        if self.partitions is None:
            schedule = pyramid_schedule(settings.layers, settings.pyramid_level, settings.pyramid_fine_layers)
        else:
            schedule = partitioned_pyramid_schedule(self.partitions, settings.pyramid_level,
                                                    settings.pyramid_fine_layers)
        return layer_error_functions(lambda level: self.error_function(observed, stick_matrix, level, chamfer), full,
                                     schedule)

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
        self.history = np.stack([np.full(self.dim, np.nan), pose])  # the lost estimates' step is no velocity

    def _anneal(self, error_fn, rng: np.random.Generator, std: np.ndarray | None = None):
        """One frame of the configured search (``settings.search``), with the temporal ``std``
        (D + 2,; default Eq. 2's)."""
        std = self.std if std is None else std
        if self.partitions is None:
            return anneal(self.particles, std, error_fn, self.schedule, rng, weights=self.weights,
                          limits=self.limits, propose=self.proposal)
        return anneal_partitioned(self.particles, std, error_fn, self.settings.particles, self.partitions, rng,
                                  weights=self.weights, limits=self.limits, propose=self.proposal)

    @property
    def state_keys(self) -> tuple[str, ...]:
        """The names :meth:`state` returns (and :meth:`restore` needs)."""
        return ("particles", "weights") + (("history",) if self.settings.predict != "none" else ())

    def state(self) -> dict[str, np.ndarray]:
        """The particle set, to restore a resumed run exactly (:meth:`restore`); with
        ``settings.predict`` also the last two estimates (``history``, (2, D), NaN = none yet)."""
        state = particle_set_state(self.particles, self.weights)
        if self.settings.predict != "none":
            state["history"] = self.history.copy()
        return state

    def restore(self, state: dict[str, np.ndarray]) -> None:
        self.particles, self.weights = restore_particle_set(state, self.particles.shape)
        if self.settings.predict != "none":
            history = np.array(state["history"], dtype=np.float64)
            if history.shape != (2, self.dim):
                raise ValueError(f"a saved estimate history of shape {history.shape} does not fit this filter "
                                 f"(2, {self.dim})")
            self.history = history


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
