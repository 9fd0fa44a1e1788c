"""The pipeline's fast paths (issue 17) give bit for bit what the plain forms they replaced give.

Each plain form is kept here as the oracle, as tests/test_kinematic.py keeps the NumPy forward
kinematics: a tracking run's numbers for a seed must not move when the code gets faster.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import chain_kinematics, forward_kinematics, joint_positions
from hoitrack_cli.tracking.apf import (
    beta_for_survival,
    reflect_into_limits,
    survival_rate,
)
from hoitrack_cli.tracking.contact import (
    _site_point,
    hand_contact_points,
    palm_geometry,
)


def _reflect_per_column(values: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """The column-by-column reflection that ``reflect_into_limits`` vectorised."""
    out = values.copy()
    for d, (low, high) in enumerate(limits):
        x = values[:, d]
        outside = (x < low) | (x > high)
        if not outside.any():
            continue
        far = x[outside]
        if low == high:
            folded = np.full(far.shape, low)
        elif math.isfinite(low) and math.isfinite(high):
            width = high - low
            offset = np.mod(far - low, 2.0 * width)
            folded = low + np.where(offset > width, 2.0 * width - offset, offset)
        elif math.isfinite(low):
            folded = 2.0 * low - far
        else:
            folded = 2.0 * high - far
        column = x.copy()
        column[outside] = np.clip(folded, low, high)
        out[:, d] = column
    return out


def _survival_plain(errors: np.ndarray, beta: float) -> float:
    """Eq. 3's weights normalised twice, then ESS / P, with every temporary (the old curve)."""
    finite = np.isfinite(errors)
    if not finite.any():
        return 1.0
    log_weights = np.full(errors.shape, -np.inf)
    log_weights[finite] = -float(beta) * errors[finite]
    weights = np.exp(log_weights - log_weights.max())
    weights = weights / weights.sum()
    weights = weights / weights.sum()
    return float(1.0 / np.sum(weights * weights)) / errors.size


LIMITS = np.array([[-1.0, 1.0], [0.0, 0.0], [-np.inf, 2.0], [-3.0, np.inf], [-np.inf, np.inf], [0.1, 0.3],
                   [-math.pi, math.pi]])


@pytest.mark.parametrize("seed", range(5))
def test_reflection_of_every_limit_kind_matches_the_per_column_form(seed):
    rng = np.random.default_rng(seed)
    for scale in (0.05, 1.0, 30.0):  # inside, just outside, many periods outside
        values = rng.normal(0.0, scale, (200, len(LIMITS)))
        values[rng.random(values.shape) < 0.05] = np.nan
        got = reflect_into_limits(values, LIMITS)
        assert np.array_equal(got, _reflect_per_column(values, LIMITS), equal_nan=True)
        inside = ~np.isnan(values)
        assert np.all((got[inside] >= np.broadcast_to(LIMITS[:, 0], values.shape)[inside])
                      & (got[inside] <= np.broadcast_to(LIMITS[:, 1], values.shape)[inside]))


def test_reflection_leaves_values_inside_untouched_and_warns_nothing():
    values = np.array([[0.5, 0.0, 1.0, 0.0, 7.0, 0.2, 3.0]])
    with np.errstate(all="raise"):
        assert np.array_equal(reflect_into_limits(values, LIMITS), values)
        reflect_into_limits(values + 100.0, LIMITS)  # the zero-width column must not divide by 0


@pytest.mark.parametrize("seed", range(4))
def test_survival_curve_matches_the_plain_weights(seed):
    rng = np.random.default_rng(seed)
    for size in (1, 7, 100, 500):
        errors = rng.uniform(0.0, 1.0, size) ** rng.uniform(0.3, 4.0)
        variants = [errors, np.full(size, errors[0])]
        with_impossible = errors.copy()
        with_impossible[rng.random(size) < 0.2] = np.inf
        variants += [with_impossible, np.full(size, np.inf)]
        for e in variants:
            for beta in (0.0, 1e-3, 0.7, 12.5, 300.0, 1e6):
                assert survival_rate(e, beta) == _survival_plain(e, beta)


def test_bisection_returns_the_beta_of_the_plain_curve():
    """beta_for_survival on the fast curve ends where a bisection on the plain one ends."""
    rng = np.random.default_rng(3)
    errors = rng.uniform(0.2, 0.7, 100)
    beta = beta_for_survival(errors, 0.5)
    assert abs(_survival_plain(errors, beta) - 0.5) < 1e-9
    assert _survival_plain(errors, beta) == survival_rate(errors, beta)


def test_one_site_is_joint_positions_row_bit_for_bit():
    model = body_model()
    rng = np.random.default_rng(0)
    low, high = model.limits[:, 0], model.limits[:, 1]
    params = rng.uniform(np.maximum(low, -3.0), np.minimum(high, 3.0), (500, model.n_params))
    params[:, :3] = rng.uniform(-1000.0, 1000.0, (500, 3))
    transforms = forward_kinematics(model, params)
    rows = joint_positions(model, transforms)
    for site in range(len(model.site_names)):
        assert np.array_equal(_site_point(model, transforms, site), rows[:, model.n_segments + site])
    for side in ("l", "r"):  # and the contact point built on it, against the full-table form
        segment, row, normal = palm_geometry(model, side)
        expected = rows[:, row] + 40.0 * (transforms[:, segment, :3, :3] @ normal)
        assert np.array_equal(hand_contact_points(model, transforms, side, 40.0)[0], expected)
        # a subset of rows gives those rows' points exactly (the contact errors index after)
        subset = rng.random(500) < 0.3
        assert np.array_equal(hand_contact_points(model, transforms[subset], side, 40.0)[0],
                              hand_contact_points(model, transforms, side, 40.0)[0][subset])


def test_chain_kinematics_is_forward_kinematics_along_the_chain():
    model = body_model()
    rng = np.random.default_rng(1)
    low, high = model.limits[:, 0], model.limits[:, 1]
    params = rng.uniform(np.maximum(low, -3.0), np.minimum(high, 3.0), (300, model.n_params))
    params[:, :3] = rng.uniform(-1000.0, 1000.0, (300, 3))
    full = forward_kinematics(model, params)
    hands = [model.segment_index("l_hand"), model.segment_index("r_hand")]
    chain = chain_kinematics(model, params, hands)
    on_chain = set()
    for j in hands:
        while j >= 0:
            on_chain.add(j)
            j = int(model.parents[j])
    assert 2 < len(on_chain) < model.n_segments  # a real chain, not the whole tree
    for j in range(model.n_segments):
        if j in on_chain:
            assert np.array_equal(chain[:, j], full[:, j]), model.segment_names[j]
        else:
            assert not chain[:, j].any()
    for side in ("l", "r"):  # what the contact projection reads off it
        assert np.array_equal(hand_contact_points(model, chain, side, 40.0)[0],
                              hand_contact_points(model, full, side, 40.0)[0])
