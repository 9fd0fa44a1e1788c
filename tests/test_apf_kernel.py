"""The compiled APF kernels (issue 17) against the NumPy code they replaced, kept here as oracles.

- ``beta_for_survival`` (one numba call for the Deutscher-Reid doubling and bisection) against
  the NumPy bisection on the NumPy survival curve, ``_beta_for_survival_reference``. The kernel
  sums as NumPy does (pairwise) and calls the C library's ``exp``, so on this machine class the
  two agree bit for bit (counted below); the asserted tolerance is a relative 1e-9, which also
  holds where NumPy's SIMD ``exp`` differs from the C library's in the last ulp: the bisection
  stops at a bracket of ``1e-12 * beta``, and a round-off change ``delta ~ P * eps`` in the
  survival curve moves its root by ``delta / |d alpha / d beta|``, i.e. by ``~1e-13 / elasticity``
  relative, where the elasticity ``|d log alpha / d log beta|`` is of order 0.1-1 for these
  error vectors. 1e-9 leaves a factor of ~1000 for flat curves near the target, and is still
  far below anything a tracking run could notice (beta's own bracket is 1e-12).
- ``diffuse`` and ``reflect_into_limits`` (numba loops) must be bit for bit the old NumPy code
  for the same generator, and leave the generator in the same state: the random stream of a
  run must not change.
- The compiled checks raise exactly when, and with the message that, the NumPy checks did.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoitrack_cli.tracking import apf
from hoitrack_cli.tracking.apf import (
    AnnealingSchedule,
    _check_limits,
    _check_particles,
    _check_std,
    anneal,
    beta_for_survival,
    diffuse,
    reflect_into_limits,
    survival_rate,
)

BETA_RTOL = 1e-9  # see the module docstring


# --------------------------------------------------------------------------------------------
# Oracles: the NumPy code before the kernels, verbatim but for names


class _SurvivalCurveReference:
    def __init__(self, errors):
        self.errors = errors
        self.finite = np.isfinite(errors)
        self.finite_errors = errors[self.finite]
        self.all_finite = self.finite_errors.size == errors.size
        self.smallest = float(self.finite_errors.min()) if self.finite_errors.size else np.inf
        self._buffer = np.empty(errors.shape)

    def __call__(self, beta):
        if self.finite_errors.size == 0:
            return 1.0
        if not self.all_finite:
            log_weights = np.full(self.errors.shape, -np.inf)
            log_weights[self.finite] = -float(beta) * self.finite_errors
            weights = np.exp(log_weights - log_weights.max())
        else:
            weights = np.multiply(self.errors, -float(beta), out=self._buffer)
            np.subtract(weights, -float(beta) * self.smallest, out=weights)
            np.exp(weights, out=weights)
        np.divide(weights, weights.sum(), out=weights)
        np.divide(weights, weights.sum(), out=weights)
        return float(1.0 / np.multiply(weights, weights, out=weights).sum()) / self.errors.size


def _beta_for_survival_reference(errors, target, beta_max=apf.DEFAULT_BETA_MAX):
    errors = np.asarray(errors, dtype=np.float64)
    finite = errors[np.isfinite(errors)]
    if finite.size == 0 or np.ptp(finite) == 0 or finite.size / errors.size <= target:
        return 0.0
    survival = _SurvivalCurveReference(errors)
    if survival(beta_max) > target:
        return float(beta_max)
    low, high = 0.0, min(1.0 / np.ptp(finite), beta_max)
    while survival(high) > target:
        low, high = high, min(2.0 * high, beta_max)
    for _ in range(200):
        middle = 0.5 * (low + high)
        if middle <= low or middle >= high or high - low <= 1e-12 * high:
            break
        if survival(middle) > target:
            low = middle
        else:
            high = middle
    return float(0.5 * (low + high))


def _reflect_reference(values, limits):
    values = np.asarray(values, dtype=np.float64)
    low, high = limits[:, 0], limits[:, 1]
    out = values.copy()
    outside = (values < low) | (values > high)
    if not outside.any():
        return out
    rows, cols = np.nonzero(outside)
    far, lo, hi = values[rows, cols], low[cols], high[cols]
    both = np.isfinite(lo) & np.isfinite(hi)
    width = np.where(both & (hi > lo), hi - lo, 1.0)
    offset = np.mod(far - np.where(both, lo, 0.0), 2.0 * width)
    folded = np.where(
        lo == hi, lo,
        np.where(both, lo + np.where(offset > width, 2.0 * width - offset, offset),
                 np.where(np.isfinite(lo), 2.0 * lo - far, 2.0 * hi - far)),
    )
    out[rows, cols] = np.clip(folded, lo, hi)
    return out


def _diffuse_reference(particles, std, rng, limits=None):
    noise = rng.standard_normal(particles.shape) * std
    moved = std > 0
    out = particles.copy()
    out[:, moved] += noise[:, moved]
    if limits is not None:
        out[:, moved] = _reflect_reference(out[:, moved], limits[moved])
    return out


# --------------------------------------------------------------------------------------------
# beta_for_survival


def _error_vectors(rng: np.random.Generator, size: int):
    """Realistic 1 - IoU errors and the awkward cases: ties, +inf, all equal, skewed spreads."""
    base = rng.uniform(0.1, 0.6, size)
    yield base
    yield rng.uniform(0.0, 1.0, size) ** rng.uniform(0.3, 4.0)  # skewed
    yield np.round(base, 2)  # ties everywhere
    tied_min = base.copy()
    tied_min[: max(1, size // 3)] = base.min()  # the smallest error on a third of the particles
    yield tied_min
    with_inf = base.copy()
    with_inf[rng.random(size) < 0.3] = np.inf
    yield with_inf
    mostly_inf = base.copy()
    mostly_inf[rng.random(size) < 0.8] = np.inf
    yield mostly_inf
    yield np.full(size, base[0])  # all equal
    yield np.full(size, np.inf)  # none finite
    yield 0.3 + 1e-7 * rng.random(size)  # a narrow spread: beta near the cap


SIZES = (1, 2, 3, 7, 8, 9, 100, 127, 128, 129, 500, 1000, 2000)


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("target", (0.5, 0.1, 0.9, 1.0))
def test_beta_kernel_matches_the_numpy_bisection(size, target):
    rng = np.random.default_rng(size * 7 + int(target * 10))
    for errors in _error_vectors(rng, size):
        for beta_max in (apf.DEFAULT_BETA_MAX, 50.0):  # 50: the cap binds on most vectors
            expected = _beta_for_survival_reference(errors, target, beta_max)
            got = beta_for_survival(errors, target, beta_max)
            assert got == pytest.approx(expected, rel=BETA_RTOL, abs=0.0), (size, target, beta_max, errors[:5])


def _skip_unless_numpy_exp_is_libms() -> None:
    """The exact-equality tests' condition: NumPy's float64 exp is the C library's here."""
    if not np.array_equal(np.exp(np.linspace(-700, 0, 10001)),
                          [math.exp(x) for x in np.linspace(-700, 0, 10001)]):
        pytest.skip("NumPy's exp is not the C library's on this CPU")


def test_beta_kernel_is_bit_identical_to_numpy_here():
    """Not a guarantee (NumPy's exp may be its own SIMD one elsewhere), but on a CPU where NumPy's
    float64 exp is the C library's, the pairwise sums make the kernel exactly the NumPy curve."""
    _skip_unless_numpy_exp_is_libms()
    rng = np.random.default_rng(11)
    for size in SIZES:
        for errors in _error_vectors(rng, size):
            assert beta_for_survival(errors, 0.5) == _beta_for_survival_reference(errors, 0.5)


def test_survival_curve_is_bit_identical_to_numpy_here():
    """The curve itself, bit for bit (same condition as above): a round-off-level slip -- one
    normalisation instead of two, a sequential sum -- moves beta only when a bisection step
    lands within an ulp of the target, so only the curve shows it."""
    _skip_unless_numpy_exp_is_libms()
    rng = np.random.default_rng(12)
    for size in SIZES:
        for errors in _error_vectors(rng, size):
            curve = _SurvivalCurveReference(errors)
            for beta in (0.0, 1e-3, 0.7, 3.3, 12.5, 300.0, 1e6):
                assert survival_rate(errors, beta) == curve(beta), (size, beta)


def test_beta_kernel_meets_the_target_and_the_documented_returns():
    rng = np.random.default_rng(5)
    errors = rng.uniform(0.1, 0.6, 500)
    beta = beta_for_survival(errors, 0.5)
    assert abs(survival_rate(errors, beta) - 0.5) < 1e-9
    assert beta_for_survival(np.full(10, 0.4), 0.5) == 0.0  # all equal
    assert beta_for_survival(np.full(10, np.inf), 0.5) == 0.0  # none finite
    assert beta_for_survival(np.array([0.1, 0.2, np.inf, np.inf]), 0.5) == 0.0  # n_finite / P <= target
    assert beta_for_survival(errors, 1.0) == 0.0  # target 1: met at beta 0
    tied = np.r_[np.full(60, 0.1), rng.uniform(0.2, 0.6, 40)]  # 60 % tied at the minimum
    assert beta_for_survival(tied, 0.5, beta_max=1e3) == 1e3


def test_survival_rate_matches_the_numpy_curve():
    rng = np.random.default_rng(2)
    for size in (1, 9, 129, 500):
        for errors in _error_vectors(rng, size):
            curve = _SurvivalCurveReference(errors)
            for beta in (0.0, 1e-3, 0.7, 12.5, 300.0, 1e6):
                assert survival_rate(errors, beta) == pytest.approx(curve(beta), rel=1e-12, abs=0.0)


@pytest.mark.parametrize("errors, target, match", [
    (np.array([0.1, np.nan]), 0.5, "NaN"),
    (np.array([0.1, -np.inf]), 0.5, "-inf"),
    (np.zeros((2, 2)), 0.5, "shape"),
    (np.array([0.1, 0.2]), 0.0, "target"),
    (np.array([0.1, 0.2]), 1.5, "target"),
])
def test_beta_wrapper_keeps_its_input_checks(errors, target, match):
    with pytest.raises(ValueError, match=match):
        beta_for_survival(errors, target)
    with pytest.raises(ValueError, match="beta_max"):
        beta_for_survival(np.array([0.1, 0.2]), 0.5, beta_max=np.inf)


# --------------------------------------------------------------------------------------------
# diffuse and reflect_into_limits: bit for bit, the same random stream

LIMITS = np.array([[-1.0, 1.0], [0.0, 0.0], [-np.inf, 2.0], [-3.0, np.inf], [-np.inf, np.inf], [0.1, 0.3],
                   [-math.pi, math.pi], [-0.0, 0.5], [-0.5, -0.0]])


def _limits_for(dim: int) -> np.ndarray:
    return LIMITS[np.arange(dim) % len(LIMITS)]


@pytest.mark.parametrize("shape", [(100, 42), (500, 6), (1, 1), (37, 9)])
@pytest.mark.parametrize("with_limits", [False, True])
def test_diffuse_is_the_numpy_code_bit_for_bit(shape, with_limits):
    dim = shape[1]
    rng_data = np.random.default_rng(dim)
    limits = _limits_for(dim) if with_limits else None
    for scale in (0.05, 1.0, 30.0):  # inside, just outside, many periods outside
        particles = rng_data.uniform(-0.9, 0.9, shape)
        if with_limits:  # start inside (the filters' invariant), NaN for absent values
            particles = np.clip(particles, limits[:, 0], limits[:, 1])
        particles[rng_data.random(shape) < 0.05] = np.nan
        std = rng_data.uniform(0.0, scale, dim)
        std[rng_data.random(dim) < 0.3] = 0.0  # frozen parameters
        rng_old, rng_new = np.random.default_rng(42), np.random.default_rng(42)
        expected = _diffuse_reference(particles, std, rng_old, limits)
        got = diffuse(particles, std, rng_new, limits)
        assert np.array_equal(np.signbit(got), np.signbit(expected))  # signed zeros too
        assert np.array_equal(got, expected, equal_nan=True)
        assert rng_new.random() == rng_old.random()  # the stream continues identically


def test_diffuse_of_a_strided_view_is_the_numpy_code():
    """The contact proposal diffuses ``particles[:, :D]``, a non-contiguous view."""
    rng_data = np.random.default_rng(3)
    full = rng_data.uniform(-0.5, 0.5, (200, 11))
    limits = _limits_for(9)
    full[:, :9] = np.clip(full[:, :9], limits[:, 0], limits[:, 1])
    view = full[:, :9]
    assert not view.flags.c_contiguous
    std = rng_data.uniform(0.0, 2.0, 9)
    expected = _diffuse_reference(view, std, np.random.default_rng(1), limits)
    assert np.array_equal(diffuse(view, std, np.random.default_rng(1), limits), expected)


def test_reflect_into_limits_edge_values_are_the_numpy_code_bit_for_bit():
    """Folds landing exactly on a limit (where np.clip's signed-zero rule decides: clip(0.0, -0.0, .)
    is -0.0, max(0.0, -0.0) is 0.0), and +-inf values (np.clip keeps the fold's NaN)."""
    width = LIMITS[:, 1] - LIMITS[:, 0]
    edges = [LIMITS[:, 0] - 2.0 * width, LIMITS[:, 1] + 2.0 * width, LIMITS[:, 0] - 4.0 * width,
             np.full(len(LIMITS), -1.0), np.full(len(LIMITS), 1.0), np.full(len(LIMITS), np.inf),
             np.full(len(LIMITS), -np.inf), np.full(len(LIMITS), -0.0), np.full(len(LIMITS), 0.0)]
    values = np.nan_to_num(np.array(edges), nan=7.0, posinf=np.inf, neginf=-np.inf)
    with np.errstate(invalid="ignore"):
        expected = _reflect_reference(values, LIMITS)
    got = reflect_into_limits(values, LIMITS)
    assert np.array_equal(got, expected, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(expected))


@pytest.mark.parametrize("seed", range(4))
def test_reflect_into_limits_is_the_numpy_code_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    for scale in (0.05, 1.0, 30.0, 1e6):
        values = rng.normal(0.0, scale, (300, len(LIMITS)))
        values[rng.random(values.shape) < 0.05] = np.nan
        values[rng.random(values.shape) < 0.02] = 0.0
        values[rng.random(values.shape) < 0.02] = -0.0
        expected = _reflect_reference(values, LIMITS)
        got = reflect_into_limits(values, LIMITS)
        assert np.array_equal(got, expected, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(expected))


def test_anneal_with_limits_is_reproducible_and_inside():
    """anneal's loop calls the unchecked diffusion: its output still respects the limits."""
    limits = np.array([[-1.0, 1.0], [0.0, 2.0], [-np.inf, 0.5]])
    def errors(p):
        return np.sum((p - [0.9, 1.9, 0.4]) ** 2, axis=1)
    start = np.zeros((200, 3))
    std = np.array([0.5, 0.5, 0.5])
    a = anneal(start, std, errors, AnnealingSchedule(layers=5), np.random.default_rng(0), limits=limits)
    b = anneal(start, std, errors, AnnealingSchedule(layers=5), np.random.default_rng(0), limits=limits)
    assert np.array_equal(a.particles, b.particles)
    assert np.all((a.particles >= limits[:, 0]) & (a.particles <= limits[:, 1]))


# --------------------------------------------------------------------------------------------
# The compiled checks raise as the NumPy ones did


def _limits_error_reference(limits):
    if np.isnan(limits).any() or not (limits[:, 0] <= limits[:, 1]).all():
        return "limits must be [low, high] pairs with low <= high (no NaN)"
    if np.isposinf(limits[:, 0]).any() or np.isneginf(limits[:, 1]).any():
        return "limits: a lower bound of +inf or an upper bound of -inf leaves no room"
    return None


def _error_of(check, *args):
    try:
        check(*args)
    except ValueError as error:
        return str(error)
    return None


def test_compiled_checks_raise_as_the_numpy_checks():
    rng = np.random.default_rng(9)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, -1.0, 1.0])
    for _ in range(400):
        dim = int(rng.integers(1, 6))
        limits = np.sort(rng.normal(0.0, 1.0, (dim, 2)), axis=1)
        mask = rng.random(limits.shape) < 0.15
        limits[mask] = rng.choice(specials, int(mask.sum()))
        assert _error_of(_check_limits, limits, dim) == _limits_error_reference(limits)
        particles = rng.normal(0.0, 1.0, (3, dim))
        mask = rng.random(particles.shape) < 0.05
        particles[mask] = rng.choice(specials, int(mask.sum()))
        has_inf = bool(np.isinf(particles).any())
        assert _error_of(_check_particles, particles) == ("particles contain +-inf" if has_inf else None)
        std = np.abs(rng.normal(0.0, 1.0, dim))
        mask = rng.random(dim) < 0.1
        std[mask] = rng.choice(specials, int(mask.sum()))
        bad = not (np.isfinite(std).all() and (std >= 0).all())
        assert _error_of(_check_std, std, dim) == (f"std must be finite and >= 0, got {std.tolist()}" if bad else None)


def _weights_error_reference(weights):
    if np.isnan(weights).any():
        return "weights contain NaN"
    if np.isinf(weights).any():
        return "weights contain inf"
    if (weights < 0).any():
        return f"weights must be non-negative, got a minimum of {weights.min()!r}"
    if not weights.sum() > 0:
        return "weights are all zero"
    return None


def _errors_error_reference(errors):
    if np.isnan(errors).any():
        return "errors contain NaN"
    if np.isneginf(errors).any():
        return "errors contain -inf"
    return None


def test_compiled_weight_and_error_checks_raise_as_the_numpy_checks():
    rng = np.random.default_rng(10)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, -1.0, 1.0])
    for _ in range(600):
        values = rng.uniform(0.0, 1.0, int(rng.integers(1, 8)))
        mask = rng.random(values.size) < 0.2
        values[mask] = rng.choice(specials, int(mask.sum()))
        assert _error_of(apf._check_weights, values) == _weights_error_reference(values)
        assert _error_of(apf._check_errors, values, "errors") == _errors_error_reference(values)
        if _weights_error_reference(values) is None:
            assert np.array_equal(apf._check_weights(values), values / values.sum())


# --------------------------------------------------------------------------------------------
# Resampling: the compiled inverse CDF is NumPy's cumsum + searchsorted(side="right") + clip


def _inverse_cdf_reference(weights, positions):
    last = int(np.flatnonzero(weights > 0)[-1])
    indices = np.searchsorted(np.cumsum(weights), positions, side="right")
    return np.minimum(indices, last).astype(np.intp)


@pytest.mark.parametrize("size", (1, 2, 5, 100, 500, 2000))
def test_inverse_cdf_is_numpy_searchsorted_bit_for_bit(size):
    rng = np.random.default_rng(size)
    for _ in range(20):
        weights = rng.random(size) ** rng.uniform(0.5, 8.0)
        weights[rng.random(size) < 0.3] = 0.0  # zero weights, leading and trailing among them
        if rng.random() < 0.3:
            weights[-max(1, size // 4):] = 0.0
        if not weights.any():
            weights[rng.integers(size)] = 1.0
        weights = weights / weights.sum()
        cdf = np.cumsum(weights)
        positions = np.concatenate([
            rng.random(size),
            (rng.random() + np.arange(size)) / size,  # systematic
            cdf, np.nextafter(cdf, 0.0), np.nextafter(cdf, 2.0),  # on and beside every boundary
            [0.0, 1.0, np.nextafter(1.0, 0.0)],
        ])
        got = apf._inverse_cdf(weights, positions)
        assert got.dtype == np.intp
        assert np.array_equal(got, _inverse_cdf_reference(weights, positions))


@pytest.mark.parametrize("method", apf.RESAMPLERS)
def test_resamplers_draw_what_the_numpy_inverse_cdf_draws(method, monkeypatch):
    rng = np.random.default_rng(4)
    weights = rng.random(300) ** 3
    weights[::7] = 0.0
    expected = None
    for inverse in (_inverse_cdf_reference, apf._inverse_cdf):
        monkeypatch.setattr(apf, "_inverse_cdf", inverse)
        got = apf.get_resampler(method)(weights, np.random.default_rng(8))
        expected = got if expected is None else expected
    assert np.array_equal(got, expected)
