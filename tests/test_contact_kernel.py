"""Tests of hoitrack_cli.tracking.contact_kernel: the compiled constraint tests of the contact proposals.

The oracle is the NumPy form the kernel replaced in ``ConstrainedProposal._test``
(:func:`_numpy_tests` below, built from ``hand_stick_distances``, Eq. 4's capture,
``_contact_errors`` and ``stick_body_clearance``, which stay in :mod:`hoitrack_cli.tracking.contact`).

Tolerance
---------
Booleans (captured or not, ``ok_contact``, ``ok_clear``) must be equal. Floats (contact
coordinates, violation scores, clearances) must agree to 1e-9 mm: the coordinates are below
~3000 mm, where a float64 ulp is ~5e-13 mm, and each output is a few dozen operations, so two
correct evaluations in a different order differ by ~1e-11 mm at most; 1e-9 mm leaves a margin of
100 over that while any real error (a missing radius, a wrong clip, the wrong closest point) is
of the order of millimetres. The kernel follows NumPy's order of operations, so in practice the
results are bit-identical; the tests do not rely on it except at exact thresholds, which are
built from small integers so that every evaluation order is exact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import stick_through

from hoitrack_cli.core.geometry import axis_angle_to_matrix, make_transform
from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.body import body_model, standing_pose
from hoitrack_cli.models.kinematic import chain_kinematics, forward_kinematics
from hoitrack_cli.tracking.apf import diffuse
from hoitrack_cli.tracking.contact import (
    ARM_DOFS,
    PROJECTION_ITERATIONS,
    _capture,
    _contact_errors,
    _transition_held,
    constrained_proposal,
    contact_errors,
    hand_contact_points,
    hand_stick_distances,
    palm_arrays,
    project_onto_contacts,
    stick_body_clearance,
)
from hoitrack_cli.tracking.contact_kernel import (
    _part_clearance,
    chain_arrays,
    constraint_tests,
    reach_normal_equations,
)

EXACT_MM = 1e-9
GRASP = Path(__file__).resolve().parents[1] / "sample_data" / "grasp" / "groundtruth.h5"
LENGTH, RADIUS, T_E, TOLERANCE = 1200.0, 15.0, 100.0, 15.0


def _geometry(model):
    parts = model.rendered
    hands = np.array([list(parts).index(model.segment_index(f"{s}_hand")) for s in "lr"])
    return parts, model.cones[parts], hands


def _numpy_tests(model, transforms, stick, previous, held, capture, threshold=T_E, tolerance=TOLERANCE,
                 length=LENGTH, radius=RADIUS):
    """``ConstrainedProposal._test`` as it was in NumPy (the oracle), after the forward kinematics."""
    parts, cones, hands = _geometry(model)
    matrices = np.broadcast_to(stick, (transforms.shape[0], 4, 4))
    if capture:
        distance, coordinate = hand_stick_distances(model, transforms, matrices, length, radius)
        contact = _capture(previous, held, distance, coordinate, threshold, length / 2.0)
    else:
        contact = held
    errors = _contact_errors(model, transforms, contact, matrices, radius)
    excess = np.where(np.isnan(errors), -np.inf, errors - threshold)
    ok_contact = (excess < 0.0).all(axis=1)
    clearance = stick_body_clearance(transforms[:, parts], cones, matrices, length, radius)
    clearance[:, hands] = np.where(np.isnan(contact), clearance[:, hands], np.inf)
    deficit = -tolerance - clearance.min(axis=1)
    ok_clear = deficit <= 0.0
    score = np.maximum(excess, 0.0).sum(axis=1) + np.maximum(deficit, 0.0)
    return contact, ok_contact, ok_clear, score


def _kernel_tests(model, transforms, stick, previous, held, capture, threshold=T_E, tolerance=TOLERANCE,
                  length=LENGTH, radius=RADIUS):
    parts, cones, hands = _geometry(model)
    return constraint_tests(transforms, stick, previous, held, capture, threshold, length / 2.0, radius, tolerance,
                            palm_arrays(model), parts, cones, hands)


def _assert_same(kernel, oracle) -> None:
    contact, ok_contact, ok_clear, score = kernel
    np.testing.assert_array_equal(np.isnan(contact), np.isnan(oracle[0]))
    np.testing.assert_allclose(contact, oracle[0], rtol=0.0, atol=EXACT_MM)
    np.testing.assert_array_equal(ok_contact, oracle[1])
    np.testing.assert_array_equal(ok_clear, oracle[2])
    np.testing.assert_array_equal(np.isnan(score), np.isnan(oracle[3]))
    np.testing.assert_allclose(score, oracle[3], rtol=0.0, atol=EXACT_MM)


@pytest.fixture(scope="module")
def model():
    return body_model()


def _random_case(model, seed: int, n: int = 400):
    """Poses scattered around standing (so hands land near and far from the stick), a stick
    through the zero pose's right hand at a random angle, and contact states of every kind:
    free, held, let go (NaN in ``held`` only), slid."""
    rng = np.random.default_rng(seed)
    pose = standing_pose(model)
    std = np.full(model.n_params, 0.35)
    std[:3] = 60.0
    poses = diffuse(np.repeat(pose[None], n, axis=0), std, rng, model.limits)
    hand = hand_contact_points(model, forward_kinematics(model, pose[None]), "r", RADIUS)[0][0]
    stick = stick_through(hand + rng.normal(0.0, 30.0, 3), rng.normal(size=3), rng.uniform(-500.0, 500.0))
    previous = rng.uniform(-LENGTH / 2, LENGTH / 2, (n, 2))
    previous[rng.random((n, 2)) < 0.5] = np.nan
    held = _transition_held(previous, rng, 0.2, 10.0, LENGTH / 2)
    return forward_kinematics(model, poses), stick, previous, held


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("capture", [True, False])
def test_kernel_matches_numpy_on_random_poses_and_sticks(model, seed, capture) -> None:
    transforms, stick, previous, held = _random_case(model, seed)
    oracle = _numpy_tests(model, transforms, stick, previous, held if capture else previous, capture)
    _assert_same(_kernel_tests(model, transforms, stick, previous, held if capture else previous, capture), oracle)
    # the case has teeth: every outcome occurs
    contact, ok_contact, ok_clear, _ = oracle
    assert 0 < ok_contact.sum() < ok_contact.size and 0 < ok_clear.sum() < ok_clear.size
    if capture:
        free = np.isnan(previous)
        assert 0 < (free & ~np.isnan(contact)).sum() < free.sum()  # some free hands captured, not all
        assert (~free & np.isnan(contact)).any()  # some held hands let go and stay free


def test_kernel_matches_numpy_on_the_grasp_truth_diffused() -> None:
    """The proposal's own situation: the truth's state of the grasp (both hands on a real stick
    from frame 10) with twice a walking std; subject dimensions, so a non-default palm site."""
    truth = read_groundtruth(GRASP)
    model = body_model(yaml.safe_load(truth.attrs["subject"]))
    length, radius = float(truth.attrs["stick_length_mm"]), float(truth.attrs["stick_radius_mm"])
    rng = np.random.default_rng(5)
    std = np.full(model.n_params, np.deg2rad(4.0))
    std[:3] = 40.0
    for frame in (5, 9, 20):
        n = 300
        poses = diffuse(np.repeat(truth.human_pose[frame][None], n, axis=0), std, rng, model.limits)
        previous = np.repeat(truth.contact[frame - 1][None], n, axis=0)
        held = _transition_held(previous, rng, 0.1, 10.0, length / 2)
        transforms = forward_kinematics(model, poses)
        for capture, states in ((True, held), (False, previous)):
            args = (model, transforms, truth.object_matrix[frame], previous, states, capture)
            oracle = _numpy_tests(*args, length=length, radius=radius)
            _assert_same(_kernel_tests(*args, length=length, radius=radius), oracle)
            assert 0 < oracle[1].sum() < n  # some draws break Eq. 6, some keep it


def test_hand_at_and_beyond_a_stick_end(model) -> None:
    """The right hand's contact point exactly at the stick's end, and 50 mm beyond it on the
    axis line: the closest coordinate is clipped to L/2, the distance is to the end."""
    pose = standing_pose(model)[None]
    transforms = forward_kinematics(model, pose)
    point = hand_contact_points(model, transforms, "r", RADIUS)[0][0]
    free = np.full((1, 2), np.nan)
    for beyond in (0.0, 50.0):
        stick = stick_through(point, [0.3, -1.0, 0.2], LENGTH / 2 + beyond)
        contact, ok_contact, ok_clear, score = _kernel_tests(model, transforms, stick, free, free, True)
        _assert_same((contact, ok_contact, ok_clear, score), _numpy_tests(model, transforms, stick, free, free, True))
        if beyond > 0.0:
            assert contact[0, 1] == LENGTH / 2  # captured at the end, clipped exactly
        else:  # at the end, to round-off (the stick's frame is rotated)
            assert abs(contact[0, 1] - LENGTH / 2) < EXACT_MM
        distance, _ = hand_stick_distances(model, transforms, stick, LENGTH, RADIUS)
        assert distance[0, 1] == pytest.approx(beyond, abs=1e-6)
    # beyond the end by more than T_E: not captured
    stick = stick_through(point, [0.3, -1.0, 0.2], LENGTH / 2 + 1.5 * T_E)
    contact, *_ = _kernel_tests(model, transforms, stick, free, free, True)
    assert np.isnan(contact[0, 1])


def test_capture_only_at_layer_0_and_only_for_hands_free_before(model) -> None:
    """A right hand at the stick: captured at layer 0 when it was free; kept NaN when it let go
    this frame (Eq. 4's branches are exclusive) and at layers >= 1."""
    pose = standing_pose(model)[None]
    transforms = forward_kinematics(model, pose)
    point = hand_contact_points(model, transforms, "r", RADIUS)[0][0]
    stick = stick_through(point, [1.0, 0.0, 0.3], 120.0)  # forwards: far from the left hand
    free = np.full((1, 2), np.nan)
    let_go = np.array([[np.nan, 40.0]])  # held before, NaN after the transition
    cases = [(free, free, True, 120.0), (let_go, free, True, np.nan), (free, free, False, np.nan)]
    for previous, held, capture, expected in cases:
        kernel = _kernel_tests(model, transforms, stick, previous, held, capture)
        _assert_same(kernel, _numpy_tests(model, transforms, stick, previous, held, capture))
        np.testing.assert_allclose(kernel[0][0, 1], expected, atol=1e-6)
        assert np.isnan(kernel[0][0, 0])


def test_held_hands_and_only_they_are_exempt_from_the_clearance(model) -> None:
    """A stick whose axis runs along the right hand's own axis: the right hand's cone is
    interpenetrated. Held (E = ~ the palm offset < T_E): accepted; free, or only the left hand
    held: rejected."""
    pose = standing_pose(model)[None]
    transforms = forward_kinematics(model, pose)
    hand = transforms[0, model.segment_index("r_hand")]
    stick = stick_through(hand[:3, 3] + 0.5 * model.lengths[model.segment_index("r_hand")] * hand[:3, 2],
                           hand[:3, 0], 0.0)
    both_free = np.full((1, 2), np.nan)
    right_held = np.array([[np.nan, 0.0]])
    left_held = np.array([[0.0, np.nan]])
    outcomes = {}
    for name, states in (("free", both_free), ("right", right_held), ("left", left_held)):
        kernel = _kernel_tests(model, transforms, stick, states, states, False, threshold=1e4)
        _assert_same(kernel, _numpy_tests(model, transforms, stick, states, states, False, threshold=1e4))
        outcomes[name] = bool(kernel[2][0])
    assert outcomes == {"free": False, "right": True, "left": False}


def test_nan_poses_fail_the_clearance_and_score_nan(model) -> None:
    transforms = forward_kinematics(model, standing_pose(model)[None].repeat(3, axis=0))
    transforms[1] = np.nan
    stick = stick_through([0.0, 600.0, 1000.0], [0.0, 0.0, 1.0], 0.0)
    states = np.array([[np.nan, np.nan], [np.nan, 30.0], [np.nan, np.nan]])
    for capture in (True, False):
        kernel = _kernel_tests(model, transforms, stick, states, states, capture)
        _assert_same(kernel, _numpy_tests(model, transforms, stick, states, states, capture))
        assert not kernel[2][1] and np.isnan(kernel[3][1]) and kernel[2][0]


def _integer_scene(left=(100.0, -50.0, -50.0), right=(-60.0, -50.0, 330.0), part=(110.0, 0.0, 0.0)):
    """Three parts in exact arithmetic: two hands (identity rotation, palm site (0, 30, 50), normal
    +y, stick radius 20, so contact point = origin + (0, 50, 50)), a cylinder r = 100 along world
    x from ``part``, and the stick along world z through the origin (L = 1200). Default: the left
    hand's contact point (100, 0, 0) is exactly 100 mm from the axis; the right hand's (-60, 0,
    380) exactly 100 mm from the axis point z = 300; the cylinder's clearance exactly -10 mm."""
    transforms = np.tile(np.eye(4), (1, 3, 1, 1))
    transforms[0, 0, :3, 3] = left
    transforms[0, 1, :3, 3] = right
    transforms[0, 2, :3, :3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]  # local z -> world x
    transforms[0, 2, :3, 3] = part
    palms = (np.array([0, 1]), np.array([[0.0, 30.0, 50.0]] * 2), np.array([[0.0, 1.0, 0.0]] * 2))
    cones = np.array([[0.0, 100.0, 10.0, 10.0], [0.0, 100.0, 10.0, 10.0], [0.0, 400.0, 100.0, 100.0]])
    return transforms, palms, cones


def _integer_tests(threshold, tolerance, states=((np.nan, 300.0),)):
    transforms, palms, cones = _integer_scene()
    states = np.array(states)
    return constraint_tests(transforms, np.eye(4), states, states, True, threshold, 600.0, 20.0, tolerance, palms,
                            np.arange(3), cones, np.array([0, 1]))


def test_thresholds_exactly_strict_and_inclusive() -> None:
    """Capture needs distance < T_E and Eq. 6 E < T_E (strict); the clearance passes at deficit
    <= 0 (inclusive). At exactly T_E: no capture, Eq. 6 fails (with score 0: excess = 0); one ulp
    above T_E both pass. Clearance exactly -tolerance passes; one ulp less tolerance fails."""
    contact, ok_contact, ok_clear, score = _integer_tests(T_E, 10.0)
    assert np.isnan(contact[0, 0]) and contact[0, 1] == 300.0
    assert not ok_contact[0] and ok_clear[0] and score[0] == 0.0
    contact, ok_contact, ok_clear, score = _integer_tests(np.nextafter(T_E, np.inf), 10.0)
    assert contact[0, 0] == 0.0 and ok_contact[0] and ok_clear[0] and score[0] == 0.0
    contact, ok_contact, ok_clear, score = _integer_tests(np.nextafter(T_E, np.inf), np.nextafter(10.0, 0.0))
    assert ok_contact[0] and not ok_clear[0] and 0.0 < score[0] < 1e-12


def test_hand_exactly_at_the_stick_end_and_beyond_in_exact_arithmetic() -> None:
    """The left hand's contact point exactly at the stick's end (0, 0, 600): captured at L/2 with
    E = 0; 100 mm beyond it on the axis line: clipped to L/2, distance exactly 100 (captured one
    ulp above T_E = 100, not at it)."""
    for z, threshold, expected in ((550.0, T_E, 600.0), (650.0, T_E, np.nan), (650.0, np.nextafter(T_E, np.inf), 600.0)):
        transforms, palms, cones = _integer_scene(left=(0.0, -50.0, z))
        states = np.array([[np.nan, np.nan]])
        contact, ok_contact, _, _ = constraint_tests(transforms, np.eye(4), states, states, True, threshold, 600.0,
                                                     20.0, 10.0, palms, np.arange(3), cones, np.array([0, 1]))
        np.testing.assert_array_equal(contact[0, 0], expected)
        assert ok_contact[0]  # a captured hand has E = distance < T_E by construction


def test_part_clearance_matches_numpy_with_parallel_and_clipped_segments() -> None:
    """``_part_clearance`` against ``stick_body_clearance`` per part: random frames and sticks,
    then exactly parallel, antiparallel and nearly parallel sticks (overlapping along the axis
    and beyond either end), and sticks whose closest points clip at the ends (t < 0, t > 1)."""
    rng = np.random.default_rng(11)
    cone = np.array([-30.0, 350.0, 60.0, 40.0])
    cases = []
    for _ in range(200):
        frame = make_transform(axis_angle_to_matrix(rng.normal(size=3)), rng.uniform(-500.0, 500.0, 3))
        cases.append((frame, stick_through(rng.uniform(-800.0, 800.0, 3), rng.normal(size=3), 0.0)))
    frame = make_transform(axis_angle_to_matrix(np.array([0.4, -0.3, 0.9])), np.array([100.0, -200.0, 50.0]))
    for sign in (1.0, -1.0):
        for along in (-900.0, 0.0, 160.0, 1200.0):  # before, overlapping, beyond the far end
            for tilt in (0.0, 1e-9, 1e-6, 1e-3):
                direction = sign * frame[:3, 2] + tilt * frame[:3, 0]
                centre = frame[:3, 3] + along * frame[:3, 2] + 120.0 * frame[:3, 1]
                cases.append((frame, stick_through(centre, direction, 0.0)))
    frames = np.stack([f for f, _ in cases])
    sticks = np.stack([s for _, s in cases])
    expected = stick_body_clearance(frames[:, None], cone[None], sticks, LENGTH, RADIUS)[:, 0]
    got = np.empty(len(cases))
    for i, stick in enumerate(sticks):
        half = stick[:3, 2] * (LENGTH / 2)
        got[i] = _part_clearance(frames[i], cone, stick[:3, 3] - half, stick[:3, 3] + half, RADIUS)
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=EXACT_MM)
    assert expected.min() < 0.0 < expected.max()


def test_zero_length_part_raises_like_segment_distances(model) -> None:
    transforms = forward_kinematics(model, standing_pose(model)[None])
    parts, cones, hands = _geometry(model)
    cones = cones.copy()
    cones[0, 1] = cones[0, 0]
    stick = stick_through([0.0, 600.0, 1000.0], [0.0, 0.0, 1.0], 0.0)
    states = np.full((1, 2), np.nan)
    with pytest.raises(ValueError, match="non-zero length"):
        stick_body_clearance(transforms[:, parts], cones, stick[None], LENGTH, RADIUS)
    with pytest.raises(ValueError, match="non-zero length"):
        constraint_tests(transforms, stick, states, states, False, T_E, LENGTH / 2, RADIUS, TOLERANCE,
                         palm_arrays(model), parts, cones, hands)


def test_the_proposal_gives_what_the_numpy_tests_give() -> None:
    """The whole rejection sampler on the grasp, layers 0-2, with the kernel and with the NumPy
    tests put in its place: the same particles (to 1e-9 mm) and the same rejection counts."""
    truth = read_groundtruth(GRASP)
    model = body_model(yaml.safe_load(truth.attrs["subject"]))
    length, radius = float(truth.attrs["stick_length_mm"]), float(truth.attrs["stick_radius_mm"])
    std = np.full(model.n_params + 2, np.deg2rad(3.0))
    std[:3] = 30.0
    start = np.repeat(np.append(truth.human_pose[9], truth.contact[9])[None], 80, axis=0)
    runs = []
    for use_numpy in (False, True):
        propose = constrained_proposal(model, truth.object_matrix[10], length, radius, threshold_mm=60.0,
                                       p_letgo=0.1, max_tries=20)
        if use_numpy:
            def numpy_test(body, previous, held, layer, propose=propose):
                return _numpy_tests(model, forward_kinematics(model, body), propose.stick_matrix, previous, held,
                                    layer == 0, threshold=60.0, length=length, radius=radius)
            propose._test = numpy_test
        rng = np.random.default_rng(2)
        outs = [propose(start, std, rng, layer) for layer in range(3)]
        runs.append((outs, [(e.draws, e.rejected, e.rejected_contact, e.rejected_penetration, e.at_bound, e.captured,
                             e.let_go) for e in propose.stats.layers]))
    (kernel_outs, kernel_stats), (numpy_outs, numpy_stats) = runs
    assert kernel_stats == numpy_stats
    assert sum(entry[1] for entry in kernel_stats) > 50  # rejections happened: the tests decided something
    for got, expected in zip(kernel_outs, numpy_outs):
        np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=EXACT_MM)


# --------------------------------------------------------------------------------------------
# Eq. 5's K: the normal equations of the Gauss-Newton projection (contact._reach)


def _numpy_normal_equations(model, poses, dofs, held, targets, radius, scale, eps=1e-4, damping=1.0):
    """One iteration of ``contact._reach`` as it was in NumPy, up to its solve (the oracle)."""
    n, k = poses.shape[0], dofs.size
    hands = [model.segment_index(f"{side}_hand") for side in "lr"]
    weight = held[:, :, None].astype(np.float64)
    probes = np.repeat(poses[:, None], k + 1, axis=1)
    probes[:, np.arange(1, k + 1), dofs] += eps * scale
    transforms = chain_kinematics(model, probes.reshape(-1, poses.shape[1]), hands)
    points = np.stack([hand_contact_points(model, transforms, side, radius)[0] for side in "lr"], axis=1)
    points = points.reshape(n, k + 1, 2, 3) * weight[:, None]
    residual = (points[:, 0] - targets * weight).reshape(n, 6)
    jac = ((points[:, 1:] - points[:, :1]) / eps).reshape(n, k, 6).transpose(0, 2, 1)
    normal = np.einsum("nik,nil->nkl", jac, jac) + damping * np.eye(k)
    return normal, -np.einsum("nik,ni->nk", jac, residual)


def _numpy_reach(model, poses, dofs, held, targets, radius, limits, scale, iterations):
    """``contact._reach`` as it was in NumPy."""
    for _ in range(iterations):
        normal, rhs = _numpy_normal_equations(model, poses, dofs, held, targets, radius, scale)
        step = np.linalg.solve(normal, rhs[..., None])[..., 0]
        poses = poses.copy()
        poses[:, dofs] = np.clip(poses[:, dofs] + step * scale, limits[dofs, 0], limits[dofs, 1])
    return poses


def _projection_case(seed: int, n: int = 120):
    """The grasp truth at frame 14 (both hands on the stick), diffused with three walking stds,
    to be moved onto frame 15's stick; a fifth of the hands let go (free: weight 0)."""
    truth = read_groundtruth(GRASP)
    model = body_model(yaml.safe_load(truth.attrs["subject"]))
    radius = float(truth.attrs["stick_radius_mm"])
    rng = np.random.default_rng(seed)
    std = np.full(model.n_params, np.deg2rad(2.0))
    std[:3] = 20.0
    poses = diffuse(np.repeat(truth.human_pose[14][None], n, axis=0), 3.0 * std, rng, model.limits)
    contact = np.repeat(truth.contact[14][None], n, axis=0)
    contact[rng.random(contact.shape) < 0.2] = np.nan
    return model, poses, contact, truth.object_matrix[15], radius, std


def _arm_dofs(model, std):
    dofs = np.array([model.param_names.index(f"{side}_{name}") for side in "lr" for name in ARM_DOFS])
    return dofs[std[dofs] > 0]


@pytest.mark.parametrize("seed", range(3))
def test_normal_equations_match_numpy(seed) -> None:
    """Tolerance: each entry is a sum of six products of Jacobian entries (~1e2 mm per std) made
    by the same operations; summed in another order it would move by a few ulps of the largest
    entry, so 1e-12 of the largest entry (per pose) separates round-off from any real error."""
    model, poses, contact, stick, radius, std = _projection_case(seed)
    dofs = _arm_dofs(model, std)
    held = ~np.isnan(contact)
    coordinate = np.where(held, contact, 0.0)
    targets = stick[:3, 3] + stick[:3, 2] * coordinate[..., None]  # (N, 2, 3)
    hands = [model.segment_index(f"{side}_hand") for side in "lr"]
    normal, rhs = reach_normal_equations(poses, dofs, held, targets, radius, std[dofs], 1e-4, 1.0, palm_arrays(model),
                                         chain_arrays(model, hands))
    expected_normal, expected_rhs = _numpy_normal_equations(model, poses, dofs, held, targets, radius, std[dofs])
    for got, expected in ((normal, expected_normal), (rhs, expected_rhs)):
        scale = np.abs(expected).reshape(expected.shape[0], -1).max(axis=1)
        bound = 1e-12 * scale.reshape((-1,) + (1,) * (expected.ndim - 1))
        assert np.all(np.abs(got - expected) <= bound)
        assert np.all(scale[held.any(axis=1)] > 1.0)  # real equations wherever a hand is held
    assert (~held).any(axis=1).any() and held.all(axis=1).any()  # free hands (weight 0) and both held occur


def test_projection_matches_the_numpy_gauss_newton() -> None:
    """``project_onto_contacts`` (three iterations) against the NumPy iterations. Tolerance:
    the forward-difference Jacobian (probes 1e-4 std apart) divides the points' round-off by 1e-4,
    so a change of 1e-14 rad in one iteration's pose becomes ~1e-10 after the next (measured with
    a different solve: 1e-8 after three); 1e-6 rad or mm is far below any effect and far above
    that, while a wrong probe step, damping, weighting or clipping moves poses by 1e-3 or more."""
    model, poses, contact, stick, radius, std = _projection_case(7)
    got = project_onto_contacts(model, poses, contact, stick, radius, model.limits, std)
    held = ~np.isnan(contact)
    rows = np.flatnonzero(held.any(axis=1))
    coordinate = np.where(held[rows], contact[rows], 0.0)
    targets = stick[:3, 3] + stick[:3, 2] * coordinate[..., None]
    expected = poses.copy()
    expected[rows] = _numpy_reach(model, poses[rows], _arm_dofs(model, std), held[rows], targets, radius,
                                  model.limits, std[_arm_dofs(model, std)], PROJECTION_ITERATIONS)
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-6)
    assert np.abs(expected - poses).max() > 0.05  # the projection moved the arms (rad)
    # and it brought the held hands onto the stick
    errors = contact_errors(model, got, contact, stick, radius)
    before = contact_errors(model, poses, contact, stick, radius)
    assert np.nanmedian(errors) < 0.2 * np.nanmedian(before)
