"""Partitioned (hierarchical) annealing: the trunk first, then each limb on its own.

The plain APF of :mod:`hoitrack_cli.tracking.apf` diffuses all D parameters at every layer and
weights the whole pose at once. With 100 particles in 40 dimensions a layer's survivors are the
particles whose *sum* over limbs is best, so a good arm on a particle with a bad leg is thrown
away: the set cannot hold the pose (Deutscher & Reid, IJCV 2005, needed soft partitioning;
Bandouch & Beetz 2009 partitioned annealing for people in kitchens). Here one frame is:

1. **The temporal layer** (index 0): the proposal with the full temporal std, exactly the
   paper's layer 0 (Eq. 2 over the whole body; with a ``propose`` hook also Eq. 4's contact
   transitions, Eq. 5's ``K`` and the depth flips, which the hook applies at layer 0 only), then
   weight (Eq. 3, Deutscher-Reid beta) and resample.
2. **The partitions**, in order (for body40: trunk = root, torso, head; then left arm, right
   arm, left leg, right leg): each runs its own annealing layers where only its parameters are
   diffused. The others are held at the current particles' values (not at a best estimate), so
   resampling keeps several trunk hypotheses alive while the arms are searched. Every layer is
   weighted by the same error function (all of the body rendered); the hook, called with a layer
   index >= 1, carries the contact columns and rejects draws that break Eq. 6 or interpenetrate
   the stick, as at the paper's layers >= 1.

Choices
-------
- **Search radius.** A partition's first layer diffuses with the std the plain APF would give
  layer 1: the temporal std times ``sqrt(alpha_0)``, ``alpha_0`` the temporal layer's survival
  rate, restricted to the partition's parameters (the temporal layer already spread them with
  the full std; starting again at the full std would add that noise twice). Within a partition
  the std then shrinks by ``sqrt(alpha)`` per layer, the Deutscher-Reid rule of the APF.
- **Particle budgets.** Each partition has its own particle count; a set is resampled
  (systematic, to the next layer's count) between layers. The frame's output is the last layer's
  weighted set, of the last partition's size; the next frame resamples it to the temporal
  layer's size. The evaluations per frame are the sum of count x layers
  (:func:`evaluations_per_frame`), to compare with the paper's 100 x 10.
- **Why the temporal layer is kept whole.** The contact hook (:mod:`hoitrack_cli.tracking.contact`)
  applies Eq. 4, ``K`` and the flips at its layer 0 and picks the arm DOFs that ``K`` may move
  by their std; diffusing only the trunk at layer 0 would switch ``K`` off and drag the trunk
  with a moving stick. One whole-body layer keeps the hook's semantics unchanged.

Pure numpy; no file I/O; every random draw comes from the ``rng`` passed in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .apf import (
    DEFAULT_BETA_MAX,
    AnnealResult,
    ErrorFunction,
    Proposal,
    _check_limits,
    _check_particles,
    _check_std,
    _check_weights,
    _evaluate,
    _inverse_cdf,
    _LayerRecord,
    _log_weights,
    _propose,
    beta_for_survival,
    layer_error_functions,
    normalise_log_weights,
)
from .likelihood import pyramid_schedule

# Which body40 parameters each partition searches, by name (side prefix l_ / r_ for the limbs).
_ARM = ("clavicle_elev", "clavicle_protract", "shoulder_flex", "shoulder_abd", "shoulder_twist", "elbow_flex",
        "forearm_twist", "wrist_flex")
_LEG = ("hip_flex", "hip_abd", "hip_twist", "knee_flex", "ankle_flex", "ankle_adduct")
BODY40_PARTITIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("trunk", ("root_x", "root_y", "root_z", "root_yaw", "root_pitch", "root_roll", "torso_flex", "torso_lateral",
               "torso_twist", "head_flex", "head_lateral", "head_twist")),
    ("l_arm", tuple(f"l_{n}" for n in _ARM)),
    ("r_arm", tuple(f"r_{n}" for n in _ARM)),
    ("l_leg", tuple(f"l_{n}" for n in _LEG)),
    ("r_leg", tuple(f"r_{n}" for n in _LEG)),
)
"""The search order and parameters of body40's partitions: trunk first, then each limb."""


@dataclass(frozen=True)
class Partition:
    """One partition of the state: its parameters and its particle budget.

    Attributes
    ----------
    name : str
    dofs : tuple of int
        Column indices into the particles (P, D) diffused by this partition's layers.
    particles : int
        Particles of each of its layers, >= 1.
    layers : int
        Its annealing layers, >= 1.
    """

    name: str
    dofs: tuple[int, ...]
    particles: int
    layers: int

    def __post_init__(self) -> None:
        for key in ("particles", "layers"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"partition {self.name}: {key} must be an integer >= 1, got {value!r}")
        if not self.dofs:
            raise ValueError(f"partition {self.name}: no parameters")


def body_partitions(param_names: Sequence[str], budgets: dict[str, tuple[int, int]]) -> tuple[Partition, ...]:
    """body40's partitions (:data:`BODY40_PARTITIONS`) as column indices, with their budgets.

    Parameters
    ----------
    param_names : sequence of str
        The model's parameter names (``KinematicModel.param_names``), in column order.
    budgets : dict
        ``name -> (particles, layers)`` for each of ``trunk, l_arm, r_arm, l_leg, r_leg``.

    Raises
    ------
    ValueError
        When the partitions do not cover the parameters exactly once (another model), or a
        budget is missing.
    """
    names = list(param_names)
    covered = [n for _, dofs in BODY40_PARTITIONS for n in dofs]
    if sorted(covered) != sorted(names):
        raise ValueError("partitioned search needs the body40 parameters (trunk, arms, legs); "
                         f"this model has {len(names)} others")
    partitions = []
    for name, dofs in BODY40_PARTITIONS:
        if name not in budgets:
            raise ValueError(f"no particle budget for partition {name}")
        particles, layers = budgets[name]
        partitions.append(Partition(name, tuple(names.index(d) for d in dofs), particles, layers))
    return tuple(partitions)


def evaluations_per_frame(temporal_particles: int, partitions: Sequence[Partition]) -> int:
    """Error-function evaluations of one partitioned frame: the temporal layer plus each
    partition's particles x layers (the paper's plain APF: particles x layers, 100 x 10)."""
    return int(temporal_particles + sum(p.particles * p.layers for p in partitions))


def resample_to(weights: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling of P weighted particles to ``count`` indices.

    ``count`` positions ``(u + i) / count`` with one uniform ``u``: each particle is drawn
    ``floor(count w_i)`` or ``ceil(count w_i)`` times (:func:`apf.systematic_resample` when
    ``count == P``, with the same round-off guards).

    Parameters
    ----------
    weights : ndarray of shape (P,)
        Non-negative, not all zero; normalised here.
    count : int
        >= 1.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of int, shape (count,)
    """
    weights = _check_weights(weights)
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count!r}")
    return _inverse_cdf(weights, (rng.random() + np.arange(count)) / count)


def anneal_partitioned(
    particles: np.ndarray,
    std: np.ndarray,
    error_fn: ErrorFunction,
    temporal_particles: int,
    partitions: Sequence[Partition],
    rng: np.random.Generator,
    *,
    weights: np.ndarray | None = None,
    limits: np.ndarray | None = None,
    propose: Proposal | None = None,
    survival_rate: float = 0.5,
    beta_max: float = DEFAULT_BETA_MAX,
) -> AnnealResult:
    """Anneal one frame: a whole-body temporal layer, then each partition's layers (module notes).

    Parameters
    ----------
    particles : ndarray of shape (N, D)
        The previous frame's set (any size N). Not modified.
    std : ndarray of shape (D,)
        The temporal std (Eq. 2); 0 = frozen, as in :func:`apf.anneal`.
    error_fn : callable, or sequence of callables
        ``(P, D) -> (P,)``, the whole body rendered; one for every layer, or one per layer in
        processing order (``1 + sum`` of the partitions' layers; see
        :func:`partitioned_pyramid_schedule`).
    temporal_particles : int
        Particles of the temporal layer.
    partitions : sequence of Partition
        In search order. Columns in no partition are moved by the temporal layer only.
    rng : numpy.random.Generator
    weights : ndarray of shape (N,), optional
        The previous result's weights: the set is resampled with them to ``temporal_particles``
        first. None: ``particles`` are taken as unweighted (resampled uniformly if N differs).
    limits, propose
        As in :func:`apf.anneal`; the hook is called with layer 0 for the temporal layer and with
        the running layer index (>= 1) for the partitions' layers.
    survival_rate, beta_max : float
        The Deutscher-Reid rule of every layer (:func:`apf.beta_for_survival`).

    Returns
    -------
    AnnealResult
        Layer records in processing order (1 + sum of the partitions' layers rows); the
        particles and weights are the last layer's (the last partition's count).
    """
    particles = _check_particles(particles).copy()
    dim = particles.shape[1]
    std = _check_std(std, dim)
    limits = None if limits is None else _check_limits(limits, dim)
    if not 0.0 < survival_rate <= 1.0:
        raise ValueError(f"survival_rate must be in (0, 1], got {survival_rate!r}")
    plan = _layer_plan(dim, temporal_particles, partitions)
    start = np.full(particles.shape[0], 1.0) if weights is None else weights
    if weights is not None and np.shape(weights) != (particles.shape[0],):
        raise ValueError(f"Invalid weights shape {np.shape(weights)}: expected ({particles.shape[0]},).")
    if weights is not None or particles.shape[0] != temporal_particles:
        particles = particles[resample_to(start, temporal_particles, rng)]

    error_fns = layer_error_functions(error_fn, len(plan))
    record = _LayerRecord(len(plan), dim)
    partition_std = std
    for a, (mask, count, first) in enumerate(plan):
        if first:  # a partition's first layer: layer 1's radius of the plain APF, its DOFs only
            layer_std = partition_std * mask
        record.std[a] = layer_std
        particles = _propose(particles, layer_std, rng, a, limits, propose)
        errors = _evaluate(error_fns[a], particles)
        beta = beta_for_survival(errors, survival_rate, beta_max)
        weights = normalise_log_weights(_log_weights(errors, beta))
        record.store(a, beta, weights, errors)
        if a == len(plan) - 1:
            break
        particles = particles[resample_to(weights, plan[a + 1][1], rng)]
        factor = math.sqrt(record.survival[a])
        if a == 0:
            partition_std = std * factor
        layer_std = layer_std * factor
    return record.result(particles, weights, errors)


def partitioned_pyramid_schedule(partitions: Sequence[Partition], level: int, fine_layers: int = 1) -> tuple[int, ...]:
    """Mask pyramid level of each layer of :func:`anneal_partitioned`, in processing order.

    The temporal layer at ``level``; within each partition, its last ``fine_layers`` layers at
    full resolution (0) and the ones before at ``level`` (:func:`likelihood.pyramid_schedule`
    per partition), so every partition ends on the full-resolution masks. ``level = 0``: all 0.

    Raises
    ------
    ValueError
        ``fine_layers`` larger than a partition's layers (naming it).
    """
    schedule = [int(level)]
    for partition in partitions:
        if fine_layers > partition.layers:
            raise ValueError(f"pyramid fine_layers {fine_layers} exceeds partition {partition.name}'s "
                             f"{partition.layers} layers")
        schedule += pyramid_schedule(partition.layers, level, fine_layers)
    return tuple(schedule)


def _layer_plan(dim: int, temporal_particles: int, partitions: Sequence[Partition]) -> list[tuple]:
    """``(std mask (D,), particles, first layer of a partition)`` per layer, in processing order."""
    if isinstance(temporal_particles, bool) or not isinstance(temporal_particles, (int, np.integer)) \
            or temporal_particles < 1:
        raise ValueError(f"temporal_particles must be an integer >= 1, got {temporal_particles!r}")
    plan = [(np.ones(dim), int(temporal_particles), True)]
    for partition in partitions:
        if min(partition.dofs) < 0 or max(partition.dofs) >= dim:
            raise ValueError(f"partition {partition.name}: a column index is outside 0..{dim - 1}")
        mask = np.zeros(dim)
        mask[list(partition.dofs)] = 1.0
        plan += [(mask, partition.particles, layer == 0) for layer in range(partition.layers)]
    return plan
