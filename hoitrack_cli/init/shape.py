"""The subject's shape: stature, limb lengths and radii estimated from the first frames (issue 16).

The tracker's body is body40 with the capture's ``subject`` entry (usually only a stature scale):
a real subject's limbs differ from the defaults by several per cent in length and more in girth,
and a wrong limb length is a joint error no pose can remove (the synthetic subjects, up to 5 % in
length and 12 % in radius from the defaults: 17 mm of mean joint error at their true angles).

What is estimated
-----------------
One factor per **shape group** of segments, left and right together (a body is close to
symmetric, and one side is often hidden): the length of pelvis, torso, head, clavicle, upper arm,
forearm, hand, thigh, shin and foot, and the radii (both ends of the cone alike) of every rendered
one of them; plus the **stature** factor, which scales everything, joint offsets and sites
included (body40's ``scale``). The factors multiply the starting subject's dimensions: the
capture's ``subject`` entry is the starting point, a hint, not a constraint.

How
---
The objective is the tracker's own: Eq. 3's mean ``1 - IoU`` over the views and the fitted frames
(exact span rendering, :func:`hoitrack_cli.tracking.tracker.human_error_function`), plus, with
``floor``, :data:`FLOOR_WEIGHT` per :data:`FLOOR_MM` of the body's lowest point off the floor
(z = 0). It is minimised by alternating, for ``rounds`` rounds:

1. **the poses**, each frame annealed (:func:`hoitrack_cli.tracking.apf.anneal`, :data:`POSE_PARTICLES`
   particles, :data:`POSE_LAYERS` layers) around its current pose at :data:`POSE_STD_FACTOR` of the
   bootstrap's search std, with the current shape; the frames after the first start from the
   frame before;
2. **the factors**, one at a time (coordinate search): :data:`CANDIDATES` values evenly over
   ``+-step`` around the current one, the best kept; the step halves every round from
   :data:`FIRST_STEP`.

Why not a gradient method on a smooth term: the boundary chamfer
(:mod:`hoitrack_cli.tracking.chamfer`) was tried first (a joint Levenberg-Marquardt fit of poses
and factors). Its minimum is not at the true dimensions even on exact masks (its capsule outline
only approximates a cone's, and the pose absorbs the rest: thigh radius 1.05 fitted against a true
1.12), while ``1 - IoU`` at the true pose is lowest within a few per cent of every true radius on
the noisy synthetic captures. ``1 - IoU`` is a step function of the dimensions at the pixel level,
so the search is derivative-free. Every factor also carries a weak Gaussian prior around 1
(:data:`PRIOR_WEIGHT` at one sigma, :data:`LENGTH_SIGMA`, :data:`RADIUS_SIGMA`,
:data:`STATURE_SIGMA`), which keeps a factor the silhouettes cannot see where it was.

The stick, when there is one, is rendered with the body at its given pose (``stick=``), as the
tracker renders it; the run then fits the first frame only, the one whose stick pose it knows, and
keeps its pose (``refit_pose=False``): the annealing knows nothing of Eq. 4-6, and an arm it moves
off the stick starts the tracker with a hand that should hold it and does not (walk_stick, 4 views:
the right hand's contact right on 0 of the frames). Cutting the stick's masks out of the
silhouettes instead was tried: it cuts a band out of the trunk and arms behind a stick held in
front of the belly (grasp, 8 views: the left arm lost, 80 mm).

The result is a ``subject`` mapping of the form ``capture.yaml`` takes (``scale``, ``lengths``,
``radii``), written to the results file's ``/subject`` and used by the run and by ``evaluate``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.camera import Camera
from ..models.body import body_model, lowest_points
from ..models.kinematic import KinematicModel, forward_kinematics
from ..render.spans import ObservedMask
from ..tracking.apf import AnnealingSchedule, anneal
from ..tracking.tracker import FLOOR_MM, human_error_function
from .bootstrap import best_of_set, search_std

LENGTH_SIGMA = 0.08
"""Prior std of a length factor (adults' limb proportions vary by about 5 %)."""
RADIUS_SIGMA = 0.15
"""Prior std of a radius factor (girth varies more than length)."""
STATURE_SIGMA = 0.03
"""Prior std of the stature factor around the capture's hint."""
PRIOR_WEIGHT = 0.002
"""A factor one sigma from 1 adds this to the mean ``1 - IoU``: small against what the shape is worth
(walk's first 3 frames on 8 views at their true pose: 0.223 with the default body, 0.171 with the
true one), large enough to hold a factor no silhouette pixel depends on."""
FACTOR_BOUNDS = {"stature": (0.85, 1.15), "length": (0.75, 1.3), "radius": (0.6, 1.6)}
"""Hard bounds of the factors (far outside any adult body)."""
FLOOR_WEIGHT = 0.002
"""With ``floor``: the lowest point ``FLOOR_MM`` above or below the floor adds this to the error."""
FIRST_STEP = 0.12
"""The first round's search half-width of every factor (the synthetic subjects' radii: +-12 %)."""
CANDIDATES = 7
"""Values tried per factor and round (odd: the current value is among them)."""
POSE_PARTICLES, POSE_LAYERS, POSE_STD_FACTOR = 60, 4, 0.15
"""Each round's pose annealing per frame: particles, layers, and std as a fraction of the
bootstrap's :data:`hoitrack_cli.init.bootstrap.SEARCH_STD`."""


def shape_groups(model: KinematicModel) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The segments estimated together: ``l_x`` and ``r_x`` as one group ``x``, in segment order.

    Returns
    -------
    tuple of (group name, segment indices)
    """
    groups: dict[str, list[int]] = {}
    for j, name in enumerate(model.segment_names):
        key = name[2:] if name[:2] in ("l_", "r_") else name
        groups.setdefault(key, []).append(j)
    return tuple((k, tuple(v)) for k, v in groups.items())


@dataclass(frozen=True)
class ShapeLayout:
    """The shape factors as one vector: ``[stature, length of each group, radius of each rendered group]``.

    Attributes
    ----------
    base : dict
        The starting subject (``scale``, ``lengths``, ``radii``; any subset).
    groups : tuple of (name, segment indices)
    length_groups, radius_groups : tuple of int
        Indices into ``groups`` of the length and radius factors, in vector order.
    segment_names : tuple of J str
    base_lengths : ndarray of shape (J,)
        The starting subject's segment lengths before its scale, mm.
    base_radii : ndarray of shape (J, 2)
        Likewise the radii (NaN for a segment not rendered).
    """

    base: dict
    groups: tuple
    length_groups: tuple[int, ...]
    radius_groups: tuple[int, ...]
    segment_names: tuple[str, ...]
    base_lengths: np.ndarray = field(repr=False)
    base_radii: np.ndarray = field(repr=False)

    @classmethod
    def of(cls, subject: dict | None) -> ShapeLayout:
        base = dict(subject or {})
        unscaled = body_model({k: v for k, v in base.items() if k != "scale"})
        groups = shape_groups(unscaled)
        radii = unscaled.cones[:, 2:4]
        rendered = tuple(g for g, (_, js) in enumerate(groups) if np.isfinite(radii[list(js)]).all())
        return cls(base, groups, tuple(range(len(groups))), rendered, unscaled.segment_names,
                   unscaled.lengths.copy(), radii.copy())

    @property
    def size(self) -> int:
        return 1 + len(self.length_groups) + len(self.radius_groups)

    def names(self) -> tuple[str, ...]:
        """``stature``, ``length.<group>`` ..., ``radius.<group>`` ..."""
        return ("stature", *(f"length.{self.groups[g][0]}" for g in self.length_groups),
                *(f"radius.{self.groups[g][0]}" for g in self.radius_groups))

    def sigmas(self) -> np.ndarray:
        return np.array([STATURE_SIGMA] + [LENGTH_SIGMA] * len(self.length_groups)
                        + [RADIUS_SIGMA] * len(self.radius_groups))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        kinds = ["stature"] + ["length"] * len(self.length_groups) + ["radius"] * len(self.radius_groups)
        return (np.array([FACTOR_BOUNDS[k][0] for k in kinds]), np.array([FACTOR_BOUNDS[k][1] for k in kinds]))

    def subject(self, factors: np.ndarray) -> dict:
        """The subject mapping (``body_model``'s form) of a factor vector (size,), to 0.01 mm."""
        factors = np.asarray(factors, dtype=np.float64)
        n_len = len(self.length_groups)
        lengths, radii = {}, {}
        for f, g in zip(factors[1: 1 + n_len], self.length_groups):
            for j in self.groups[g][1]:
                lengths[self.segment_names[j]] = round(float(self.base_lengths[j] * f), 2)
        for f, g in zip(factors[1 + n_len:], self.radius_groups):
            for j in self.groups[g][1]:
                radii[self.segment_names[j]] = [round(float(r * f), 2) for r in self.base_radii[j]]
        scale = float(self.base.get("scale", 1.0)) * float(factors[0])
        return {"scale": round(scale, 5), "lengths": lengths, "radii": radii}

    def model(self, factors: np.ndarray) -> KinematicModel:
        return body_model(self.subject(factors))


@dataclass(frozen=True)
class ShapeReport:
    """What the shape fit did.

    Attributes
    ----------
    factors : dict of str -> float
        Each factor (:meth:`ShapeLayout.names`) at the end.
    cost_start, cost_end : float
        The objective (mean ``1 - IoU``, floor term and priors) after the first pose annealing
        and at the end.
    frames : tuple of int
        The capture frames fitted.
    views : tuple of str
    evaluations : int
        Poses rendered (each on every view).
    seconds : float
    """

    factors: dict
    cost_start: float
    cost_end: float
    frames: tuple[int, ...]
    views: tuple[str, ...]
    evaluations: int
    seconds: float

    def __str__(self) -> str:
        moved = ", ".join(f"{k} {v:.3f}" for k, v in self.factors.items() if abs(v - 1.0) >= 0.01) or "none by 1 %"
        return (f"shape fit on frames {self.frames[0]}-{self.frames[-1]} of {len(self.views)} view(s): cost "
                f"{self.cost_start:.4g} -> {self.cost_end:.4g}, {self.evaluations} evaluations, {self.seconds:.1f} s; "
                f"factors {moved}")


def estimate_shape(
    subject: dict | None,
    cameras: Sequence[Camera],
    observed: Sequence[Sequence[ObservedMask]],
    pose: np.ndarray,
    rng: np.random.Generator,
    rounds: int = 3,
    *,
    frames: Sequence[int] | None = None,
    floor: bool = True,
    lengths: bool = True,
    stick: tuple[np.ndarray, np.ndarray] | None = None,
    refit_pose: bool = True,
) -> tuple[dict, np.ndarray, ShapeReport]:
    """Fit the shape factors and the poses of F frames to their silhouettes (module notes).

    Parameters
    ----------
    subject : dict or None
        The starting subject (the capture's ``subject`` entry).
    cameras : sequence of C cameras
    observed : sequence of F sequences of C ObservedMask
        Each frame's silhouettes.
    pose : ndarray of shape (D,)
        The first frame's pose (the run's initial pose, for the starting subject).
    rng : numpy.random.Generator
        For the pose annealing.
    rounds : int
        Rounds of pose annealing and factor search (>= 1).
    frames : sequence of F int, optional
        The capture frame numbers, for the report.
    floor : bool
        The subject touches the floor (z = 0) in every fitted frame (:data:`FLOOR_WEIGHT`).
        Without it the legs grow into the floor shadow real silhouettes carry under the feet.
    lengths : bool
        Fit the stature and the lengths too; False: the radii only (the lengths and stature stay
        the starting subject's).
    stick : (matrix (4, 4), cones (1, 4)), optional
        A stick rendered with the body in every fitted frame (give one frame with an object).
    refit_pose : bool
        Anneal the poses between the factor searches (with one frame and ``False`` the pose stays
        ``pose``: a hand holding the stick stays where the start put it).

    Returns
    -------
    subject : dict
        ``scale``, ``lengths``, ``radii`` (for :func:`hoitrack_cli.models.body.body_model`).
    poses : ndarray of shape (F, D)
        Each frame's pose fitted with that subject.
    report : ShapeReport
    """
    started = time.perf_counter()
    if isinstance(rounds, bool) or int(rounds) < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds!r}")
    cameras = list(cameras)
    observed = [list(v) for v in observed]
    if not observed or any(len(v) != len(cameras) for v in observed):
        raise ValueError(f"observed: expected frames of {len(cameras)} masks (one per camera)")
    layout = ShapeLayout.of(subject)
    objective = _Objective(layout, cameras, observed, floor, stick)
    factors = np.ones(layout.size)
    free = range(layout.size) if lengths else range(1 + len(layout.length_groups), layout.size)
    low, high = layout.bounds()
    model = layout.model(factors)
    poses = np.repeat(np.clip(np.asarray(pose, dtype=np.float64), model.limits[:, 0], model.limits[:, 1])[None],
                      len(observed), axis=0)
    cost_start = None
    evaluations = 0
    if not refit_pose and len(observed) > 1:
        raise ValueError("refit_pose=False fits one frame (the later frames' poses come from annealing)")
    for k in range(int(rounds)):
        if refit_pose:
            poses, n = objective.anneal_poses(model, poses, rng, chain=k == 0)
            evaluations += n
        cost = objective.total(factors, poses)
        cost_start = cost if cost_start is None else cost_start
        step = FIRST_STEP / 2 ** k
        for i in free:
            trial = factors.copy()
            values = np.clip(factors[i] + np.linspace(-step, step, CANDIDATES), low[i], high[i])
            costs = []
            for value in values:
                trial[i] = value
                costs.append(objective.total(trial, poses))
            evaluations += len(values)
            best = int(np.argmin(costs))
            if costs[best] < cost:
                factors[i], cost = values[best], costs[best]
        model = layout.model(factors)
    if refit_pose:
        poses, n = objective.anneal_poses(model, poses, rng, chain=False)
        evaluations += n
    report = ShapeReport(
        factors=dict(zip(layout.names(), (round(float(f), 4) for f in factors))),
        cost_start=float(cost_start), cost_end=float(objective.total(factors, poses)),
        frames=tuple(frames) if frames is not None else tuple(range(len(observed))),
        views=tuple(c.name for c in cameras), evaluations=evaluations, seconds=time.perf_counter() - started,
    )
    return layout.subject(factors), poses, report


class _Objective:
    """Mean ``1 - IoU`` over views and frames, the floor term and the factor priors."""

    def __init__(self, layout: ShapeLayout, cameras, observed, floor: bool, stick) -> None:
        self.layout, self.cameras, self.observed, self.floor, self.stick = layout, cameras, observed, floor, stick
        self.prior_scale = PRIOR_WEIGHT / layout.sigmas() ** 2

    def frame_errors(self, model: KinematicModel, frame: int) -> Callable[[np.ndarray], np.ndarray]:
        """Particles (P, D) -> their error in one frame (P,): ``1 - IoU`` plus the floor term."""
        silhouette = human_error_function(model, self.cameras, self.observed[frame], stick=self.stick)
        if not self.floor:
            return silhouette
        cones = model.cones[model.rendered]

        def errors(particles: np.ndarray) -> np.ndarray:
            transforms = forward_kinematics(model, particles[:, : model.n_params])[:, model.rendered]
            return silhouette(particles) + FLOOR_WEIGHT * np.abs(lowest_points(transforms, cones)) / FLOOR_MM

        return errors

    def total(self, factors: np.ndarray, poses: np.ndarray) -> float:
        model = self.layout.model(factors)
        data = np.mean([self.frame_errors(model, f)(poses[f][None])[0] for f in range(len(poses))])
        return float(data + np.sum(self.prior_scale * (factors - 1.0) ** 2))

    def anneal_poses(self, model: KinematicModel, poses: np.ndarray, rng: np.random.Generator,
                     chain: bool) -> tuple[np.ndarray, int]:
        """Each frame's pose annealed with ``model``; ``chain``: a frame starts from the one before
        (the first round, when only the first frame's pose is known). Returns (F, D) and the
        evaluations made."""
        std = search_std(model) * POSE_STD_FACTOR
        out, evaluations = poses.copy(), 0
        for f in range(len(poses)):
            start = out[f - 1] if chain and f > 0 else out[f]
            error_fn = self.frame_errors(model, f)
            result = anneal(np.repeat(start[None], POSE_PARTICLES, axis=0), std, error_fn,
                            AnnealingSchedule(layers=POSE_LAYERS), rng, limits=model.limits)
            candidate, candidate_error = best_of_set(result, error_fn, model.limits)
            evaluations += result.n_evaluations + 2
            if candidate_error <= error_fn(start[None])[0]:  # never worse than where it started
                out[f] = candidate
            else:
                out[f] = start
        return out, evaluations


__all__ = ["ShapeLayout", "ShapeReport", "estimate_shape", "shape_groups"]
