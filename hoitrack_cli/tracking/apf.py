"""Generic annealed particle filter (APF): Eq. 2 diffusion, Eq. 3 weights, annealing, resampling.

The engine of both trackers of Kjellstrom, Kragic & Black (CVPR 2010, Section 3) and of the hand
model: it knows nothing about bodies, sticks or cameras. A model enters through three things only:
the particles, an array of shape (P, D); the per-parameter diffusion std, shape (D,); and an
*error function* mapping particles to one error per particle, shape (P,) -- for silhouettes the
mean over views of ``1 - IoU`` (:func:`hoitrack_cli.tracking.likelihood.silhouette_errors` averaged over
its view axis). Optional joint limits, shape (D, 2), and a ``propose`` hook (the tracker's contact
constraints and rejection sampling, Eq. 5-6) complete the interface.

One frame (:func:`anneal`)
--------------------------
Given the previous frame's weighted set, resample it (when its weights are passed), then for each
layer ``a = 0 .. A-1`` in processing order:

1. propose: ``alpha = alpha + nu, nu ~ N(0, diag(std_a**2))`` (Eq. 2 with a diagonal C), limits
   respected by reflection (see below), or the ``propose`` hook instead;
2. evaluate the errors ``e`` of all P particles (with layer a's own error function when
   one is given per layer: coarse-to-fine on a mask pyramid);
3. choose ``beta_a`` (fixed, or by the Deutscher-Reid survival-rate rule) and weight by Eq. 3 in
   log space, ``log w = -beta_a * e``, normalised with log-sum-exp (the full Eq. 3 at layer a's
   beta, as in the paper and Deutscher & Reid, not an increment over the previous layer's);
4. record the effective sample size ``ESS = 1 / sum w**2`` of the weighted set;
5. except after the last layer: resample (indices, weights reset to uniform in the same step) and
   shrink the noise, ``std_{a+1} = std_a * sqrt(alpha_a)`` by default.

The last layer is **not** resampled: its weighted set is the output (resampling would only add
Monte Carlo noise), the estimate is its weighted mean, and the next frame starts by resampling it
(pass ``weights=result.weights``), which is the Monte Carlo step of Section 3 before Eq. 2. Layer 0's
diffusion, with the full std, is therefore the temporal update of Eq. 2; later layers search
around the survivors with the shrunk noise (Deutscher & Reid).

Conventions and choices
-----------------------
- **Layer order.** Layers are indexed in processing order, so ``beta`` grows from layer to layer.
  The paper writes ``beta_1 > beta_2 > ... > beta_A`` in the numbering of its APF reference [8]
  (Deutscher et al.), which counts layers *down* from A to 1 as the filter runs, the sharpest
  layer last; the physics is the same. A fixed schedule
  is therefore given in processing order and must be non-decreasing (a decreasing one is almost
  certainly a schedule copied in the paper's order, and is rejected rather than guessed at).
- **beta: the default is "auto"** (Deutscher & Reid): each layer's beta is solved so that the
  particle survival rate ``alpha = ESS / P`` equals a target (default 0.5). The scale of a useful
  beta depends on the spread of the errors, which changes with the number and size of silhouettes,
  segmentation noise, the number of particles and -- within a frame -- on how far the annealing
  has concentrated the set; a fixed schedule tuned on one capture either collapses the set onto a
  few particles or fails to focus on another. The survival rule adapts per layer and per frame and
  has a meaning independent of the error scale. The paper gives no beta values.
- **Noise decay: the default is "survival"**: the diffusion covariance of the next layer is the
  current one times the survival rate ``alpha_a`` just measured (std times ``sqrt(alpha_a)``), the
  Deutscher-Reid rule that ties the search radius to how much the weighting concentrated the set.
  With the default target 0.5 and 10 layers, the last layer's std is ``0.5 ** 4.5 = 4.4 %`` of the
  temporal std. A constant factor per layer may be configured instead.
- **Joint limits: reflection.** A diffused value beyond a limit is reflected back inside
  (folded, for steps longer than the range). A random walk with reflecting walls keeps a uniform
  density uniform -- the proposal stays symmetric -- whereas clipping piles a point mass of
  identical values on the limit (a particle at a limit stays exactly on it with probability 1/2,
  and resampling then multiplies those copies) and redrawing (truncation) pushes density away
  from it and loops for long when the std is large compared with the range.
  Parameters with std 0 are never touched, limits included (the stick's unobservable roll).
- **Resampler: the default is systematic**: lowest variance of the standard schemes, O(P), one
  uniform draw, and every count is within one of ``P * w_i``. Multinomial and residual are
  available. All invert the weights' cumulative sum with two guards against round-off: the
  search uses ``side="right"``, so a zero-weight particle is never drawn (not even by u = 0,
  which ``side="left"`` would give to a leading zero weight), and every index is clipped to the
  last positive weight. The clip does what filterpy's ``cumsum[-1] = 1`` does -- a position
  beyond a cumulative sum that falls short of 1 by round-off goes to the last particle -- and
  also covers what that guard cannot: a systematic position ``(u + P - 1) / P`` that itself
  rounds up to 1 (filterpy PR 186), and trailing zero-weight particles (``cumsum[-1] = 1`` would
  hand the round-off deficit to the last particle even when its weight is 0). The residual
  resampler draws its remainder from ``P * w - floor(P * w)`` (filterpy issue 290: the code
  used ``w - floor(P * w)``).
- **All log-weights -inf** (no particle with a finite error): the weights are uniform -- the set
  carries no information, and an expected per-frame failure must not raise in the inner loop. The
  layer is flagged in :attr:`AnnealResult.degenerate`; the tracker turns that into a status.
- **NaN in particles** marks an absent value (a hand not in contact, Eq. 4): it passes diffusion
  and limits unchanged and is skipped by the weighted mean. ``+-inf`` in particles is an error.
- **Estimate**: the plain weighted mean. Angles are never wrapped by this module, so the particle
  cloud is continuous in R^D and the mean is well defined; for the small spreads of the last layer
  it is the mean pose to first order. It is not the mean rotation of a wide cloud.
- Every random function takes ``rng: numpy.random.Generator``; the engine has no global state and
  a run is reproducible from the generator's seed.

Compiled kernels
----------------
The Deutscher-Reid bisection (about 45 survival-curve evaluations a layer), Eq. 2's diffusion with
its reflection and the limit checks run as numba kernels (``cache=True``, no ``fastmath``, one
thread). They reproduce NumPy's arithmetic operation by operation: the survival curve's sums are
NumPy's pairwise summation (:func:`_pairwise_sum`), its ``exp`` is the C library's, which NumPy's
float64 ``exp`` gives on CPUs without AVX-512 (where NumPy uses its own SIMD ``exp`` the two may
differ in the last ulp, and beta by round-off), and the random draws stay NumPy's, made in Python in the
same order and shapes as before.

Shapes: P particles, D state dimension, A layers. NumPy and numba; no file I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit

RESAMPLERS = ("systematic", "multinomial", "residual")
# Errors 1 - IoU lie in [0, 1]: beta = 1e6 resolves differences of ~1e-6. The cap only binds when
# the smallest errors are tied on more than the target share of the particles.
DEFAULT_BETA_MAX = 1e6
_BISECTION_STEPS = 200

ErrorFunction = Callable[[np.ndarray], np.ndarray]


class Proposal(Protocol):
    """A proposal hook used instead of :func:`diffuse` (contact constraints, rejection sampling).

    Called once per layer as ``propose(particles, std, rng, layer)`` with particles of shape
    (P, D), the layer's std of shape (D,), the engine's generator and the 0-based layer index
    (layer 0 is the temporal update of the frame: the place for once-per-frame transitions such
    as Eq. 4's letting go). Returns new particles of shape (P, D); it must not modify its input.
    """

    def __call__(self, particles: np.ndarray, std: np.ndarray, rng: np.random.Generator, layer: int) -> np.ndarray: ...


# --------------------------------------------------------------------------------------------
# Weights


def normalise_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Normalised weights from log-weights, by log-sum-exp (no underflow to 0/0).

    Parameters
    ----------
    log_weights : ndarray of shape (P,)
        Finite values or -inf (zero weight).

    Returns
    -------
    ndarray of shape (P,)
        Non-negative, summing to 1. Uniform when every log-weight is -inf (see the module
        docstring); the caller detects that case with ``np.isneginf(log_weights).all()``.

    Raises
    ------
    ValueError
        For a shape other than (P,) with P >= 1, NaN or +inf.
    """
    log_weights = np.asarray(log_weights, dtype=np.float64)
    if log_weights.ndim != 1 or log_weights.size == 0:
        raise ValueError(f"Invalid log_weights shape {log_weights.shape}: expected (P,) with P >= 1.")
    if np.isnan(log_weights).any():
        raise ValueError("log_weights contain NaN")
    if np.isposinf(log_weights).any():
        raise ValueError("log_weights contain +inf")
    peak = log_weights.max()
    if peak == -np.inf:
        return np.full(log_weights.size, 1.0 / log_weights.size)
    weights = np.exp(log_weights - peak)  # the largest term is exactly 1: the sum is >= 1
    return weights / weights.sum()


def effective_sample_size(weights: np.ndarray) -> float:
    """``(sum w)**2 / sum w**2``: ``1 / sum w**2`` for normalised weights, in [1, P].

    Parameters
    ----------
    weights : ndarray of shape (P,)
        Non-negative, not all zero (normalisation is not required).
    """
    weights = _check_weights(weights)
    return float(1.0 / np.sum(weights * weights))


def _log_weights(errors: np.ndarray, beta: float) -> np.ndarray:
    """Eq. 3 in log space, ``-beta * e``, with +inf errors at -inf even when beta = 0."""
    log_weights = np.full(errors.shape, -np.inf)
    finite = np.isfinite(errors)
    log_weights[finite] = -beta * errors[finite]
    return log_weights


def survival_rate(errors: np.ndarray, beta: float) -> float:
    """The particle survival rate ``alpha = ESS / P`` of the weights ``exp(-beta * e)``.

    Parameters
    ----------
    errors : ndarray of shape (P,)
        Finite or +inf (impossible particle).
    beta : float
        >= 0.
    """
    if not float(beta) >= 0.0:
        raise ValueError(f"beta must be >= 0, got {beta!r}")
    errors = _check_errors(errors, "errors")
    count, smallest, _ = _finite_range(errors)
    if count == 0:
        return 1.0  # every weight zero: normalise_log_weights' uniform weights, ESS = P
    return float(_survival_kernel(errors, float(beta), smallest, np.empty(errors.shape)))


def beta_for_survival(errors: np.ndarray, target: float, beta_max: float = DEFAULT_BETA_MAX) -> float:
    """The Deutscher-Reid rule: the beta whose weights ``exp(-beta * e)`` keep ``ESS / P = target``.

    The survival rate is continuous and non-increasing in beta (its log has derivative
    ``2 (E_{2 beta}[e] - E_beta[e]) <= 0``, the tilted mean of e falling as beta grows), so the
    root is found by doubling then bisection, to a relative precision of about 1e-12 in beta
    (one compiled call, :func:`_beta_kernel`).

    Parameters
    ----------
    errors : ndarray of shape (P,)
        Finite or +inf (weight 0 whatever beta).
    target : float
        Survival rate in (0, 1].
    beta_max : float
        Cap on beta, > 0.

    Returns
    -------
    float
        0 when beta cannot matter or the target is met at beta = 0: all finite errors equal, none
        finite, or ``n_finite / P <= target``. ``beta_max`` when even ``beta_max`` keeps more than
        the target (the smallest errors are tied on more than ``target * P`` particles).
    """
    errors = _check_errors(errors, "errors")
    if not 0.0 < target <= 1.0:
        raise ValueError(f"target survival rate must be in (0, 1], got {target!r}")
    if not (beta_max > 0 and math.isfinite(beta_max)):
        raise ValueError(f"beta_max must be positive and finite, got {beta_max!r}")
    count, smallest, largest = _finite_range(errors)
    if count == 0 or largest == smallest or count / errors.size <= target:
        return 0.0
    return float(_beta_kernel(errors, float(target), float(beta_max), smallest, largest - smallest))


@njit(cache=True, nogil=True)
def _finite_range(errors: np.ndarray) -> tuple[int, float, float]:
    """Count, minimum and maximum of the finite entries of checked errors (P,) (no NaN, no -inf);
    ``(0, inf, -inf)`` when none is finite."""
    count, smallest, largest = 0, np.inf, -np.inf
    for e in errors:
        if e != np.inf:
            count += 1
            smallest = min(smallest, e)
            largest = max(largest, e)
    return count, smallest, largest


@njit(cache=True, nogil=True)
def _pairwise_block(values: np.ndarray, start: int, count: int) -> float:
    """NumPy's pairwise summation of ``values[start:start + count]`` for count <= 128: a plain
    loop below 8 terms, else 8 accumulators combined as a tree, then the remainder."""
    if count < 8:
        total = 0.0
        for i in range(start, start + count):
            total += values[i]
        return total
    r0, r1, r2, r3 = values[start], values[start + 1], values[start + 2], values[start + 3]
    r4, r5, r6, r7 = values[start + 4], values[start + 5], values[start + 6], values[start + 7]
    i = start + 8
    block_end = start + count - count % 8
    while i < block_end:
        r0 += values[i]
        r1 += values[i + 1]
        r2 += values[i + 2]
        r3 += values[i + 3]
        r4 += values[i + 4]
        r5 += values[i + 5]
        r6 += values[i + 6]
        r7 += values[i + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < start + count:
        total += values[i]
        i += 1
    return total


@njit(cache=True, nogil=True)
def _pairwise_sum(values: np.ndarray) -> float:
    """``values.sum()`` by NumPy's own pairwise summation, so the compiled survival curve rounds
    as NumPy's does: blocks of up to 128 terms (:func:`_pairwise_block`), longer ranges split in
    two at a multiple of 8 and the halves' sums added. NumPy recurses; this walks the same tree
    with a stack (numba's recursion crashed when called from another kernel). values: (N,)."""
    if values.size <= 128:
        return _pairwise_block(values, 0, values.size)
    starts = np.empty(128, np.int64)  # pending ranges; the tree's depth is log2(N / 128) + 1
    counts = np.empty(128, np.int64)
    split = np.empty(128, np.bool_)  # True: both halves are summed, add them
    sums = np.empty(128)  # sums of the finished ranges
    starts[0], counts[0], split[0] = 0, values.size, False
    pending, done = 1, 0
    while pending:
        pending -= 1
        start, count = starts[pending], counts[pending]
        if split[pending]:
            done -= 1
            sums[done - 1] = sums[done - 1] + sums[done]
        elif count <= 128:
            sums[done] = _pairwise_block(values, start, count)
            done += 1
        else:
            half = count // 2
            half -= half % 8
            split[pending] = True  # revisited after both halves
            starts[pending + 1], counts[pending + 1], split[pending + 1] = start + half, count - half, False
            starts[pending + 2], counts[pending + 2], split[pending + 2] = start, half, False
            pending += 3
    return sums[0]


@njit(cache=True, nogil=True)
def _survival_kernel(errors: np.ndarray, beta: float, smallest: float, buffer: np.ndarray) -> float:
    """``ESS / P`` of the weights ``exp(-beta * e)``, as the NumPy pipeline computes it.

    Eq. 3's log-weights ``-beta * e`` (-inf for +inf errors) shifted by their maximum
    ``-beta * min e`` (exact: rounding is monotone), as :func:`normalise_log_weights`; normalised,
    then normalised once more as :func:`effective_sample_size` does, then ``1 / sum w**2 / P``.

    errors : (P,) checked, at least one finite; smallest : their finite minimum; buffer : (P,)
    scratch.
    """
    n = errors.size
    scale = -beta
    peak = scale * smallest
    for i in range(n):
        e = errors[i]
        buffer[i] = 0.0 if e == np.inf else math.exp(scale * e - peak)
    total = _pairwise_sum(buffer)
    for i in range(n):
        buffer[i] = buffer[i] / total
    total = _pairwise_sum(buffer)
    for i in range(n):
        weight = buffer[i] / total
        buffer[i] = weight * weight
    return 1.0 / _pairwise_sum(buffer) / n


@njit(cache=True, nogil=True)
def _beta_kernel(errors: np.ndarray, target: float, beta_max: float, smallest: float, spread: float) -> float:
    """The doubling and bisection of :func:`beta_for_survival` on checked errors (P,) whose finite
    entries (more than ``target * P`` of them) span ``spread > 0`` from ``smallest``."""
    buffer = np.empty(errors.size)
    if _survival_kernel(errors, beta_max, smallest, buffer) > target:
        return beta_max
    low, high = 0.0, min(1.0 / spread, beta_max)
    while _survival_kernel(errors, high, smallest, buffer) > target:  # terminates: survival(beta_max) <= target
        low, high = high, min(2.0 * high, beta_max)
    for _ in range(_BISECTION_STEPS):
        middle = 0.5 * (low + high)
        if middle <= low or middle >= high or high - low <= 1e-12 * high:
            break
        if _survival_kernel(errors, middle, smallest, buffer) > target:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


# --------------------------------------------------------------------------------------------
# Resampling: every resampler returns indices of shape (P,)


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: one uniform offset, P positions ``(u + i) / P``.

    Each particle is drawn ``floor(P w_i)`` or ``ceil(P w_i)`` times (up to round-off: a
    position within an ulp of a cumulative-weight boundary may fall on either side of it, an
    event of probability ~``P * 2**-52`` per call).

    Parameters
    ----------
    weights : ndarray of shape (P,)
        Non-negative, finite, not all zero; normalised here.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of int, shape (P,)
    """
    weights = _check_weights(weights)
    positions = (rng.random() + np.arange(weights.size)) / weights.size
    return _inverse_cdf(weights, positions)


def multinomial_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Multinomial resampling: P independent draws from the weights.

    Parameters
    ----------
    weights : ndarray of shape (P,)
        Non-negative, finite, not all zero; normalised here.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of int, shape (P,)
    """
    weights = _check_weights(weights)
    return _inverse_cdf(weights, rng.random(weights.size))


def residual_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Residual resampling: ``floor(P w_i)`` copies of each particle, the rest multinomial.

    The remainder is drawn from the residuals ``P w_i - floor(P w_i)`` (filterpy issue 290).

    Parameters
    ----------
    weights : ndarray of shape (P,)
        Non-negative, finite, not all zero; normalised here.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of int, shape (P,)
    """
    weights = _check_weights(weights)
    n = weights.size
    scaled = n * weights
    copies = np.floor(scaled).astype(np.intp)  # sums to <= n: the floors of values summing to n
    indices = np.repeat(np.arange(n), copies)
    remaining = n - indices.size
    if remaining == 0:
        return indices
    residual = scaled - copies
    extra = _inverse_cdf(residual / residual.sum(), rng.random(remaining))
    return np.concatenate([indices, extra])


_RESAMPLER_FUNCTIONS = {
    "systematic": systematic_resample,
    "multinomial": multinomial_resample,
    "residual": residual_resample,
}


def get_resampler(name: str) -> Callable[[np.ndarray, np.random.Generator], np.ndarray]:
    """The resampling function called ``name``, one of :data:`RESAMPLERS`."""
    try:
        return _RESAMPLER_FUNCTIONS[name]
    except (KeyError, TypeError):
        raise ValueError(f"Unknown resampler {name!r}: expected one of {list(RESAMPLERS)}.") from None


def resample(
    particles: np.ndarray, log_weights: np.ndarray, rng: np.random.Generator, method: str = "systematic"
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a weighted set and reset its weights in the same step.

    Parameters
    ----------
    particles : ndarray of shape (P, D)
    log_weights : ndarray of shape (P,)
        Unnormalised log-weights (see :func:`normalise_log_weights`).
    rng : numpy.random.Generator
    method : str
        One of :data:`RESAMPLERS`.

    Returns
    -------
    particles : ndarray of shape (P, D)
        A new array of the drawn particles.
    log_weights : ndarray of shape (P,)
        All ``-log P``: the resampled set is unweighted.
    """
    particles = _check_particles(particles)
    log_weights = np.asarray(log_weights, dtype=np.float64)
    if log_weights.shape != (particles.shape[0],):
        raise ValueError(f"Invalid log_weights shape {log_weights.shape}: expected ({particles.shape[0]},).")
    indices = get_resampler(method)(normalise_log_weights(log_weights), rng)
    return particles[indices], np.full(particles.shape[0], -math.log(particles.shape[0]))


def _inverse_cdf(weights: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Indices ``i`` with ``cdf[i-1] <= u < cdf[i]`` for each position u, round-off guarded.

    ``weights`` are normalised and non-negative. ``side="right"`` skips zero-weight particles
    (their interval ``[cdf[i-1], cdf[i])`` is empty); positions at or beyond the last cumulative
    sum -- which round-off leaves a little short of 1, while a position may round up to 1 -- are
    clipped to the last positive weight instead of giving index P or a trailing zero weight.
    """
    return _inverse_cdf_kernel(weights, np.asarray(positions, dtype=np.float64))


@njit(cache=True, nogil=True)
def _inverse_cdf_kernel(weights: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """:func:`_inverse_cdf` compiled: NumPy's sequential ``cumsum``, ``searchsorted(side="right")``
    by bisection (the first ``i`` with ``cdf[i] > u``), clipped to the last positive weight.
    weights : (P,) normalised; positions : (M,). Returns indices (M,) of dtype intp."""
    n = weights.size
    last = n - 1
    while weights[last] <= 0:  # a positive weight exists: the weights sum to 1
        last -= 1
    cdf = np.empty(n)
    total = 0.0
    for i in range(n):
        total += weights[i]
        cdf[i] = total
    indices = np.empty(positions.size, np.intp)
    for k in range(positions.size):
        u = positions[k]
        low, high = 0, n
        while low < high:
            middle = (low + high) // 2
            if cdf[middle] <= u:
                low = middle + 1
            else:
                high = middle
        indices[k] = min(low, last)
    return indices


# --------------------------------------------------------------------------------------------
# Diffusion (Eq. 2) and joint limits


def diffuse(
    particles: np.ndarray, std: np.ndarray, rng: np.random.Generator, limits: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 2: ``alpha + nu``, ``nu ~ N(0, diag(std**2))``, reflected into the limits.

    The generator draws a full (P, D) normal array whatever ``std`` holds, so the stream of
    random numbers does not depend on which parameters are frozen.

    Parameters
    ----------
    particles : ndarray of shape (P, D)
        NaN entries (absent values) stay NaN.
    std : ndarray of shape (D,)
        Per-parameter standard deviation, >= 0. Parameters with std 0 are returned exactly
        unchanged, and are not moved into the limits either.
    rng : numpy.random.Generator
    limits : ndarray of shape (D, 2), optional
        Lower and upper bounds (+-inf where unlimited); see :func:`reflect_into_limits`.

    Returns
    -------
    ndarray of shape (P, D)
        A new array.
    """
    particles = _check_particles(particles)
    std = _check_std(std, particles.shape[1])
    if limits is not None:
        limits = _check_limits(limits, particles.shape[1])
    return _diffuse_checked(particles, std, rng, limits)


def _diffuse_checked(particles: np.ndarray, std: np.ndarray, rng: np.random.Generator,
                     limits: np.ndarray | None) -> np.ndarray:
    """:func:`diffuse` on arguments already checked (float64 particles (P, D) without +-inf, std
    (D,) finite and >= 0, limits (D, 2) checked or None): :func:`anneal`'s loop, whose inputs
    were checked once per frame and whose particles come from this function or a resampler."""
    noise = rng.standard_normal(particles.shape)
    out = np.empty(particles.shape)
    if limits is None:
        _diffuse_kernel(particles, noise, std, _NO_LIMITS, False, out)
    else:
        _diffuse_kernel(particles, noise, std, limits, True, out)
    return out


# Placeholder for the kernels' limits argument when there are none (never read).
_NO_LIMITS = np.zeros((0, 2))


@njit(cache=True, nogil=True)
def _diffuse_kernel(particles, noise, std, limits, limited, out) -> None:
    """``out = particles + noise * std`` in the columns with std > 0 (others copied exactly),
    reflected into ``limits`` (D, 2) when ``limited``: NumPy's operations entry by entry.
    particles, noise, out : (P, D); std : (D,)."""
    n, dim = particles.shape
    for i in range(n):
        for j in range(dim):
            value = particles[i, j]
            if std[j] > 0:
                value = value + noise[i, j] * std[j]
                if limited and (value < limits[j, 0] or value > limits[j, 1]):  # False for NaN
                    value = _reflected(value, limits[j, 0], limits[j, 1])
            out[i, j] = value


@njit(cache=True, nogil=True)
def _reflected(far: float, lo: float, hi: float) -> float:
    """One value beyond ``[lo, hi]`` reflected inside (see :func:`reflect_into_limits`)."""
    if lo == hi:
        return lo
    if math.isfinite(lo) and math.isfinite(hi):
        width = hi - lo
        offset = (far - lo) % (2.0 * width)  # Python's (and np.mod's) sign convention: in [0, 2 width)
        folded = lo + (2.0 * width - offset if offset > width else offset)
    elif math.isfinite(lo):  # one limit: only its side is outside
        folded = 2.0 * lo - far
    else:
        folded = 2.0 * hi - far
    # np.clip (round-off of the fold can land an ulp outside), with its NaN and signed-zero rules
    folded = folded if (math.isnan(folded) or folded > lo) else lo
    return folded if (math.isnan(folded) or folded < hi) else hi


@njit(cache=True, nogil=True)
def _reflect_kernel(values, limits, out) -> None:
    """``out`` = values (P, D) with the entries beyond ``limits`` (D, 2) reflected inside."""
    n, dim = values.shape
    for i in range(n):
        for j in range(dim):
            value = values[i, j]
            if value < limits[j, 0] or value > limits[j, 1]:
                value = _reflected(value, limits[j, 0], limits[j, 1])
            out[i, j] = value


def reflect_into_limits(values: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Reflect values beyond their limits back inside (folding steps longer than the range).

    With both limits finite a value is folded with period ``2 (hi - lo)``: ``lo - d`` maps to
    ``lo + d`` and ``hi + d`` to ``hi - d``; with one finite limit it is mirrored in it; a zero
    range (``lo == hi``) maps every value to ``lo``. Values inside are returned exactly; NaN
    stays NaN.

    Parameters
    ----------
    values : ndarray of shape (P, D)
    limits : ndarray of shape (D, 2)

    Returns
    -------
    ndarray of shape (P, D)
        A new array, inside the limits.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"Invalid values shape {values.shape}: expected (P, D).")
    limits = _check_limits(limits, values.shape[1])
    out = np.empty(values.shape)
    _reflect_kernel(values, limits, out)
    return out


# --------------------------------------------------------------------------------------------
# Annealing


@dataclass(frozen=True)
class AnnealingSchedule:
    """How one frame is annealed.

    Attributes
    ----------
    layers : int
        A, the number of annealing layers (the paper: 10).
    beta : "auto" or sequence of A floats
        "auto" (default): each layer's beta by :func:`beta_for_survival` at ``survival_rate``. A
        sequence: fixed betas in processing order, >= 0, finite and non-decreasing (the paper's
        ``beta_1 > ... > beta_A`` counts layers down; see the module docstring).
    survival_rate : float
        Target ``ESS / P`` of the auto rule, in (0, 1] (Deutscher & Reid: 0.5).
    noise_decay : "survival" or float
        Per-layer shrink of the diffusion std. "survival" (default): std times ``sqrt(alpha_a)``,
        the survival rate measured at layer a (covariance times alpha_a). A float in (0, 1]: a
        constant factor on the std.
    resampler : str
        One of :data:`RESAMPLERS` (default "systematic").
    beta_max : float
        Cap of the auto rule.
    """

    layers: int = 10
    beta: str | tuple[float, ...] = "auto"
    survival_rate: float = 0.5
    noise_decay: str | float = "survival"
    resampler: str = "systematic"
    beta_max: float = DEFAULT_BETA_MAX

    def __post_init__(self) -> None:
        if isinstance(self.layers, bool) or not isinstance(self.layers, (int, np.integer)) or self.layers < 1:
            raise ValueError(f"layers: must be an integer >= 1, got {self.layers!r}")
        if not 0.0 < self.survival_rate <= 1.0:
            raise ValueError(f"survival_rate: must be in (0, 1], got {self.survival_rate!r}")
        if not (self.beta_max > 0 and math.isfinite(self.beta_max)):
            raise ValueError(f"beta_max: must be positive and finite, got {self.beta_max!r}")
        get_resampler(self.resampler)
        object.__setattr__(self, "beta", self._checked_beta())
        if isinstance(self.noise_decay, str):
            if self.noise_decay != "survival":
                raise ValueError(f"noise_decay: expected 'survival' or a factor in (0, 1], got {self.noise_decay!r}")
        elif not 0.0 < self.noise_decay <= 1.0:
            raise ValueError(f"noise_decay: a constant factor must be in (0, 1], got {self.noise_decay!r}")

    def _checked_beta(self) -> str | tuple[float, ...]:
        if isinstance(self.beta, str):
            if self.beta != "auto":
                raise ValueError(f"beta: expected 'auto' or {self.layers} numbers, got {self.beta!r}")
            return self.beta
        betas = tuple(float(b) for b in self.beta)
        if len(betas) != self.layers:
            raise ValueError(f"beta: expected {self.layers} values (one per layer), got {len(betas)}")
        if not all(math.isfinite(b) and b >= 0 for b in betas):
            raise ValueError(f"beta: values must be finite and >= 0, got {list(betas)}")
        if any(b1 < b0 for b0, b1 in zip(betas, betas[1:])):
            raise ValueError(
                f"beta: values must be non-decreasing in processing order (the paper's beta_1 > ... > beta_A "
                f"numbers layers from the last), got {list(betas)}"
            )
        return betas

    @property
    def auto_beta(self) -> bool:
        return self.beta == "auto"


@dataclass(frozen=True)
class AnnealResult:
    """One annealed frame.

    Attributes
    ----------
    particles : ndarray of shape (P, D)
        The last layer's particles (weighted, not resampled).
    weights : ndarray of shape (P,)
        Their normalised weights; pass them as ``weights`` to the next frame's :func:`anneal`.
    errors : ndarray of shape (P,)
        The last layer's errors of ``particles``.
    estimate : ndarray of shape (D,)
        Weighted mean of the particles (NaN entries skipped; NaN where a column is all NaN).
    beta : ndarray of shape (A,)
        The beta used at each layer.
    ess : ndarray of shape (A,)
        Effective sample size right after weighting (before resampling).
    survival : ndarray of shape (A,)
        ``ess / P``.
    error_min, error_mean : ndarray of shape (A,)
        Minimum and plain mean of the finite errors of each layer (NaN when none is finite).
    std : ndarray of shape (A, D)
        The diffusion std each layer's proposal was given (row 0: the temporal std).
    degenerate : ndarray of bool, shape (A,)
        No particle had a finite error in that layer (its weights are uniform).
    n_evaluations : int
        Particles passed to the error function, ``A * P``.
    """

    particles: np.ndarray
    weights: np.ndarray
    errors: np.ndarray
    estimate: np.ndarray
    beta: np.ndarray
    ess: np.ndarray
    survival: np.ndarray
    error_min: np.ndarray
    error_mean: np.ndarray
    std: np.ndarray
    degenerate: np.ndarray
    n_evaluations: int


def anneal(
    particles: np.ndarray,
    std: np.ndarray,
    error_fn: ErrorFunction,
    schedule: AnnealingSchedule,
    rng: np.random.Generator,
    *,
    weights: np.ndarray | None = None,
    limits: np.ndarray | None = None,
    propose: Proposal | None = None,
) -> AnnealResult:
    """Anneal one frame: A layers of propose, evaluate, weight (Eq. 3) and resample.

    Parameters
    ----------
    particles : ndarray of shape (P, D)
        The previous frame's particles (or an initial set). Not modified.
    std : ndarray of shape (D,)
        Temporal diffusion std, the square root of the diagonal of C in Eq. 2 (0 = frozen).
    error_fn : callable, or sequence of A callables
        ``error_fn(particles (P, D)) -> errors (P,)``, e.g. the mean over views of ``1 - IoU``;
        +inf marks an impossible particle, NaN is an error. A sequence gives each layer its own
        function (layer ``a`` weighted by ``error_fn[a]``: coarse-to-fine, a mask pyramid's
        level per layer); one callable is used for every layer.
    schedule : AnnealingSchedule
    rng : numpy.random.Generator
    weights : ndarray of shape (P,), optional
        Weights of ``particles`` (the previous result's): the set is resampled with them before
        layer 0. None: ``particles`` are taken as an unweighted set.
    limits : ndarray of shape (D, 2), optional
        Bounds kept by the default proposal (reflection). With a ``propose`` hook the hook must
        keep them itself; its output is checked against them.
    propose : Proposal, optional
        Used instead of :func:`diffuse`: ``propose(particles, std_a, rng, layer)``.

    Returns
    -------
    AnnealResult
    """
    particles = _check_particles(particles).copy()
    n, dim = particles.shape
    std = _check_std(std, dim)
    limits = None if limits is None else _check_limits(limits, dim)
    if not isinstance(schedule, AnnealingSchedule):
        raise ValueError(f"schedule must be an AnnealingSchedule, got {type(schedule).__name__}")
    resampler = get_resampler(schedule.resampler)
    if weights is not None:
        weights = _check_weights(weights)
        if weights.shape != (n,):
            raise ValueError(f"Invalid weights shape {weights.shape}: expected ({n},).")
        particles = particles[resampler(weights, rng)]

    error_fns = layer_error_functions(error_fn, schedule.layers)
    record = _LayerRecord(schedule.layers, dim)
    layer_std = std
    for a in range(schedule.layers):
        record.std[a] = layer_std
        particles = _propose(particles, layer_std, rng, a, limits, propose)
        errors = _evaluate(error_fns[a], particles)
        beta = _layer_beta(errors, schedule, a)
        weights = normalise_log_weights(_log_weights(errors, beta))
        record.store(a, beta, weights, errors)
        if a < schedule.layers - 1:
            particles = particles[resampler(weights, rng)]
            layer_std = layer_std * _noise_factor(schedule, record.survival[a])
    return record.result(particles, weights, errors)


def weighted_mean(particles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean per parameter, skipping NaN entries (weights renormalised per column).

    Parameters
    ----------
    particles : ndarray of shape (P, D)
    weights : ndarray of shape (P,)
        Non-negative, not all zero.

    Returns
    -------
    ndarray of shape (D,)
        NaN in a column whose non-NaN entries all have weight 0 (or that is all NaN).
    """
    particles = _check_particles(particles)
    weights = _check_weights(weights)
    if weights.shape != (particles.shape[0],):
        raise ValueError(f"Invalid weights shape {weights.shape}: expected ({particles.shape[0]},).")
    present = ~np.isnan(particles)
    mass = (weights[:, None] * present).sum(axis=0)
    total = (weights[:, None] * np.where(present, particles, 0.0)).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mass > 0, total / np.where(mass > 0, mass, 1.0), np.nan)


class _LayerRecord:
    """Per-layer diagnostics collected by :func:`anneal`."""

    def __init__(self, layers: int, dim: int) -> None:
        self.beta = np.zeros(layers)
        self.ess = np.zeros(layers)
        self.survival = np.zeros(layers)
        self.error_min = np.full(layers, np.nan)
        self.error_mean = np.full(layers, np.nan)
        self.std = np.zeros((layers, dim))
        self.degenerate = np.zeros(layers, dtype=bool)
        self.n_evaluations = 0

    def store(self, a: int, beta: float, weights: np.ndarray, errors: np.ndarray) -> None:
        finite = errors[np.isfinite(errors)]
        self.beta[a] = beta
        self.ess[a] = effective_sample_size(weights)
        self.survival[a] = self.ess[a] / errors.size
        self.degenerate[a] = finite.size == 0
        if finite.size:
            self.error_min[a], self.error_mean[a] = finite.min(), finite.mean()
        self.n_evaluations += errors.size

    def result(self, particles: np.ndarray, weights: np.ndarray, errors: np.ndarray) -> AnnealResult:
        return AnnealResult(
            particles=particles,
            weights=weights,
            errors=errors,
            estimate=weighted_mean(particles, weights),
            beta=self.beta,
            ess=self.ess,
            survival=self.survival,
            error_min=self.error_min,
            error_mean=self.error_mean,
            std=self.std,
            degenerate=self.degenerate,
            n_evaluations=self.n_evaluations,
        )


def _propose(particles, std, rng, layer, limits, propose) -> np.ndarray:
    if propose is None:  # particles, std and limits were checked once per frame by the caller
        return _diffuse_checked(particles, std, rng, limits)
    proposed = np.asarray(propose(particles, std.copy(), rng, layer), dtype=np.float64)
    if proposed.shape != particles.shape:
        raise ValueError(f"propose returned shape {proposed.shape} at layer {layer}: expected {particles.shape}.")
    if np.isinf(proposed).any():
        raise ValueError(f"propose returned +-inf at layer {layer}")
    if limits is not None and ((proposed < limits[:, 0]) | (proposed > limits[:, 1])).any():
        raise ValueError(f"propose returned particles outside the limits at layer {layer}")
    return proposed


def layer_error_functions(error_fn: ErrorFunction | Sequence[ErrorFunction], n_layers: int) -> list[ErrorFunction]:
    """One error function per layer: ``error_fn`` repeated, or a sequence of ``n_layers`` checked."""
    if callable(error_fn):
        return [error_fn] * n_layers
    error_fns = list(error_fn)
    if len(error_fns) != n_layers or not all(callable(f) for f in error_fns):
        raise ValueError(f"error_fn: expected a callable or {n_layers} callables (one per layer), "
                         f"got {len(error_fns)} entries")
    return error_fns


def _evaluate(error_fn: ErrorFunction, particles: np.ndarray) -> np.ndarray:
    errors = np.asarray(error_fn(particles), dtype=np.float64)
    if errors.shape != (particles.shape[0],):
        raise ValueError(f"error_fn returned shape {errors.shape}: expected ({particles.shape[0]},).")
    return _check_errors(errors, "error_fn output")


def _layer_beta(errors: np.ndarray, schedule: AnnealingSchedule, layer: int) -> float:
    if schedule.auto_beta:
        return beta_for_survival(errors, schedule.survival_rate, schedule.beta_max)
    return schedule.beta[layer]


def _noise_factor(schedule: AnnealingSchedule, survival: float) -> float:
    if schedule.noise_decay == "survival":
        return math.sqrt(survival)
    return float(schedule.noise_decay)


# --------------------------------------------------------------------------------------------
# Validation


def _check_particles(particles: np.ndarray) -> np.ndarray:
    particles = np.asarray(particles, dtype=np.float64)
    if particles.ndim != 2 or particles.shape[0] == 0:
        raise ValueError(f"Invalid particles shape {particles.shape}: expected (P, D) with P >= 1.")
    if _any_infinite(particles):
        raise ValueError("particles contain +-inf")
    return particles


def _check_std(std: np.ndarray, dim: int) -> np.ndarray:
    std = np.asarray(std, dtype=np.float64)
    if std.shape != (dim,):
        raise ValueError(f"Invalid std shape {std.shape}: expected ({dim},).")
    if not _all_finite_non_negative(std):
        raise ValueError(f"std must be finite and >= 0, got {std.tolist()}")
    return std


def _check_limits(limits: np.ndarray, dim: int) -> np.ndarray:
    limits = np.asarray(limits, dtype=np.float64)
    if limits.shape != (dim, 2):
        raise ValueError(f"Invalid limits shape {limits.shape}: expected ({dim}, 2).")
    problem = _limits_problem(limits)
    if problem == 1:
        raise ValueError("limits must be [low, high] pairs with low <= high (no NaN)")
    if problem == 2:
        raise ValueError("limits: a lower bound of +inf or an upper bound of -inf leaves no room")
    return limits


@njit(cache=True, nogil=True)
def _any_infinite(values: np.ndarray) -> bool:
    """``np.isinf(values).any()`` for a float64 array (P, D), in one pass without a temporary."""
    for row in range(values.shape[0]):
        for col in range(values.shape[1]):
            if math.isinf(values[row, col]):
                return True
    return False


@njit(cache=True, nogil=True)
def _all_finite_non_negative(values: np.ndarray) -> bool:
    """``(np.isfinite(values) & (values >= 0)).all()`` for a float64 array (D,)."""
    for value in values:
        if not (math.isfinite(value) and value >= 0):
            return False
    return True


@njit(cache=True, nogil=True)
def _limits_problem(limits: np.ndarray) -> int:
    """What :func:`_check_limits` rejects in limits (D, 2): 1 for NaN or low > high in any row
    (reported first), else 2 for a lower bound of +inf or an upper bound of -inf, else 0."""
    for j in range(limits.shape[0]):
        if not limits[j, 0] <= limits[j, 1]:  # also NaN on either side
            return 1
    for j in range(limits.shape[0]):
        if limits[j, 0] == np.inf or limits[j, 1] == -np.inf:
            return 2
    return 0


def _check_weights(weights: np.ndarray) -> np.ndarray:
    """Validated weights of shape (P,), normalised to sum 1."""
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 1 or weights.size == 0:
        raise ValueError(f"Invalid weights shape {weights.shape}: expected (P,) with P >= 1.")
    problem = _weights_problem(weights)
    if problem == 1:
        raise ValueError("weights contain NaN")
    if problem == 2:
        raise ValueError("weights contain inf")
    if problem == 3:
        raise ValueError(f"weights must be non-negative, got a minimum of {weights.min()!r}")
    total = weights.sum()
    if not total > 0:
        raise ValueError("weights are all zero")
    return weights / total


def _check_errors(errors: np.ndarray, what: str) -> np.ndarray:
    errors = np.asarray(errors, dtype=np.float64)
    if errors.ndim != 1 or errors.size == 0:
        raise ValueError(f"Invalid {what} shape {errors.shape}: expected (P,) with P >= 1.")
    problem = _errors_problem(errors)
    if problem == 1:
        raise ValueError(f"{what} contain NaN")
    if problem == 2:
        raise ValueError(f"{what} contain -inf")
    return errors


@njit(cache=True, nogil=True)
def _weights_problem(weights: np.ndarray) -> int:
    """What :func:`_check_weights` rejects in weights (P,), in its order: 1 any NaN, else 2 any
    +-inf, else 3 any negative, else 0."""
    worst = 0
    for w in weights:
        if math.isnan(w):
            return 1
        if math.isinf(w):
            worst = 2
        elif w < 0 and worst == 0:
            worst = 3
    return worst


@njit(cache=True, nogil=True)
def _errors_problem(errors: np.ndarray) -> int:
    """What :func:`_check_errors` rejects in errors (P,): 1 any NaN, else 2 any -inf, else 0."""
    worst = 0
    for e in errors:
        if math.isnan(e):
            return 1
        if e == -np.inf:
            worst = 2
    return worst


def particle_set_state(particles: np.ndarray, weights: np.ndarray | None) -> dict[str, np.ndarray]:
    """A filter's particle set as arrays to save (``weights`` None = unweighted: uniform).

    Parameters
    ----------
    particles : ndarray of shape (P, D)
    weights : ndarray of shape (P,), or None

    Returns
    -------
    dict
        ``{"particles": (P, D), "weights": (P,)}``, copies.
    """
    n = len(particles)
    return {"particles": np.array(particles, dtype=np.float64),
            "weights": np.full(n, 1.0 / n) if weights is None else np.array(weights, dtype=np.float64)}


def restore_particle_set(state: dict[str, np.ndarray], shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The particles (P, D) and weights (P,) of a :func:`particle_set_state`, checked against
    the filter's ``shape`` (P, D); ValueError naming both shapes if it does not fit."""
    particles = np.array(state["particles"], dtype=np.float64)
    weights = np.array(state["weights"], dtype=np.float64)
    if particles.shape != tuple(shape) or weights.shape != tuple(shape[:1]):
        raise ValueError(f"a saved filter state of shape {particles.shape} does not fit this filter {tuple(shape)}")
    return particles, weights


__all__ = [
    "particle_set_state",
    "restore_particle_set",
    "RESAMPLERS",
    "AnnealResult",
    "AnnealingSchedule",
    "Proposal",
    "anneal",
    "beta_for_survival",
    "diffuse",
    "effective_sample_size",
    "get_resampler",
    "layer_error_functions",
    "multinomial_resample",
    "normalise_log_weights",
    "reflect_into_limits",
    "resample",
    "residual_resample",
    "survival_rate",
    "systematic_resample",
    "weighted_mean",
]
