"""Tests of the contact states (Eq. 4), the Eq. 6 errors and the constrained proposal (Eq. 5-6).

Statistical tests use fixed seeds and bounds of about 5 standard errors of the estimate, given
in each test: they fail with probability ~1e-6 for a correct implementation and by a wide
margin for a wrong one (a let-go rate of 0.1 or 0.3 instead of 0.2, a slide std of 5 or 20 mm
instead of 10). Geometry built from the synthetic ``grasp`` capture's ground truth (the true
subject's dimensions are stored with it) holds the stick to ~1e-10 mm, so "in contact" means
E < 1 mm there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import stick_through

from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.body import body_model, standing_pose
from hoitrack_cli.models.kinematic import forward_kinematics, joint_positions
from hoitrack_cli.tracking.apf import AnnealingSchedule, anneal, diffuse
from hoitrack_cli.tracking.contact import (
    PENETRATION_TOLERANCE_MM,
    ConstrainedProposal,
    constrained_proposal,
    contact_errors,
    contact_probability,
    hand_contact_points,
    hand_stick_distances,
    palm_geometry,
    propagate_contacts,
    stick_axis_points,
    stick_body_clearance,
)

GRASP = Path(__file__).resolve().parents[1] / "sample_data" / "grasp" / "groundtruth.h5"
HALF = 600.0  # half the 1200 mm stick
T_E = 100.0  # the paper's threshold
N_STAT = 20000
D = 40


def _walk_std() -> np.ndarray:
    """A walking-like Eq. 2 std (mm, rad per frame at 30 fps; the learned walk model's scale)."""
    std = np.full(D + 2, np.deg2rad(2.0))
    std[:3] = [20.0, 20.0, 4.0]
    std[3:6] = np.deg2rad(1.0)
    std[D:] = 0.0
    return std


@pytest.fixture(scope="module")
def grasp():
    truth = read_groundtruth(GRASP)
    model = body_model(yaml.safe_load(truth.attrs["subject"]))
    return {
        "model": model,
        "poses": truth.human_pose,
        "contact": truth.contact,
        "matrix": truth.object_matrix,
        "length": float(truth.attrs["stick_length_mm"]),
        "radius": float(truth.attrs["stick_radius_mm"]),
    }


def _state(grasp, frame: int, n: int, contact=None) -> np.ndarray:
    """n copies of the truth's state (body + lambda, rho) at ``frame``, shape (n, D + 2)."""
    contact = grasp["contact"][frame] if contact is None else contact
    return np.repeat(np.append(grasp["poses"][frame], contact)[None], n, axis=0)


def _proposal(grasp, frame: int, **kwargs) -> ConstrainedProposal:
    return constrained_proposal(grasp["model"], grasp["matrix"][frame], grasp["length"], grasp["radius"], **kwargs)


def _violations(grasp, particles, frame, threshold, tolerance):
    """Eq. 6 errors (P, 2) and the smallest clearance over parts but held hands (P,)."""
    model = grasp["model"]
    errors = contact_errors(model, particles[:, :D], particles[:, D:], grasp["matrix"][frame], grasp["radius"])
    transforms = forward_kinematics(model, particles[:, :D])
    matrices = np.broadcast_to(grasp["matrix"][frame], (particles.shape[0], 4, 4))
    clearance = stick_body_clearance(transforms[:, model.rendered], model.cones[model.rendered], matrices,
                                     grasp["length"], grasp["radius"])
    for k, side in enumerate("lr"):
        column = list(model.rendered).index(model.segment_index(f"{side}_hand"))
        clearance[~np.isnan(particles[:, D + k]), column] = np.inf
    return errors, clearance.min(axis=1)


# --------------------------------------------------------------------------------------------
# propagate_contacts (Eq. 4)


def _propagate(contact, distance=None, coordinate=None, seed=0, p_letgo=0.01, sigma=10.0):
    contact = np.asarray(contact, dtype=np.float64)
    distance = np.full(contact.shape, 1e4) if distance is None else np.asarray(distance, dtype=np.float64)
    coordinate = np.zeros(contact.shape) if coordinate is None else np.asarray(coordinate, dtype=np.float64)
    return propagate_contacts(contact, distance, coordinate, np.random.default_rng(seed), p_letgo, T_E, sigma, HALF)


def test_capture_below_the_threshold_and_not_at_or_above() -> None:
    distance = np.array([[0.0, 50.0], [99.999, 100.0], [100.001, 1e4]])
    coordinate = np.array([[-120.0, 35.0], [410.0, -7.0], [1.0, 2.0]])
    out = _propagate(np.full((3, 2), np.nan), distance, coordinate, p_letgo=1.0)  # p_letgo: no say when free
    np.testing.assert_array_equal(out[0], [-120.0, 35.0])
    assert out[1, 0] == 410.0
    assert np.isnan(out[1, 1]) and np.isnan(out[2]).all()  # 100 mm exactly is not "< T_E"


def test_capture_coordinate_is_clipped_to_the_stick() -> None:
    out = _propagate(np.full((1, 2), np.nan), np.zeros((1, 2)), np.array([[700.0, -650.0]]))
    np.testing.assert_array_equal(out, [[HALF, -HALF]])


def test_free_hands_far_from_the_stick_stay_free() -> None:
    rng = np.random.default_rng(5)
    distance = rng.uniform(T_E, 5e3, (5000, 2))
    for p_letgo in (0.0, 0.5, 1.0):
        out = _propagate(np.full((5000, 2), np.nan), distance, rng.uniform(-HALF, HALF, (5000, 2)), p_letgo=p_letgo)
        assert np.isnan(out).all()


def test_let_go_frequency_is_p_letgo() -> None:
    # 2 N = 40000 Bernoulli(0.2) draws: standard error sqrt(0.2 * 0.8 / 40000) = 0.002; per hand
    # 0.0028. Bounds of 0.01 and 0.014 are 5 standard errors.
    out = _propagate(np.zeros((N_STAT, 2)), p_letgo=0.2, seed=11)
    released = np.isnan(out)
    assert abs(released.mean() - 0.2) < 0.01
    assert np.all(np.abs(released.mean(axis=0) - 0.2) < 0.014)
    # the two hands let go independently: both at once ~ 0.04 (standard error 0.0014)
    assert abs((released[:, 0] & released[:, 1]).mean() - 0.04) < 0.007


def test_let_go_never_with_p_zero_and_always_with_p_one() -> None:
    # held hands far from the stick are not tested for distance (Eq. 4's else branch)
    held = np.full((N_STAT, 2), 100.0)
    assert not np.isnan(_propagate(held, p_letgo=0.0)).any()
    assert np.isnan(_propagate(held, p_letgo=1.0, distance=np.zeros((N_STAT, 2)))).all()  # no recapture


def test_slide_std_and_mean() -> None:
    # N normal samples: std of the sample std ~ sigma / sqrt(2 N) = 0.05 mm; mean sigma / sqrt(N)
    # = 0.07 mm. Bounds 0.25 mm and 0.35 mm are 5 standard errors.
    start = np.tile([100.0, -250.0], (N_STAT, 1))
    out = _propagate(start, p_letgo=0.0, sigma=10.0, seed=3)
    steps = out - start
    assert np.all(np.abs(steps.std(axis=0) - 10.0) < 0.25)
    assert np.all(np.abs(steps.mean(axis=0)) < 0.35)
    # the hands slide independently
    assert abs(np.corrcoef(steps.T)[0, 1]) < 5 / np.sqrt(N_STAT)
    # sigma = 0 keeps the contact point exactly
    np.testing.assert_array_equal(_propagate(start[:10], p_letgo=0.0, sigma=0.0), start[:10])


def test_slide_is_clipped_at_the_stick_ends() -> None:
    # 5 mm from an end with sigma 10: P(N(0, 10) > 5) = 0.3085 of the draws stop exactly at the
    # end (standard error 0.0033; bound 0.017 = 5 of them); none goes beyond.
    start = np.tile([HALF - 5.0, -HALF + 5.0], (N_STAT, 1))
    out = _propagate(start, p_letgo=0.0, sigma=10.0, seed=4)
    assert out.max() <= HALF and out.min() >= -HALF
    at_end = np.array([(out[:, 0] == HALF).mean(), (out[:, 1] == -HALF).mean()])
    assert np.all(np.abs(at_end - 0.3085) < 0.017)


def test_propagate_is_deterministic_and_validates() -> None:
    contact = np.array([[np.nan, 10.0], [300.0, np.nan]])
    distance = np.array([[20.0, 0.0], [0.0, 500.0]])
    a = _propagate(contact, distance, seed=9)
    np.testing.assert_array_equal(a, _propagate(contact, distance, seed=9))
    assert not np.array_equal(a, _propagate(contact, distance, seed=10), equal_nan=True)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="hand_distance"):
        propagate_contacts(contact, np.zeros((3, 2)), np.zeros((2, 2)), rng, 0.01, T_E, 10.0, HALF)
    with pytest.raises(ValueError, match="contact"):
        propagate_contacts(np.zeros((2, 3)), np.zeros((2, 2)), np.zeros((2, 2)), rng, 0.01, T_E, 10.0, HALF)
    with pytest.raises(ValueError, match="p_letgo"):
        propagate_contacts(contact, distance, np.zeros((2, 2)), rng, 1.5, T_E, 10.0, HALF)
    with pytest.raises(ValueError, match="hand_distance"):
        propagate_contacts(contact, np.full((2, 2), np.nan), np.zeros((2, 2)), rng, 0.01, T_E, 10.0, HALF)


# --------------------------------------------------------------------------------------------
# hand_stick_distances and contact_errors (Eq. 6)


def test_hand_stick_distances_on_the_stick_and_beyond_its_end() -> None:
    model = body_model()
    transforms = forward_kinematics(model, standing_pose(model)[None])
    point, grip = hand_contact_points(model, transforms, "r", 15.0)
    left, _ = hand_contact_points(model, transforms, "l", 15.0)
    matrix = stick_through(point[0], grip[0], -230.0)
    distance, coordinate = hand_stick_distances(model, transforms, matrix, 2 * HALF, 15.0)
    assert distance[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert coordinate[0, 1] == pytest.approx(-230.0, abs=1e-9)
    # the left hand: the distance to the closest point of the axis segment
    expected = np.linalg.norm(left[0] - stick_axis_points(matrix[None], coordinate[:, 0])[0])
    assert distance[0, 0] == pytest.approx(expected, abs=1e-9)
    # the right hand 100 mm beyond the stick's end and 30 mm off its axis: distance to the end point
    offset = np.cross(grip[0], [0.0, 0.0, 1.0])
    offset *= 30.0 / np.linalg.norm(offset)
    end = stick_through(point[0] + offset, grip[0], HALF + 100.0)
    distance, coordinate = hand_stick_distances(model, transforms, end, 2 * HALF, 15.0)
    assert coordinate[0, 1] == pytest.approx(HALF, abs=1e-9)
    assert distance[0, 1] == pytest.approx(np.hypot(100.0, 30.0), abs=1e-9)


def test_contact_errors_vanish_on_the_ground_truth(grasp) -> None:
    errors = contact_errors(grasp["model"], grasp["poses"], grasp["contact"], grasp["matrix"], grasp["radius"])
    assert errors.shape == grasp["contact"].shape
    held = ~np.isnan(grasp["contact"])
    assert held[:, 1].all() and not held[:10, 0].any() and held[10:, 0].all()  # the scenario
    np.testing.assert_array_equal(np.isnan(errors), ~held)
    assert np.nanmax(errors) < 1.0


def test_contact_errors_measure_the_offset_along_the_stick(grasp) -> None:
    # Moving the contact coordinate by 50 mm along the axis moves the target by exactly 50 mm.
    frame = 20
    pose = grasp["poses"][frame:frame + 1]
    for delta in (50.0, -120.0):
        contact = grasp["contact"][frame:frame + 1] + delta
        errors = contact_errors(grasp["model"], pose, contact, grasp["matrix"][frame], grasp["radius"])
        np.testing.assert_allclose(errors, [[abs(delta), abs(delta)]], atol=1e-6)
    # a single pose per particle or one shared (4, 4) give the same answer
    shared = contact_errors(grasp["model"], grasp["poses"][15:18], grasp["contact"][15:18], grasp["matrix"][16],
                            grasp["radius"])
    each = contact_errors(grasp["model"], grasp["poses"][15:18], grasp["contact"][15:18],
                          np.repeat(grasp["matrix"][16][None], 3, axis=0), grasp["radius"])
    np.testing.assert_array_equal(shared, each)
    with pytest.raises(ValueError, match="body_poses"):
        contact_errors(grasp["model"], pose[:, :30], grasp["contact"][:1], grasp["matrix"][0], grasp["radius"])


# --------------------------------------------------------------------------------------------
# contact_probability


def test_contact_probability_analytic_cases() -> None:
    contact = np.array([[1.0, np.nan], [np.nan, np.nan], [-3.0, 5.0], [np.nan, 2.0]])
    np.testing.assert_allclose(contact_probability(contact, np.ones(4)), [0.5, 0.5])
    np.testing.assert_allclose(contact_probability(contact, np.array([2.0, 0.0, 6.0, 0.0])), [1.0, 0.75])
    np.testing.assert_allclose(contact_probability(contact, np.array([0.0, 1.0, 0.0, 0.0])), [0.0, 0.0])
    np.testing.assert_allclose(contact_probability(contact, np.array([0.1, 0.2, 0.3, 0.4])), [0.4, 0.7])
    np.testing.assert_allclose(contact_probability(np.full((3, 2), np.nan), np.ones(3)), [0.0, 0.0])
    with pytest.raises(ValueError, match="weights"):
        contact_probability(contact, np.zeros(4))
    with pytest.raises(ValueError, match="weights"):
        contact_probability(contact, np.ones(3))


# --------------------------------------------------------------------------------------------
# The constrained proposal: rejection sampling


def test_accepted_particles_satisfy_the_constraints(grasp) -> None:
    """With T_E = 80 mm and twice the walking std, plain Eq. 2 diffusion breaks the kinematic
    constraint for ~85 % of the particles and the interpenetration one for ~6 %; every particle
    the sampler returns satisfies both."""
    frame, n, threshold = 20, 200, 80.0
    std = 2.0 * _walk_std()
    start = _state(grasp, frame - 1, n)
    plain = diffuse(start[:, :D], std[:D], np.random.default_rng(1), grasp["model"].limits)
    plain_errors, _ = _violations(grasp, np.hstack([plain, start[:, D:]]), frame, threshold, 15.0)
    assert (plain_errors >= threshold).any(axis=1).mean() > 0.5  # the test has teeth
    propose = _proposal(grasp, frame, threshold_mm=threshold, max_tries=500, p_letgo=0.05)
    for layer in (0, 2):
        out = propose(start, std, np.random.default_rng(2), layer)
        errors, clearance = _violations(grasp, out, frame, threshold, PENETRATION_TOLERANCE_MM)
        entry = propose.stats.layers[-1]
        assert entry.at_bound == 0 and entry.failed.size == 0
        assert entry.rejected > 0.5 * n and entry.rejected_contact > 0 and entry.rejected_penetration > 0
        assert np.all(np.isnan(errors) | (errors < threshold))
        assert np.all(clearance >= -PENETRATION_TOLERANCE_MM)
        assert entry.draws == n + entry.rejected
        # every particle drawn within the joint limits
        assert np.all((out[:, :D] >= grasp["model"].limits[:, 0]) & (out[:, :D] <= grasp["model"].limits[:, 1]))
    assert len(propose.stats.layers) == 2
    np.testing.assert_array_equal(propose.stats.rejections_per_layer, [e.rejected for e in propose.stats.layers])
    assert propose.stats.rejections == sum(e.rejected for e in propose.stats.layers)
    assert not propose.stats.flagged


def test_draws_are_counted_and_the_first_acceptable_draw_is_kept(grasp) -> None:
    """One particle at layer 1 (no Eq. 4 draws): the sampler's draws are apf.diffuse calls on one
    stream, so they can be replayed here, and the count and the kept draw checked exactly."""
    frame, threshold = 20, 50.0
    std = 2.0 * _walk_std()
    start = _state(grasp, frame - 1, 1)
    model = grasp["model"]
    replay = np.random.default_rng(7)
    for tries in range(1, 1000):
        body = diffuse(start[:, :D], std[:D], replay, model.limits)
        errors, clearance = _violations(grasp, np.hstack([body, start[:, D:]]), frame, threshold, 15.0)
        if (errors < threshold).all() and clearance[0] >= -PENETRATION_TOLERANCE_MM:
            break
    assert tries > 10  # the constraint is hard enough to be counted (176 draws with this seed)
    propose = _proposal(grasp, frame, threshold_mm=threshold, max_tries=1000)
    out = propose(start, std, np.random.default_rng(7), 1)
    np.testing.assert_array_equal(out[:, :D], body)
    entry = propose.stats.layers[0]
    assert (entry.draws, entry.rejected, entry.at_bound) == (tries, tries - 1, 0)


def test_impossible_constraint_hits_the_bound_and_is_flagged(grasp) -> None:
    frame, n, tries = 20, 30, 8
    std = 3.0 * _walk_std()
    start = _state(grasp, frame - 1, n)
    propose = _proposal(grasp, frame, threshold_mm=1e-3, max_tries=tries)
    out = propose(start, std, np.random.default_rng(3), 1)
    entry = propose.stats.layers[0]
    assert entry.at_bound == n and propose.stats.at_bound == n and propose.stats.flagged
    np.testing.assert_array_equal(entry.failed, np.arange(n))
    assert entry.draws == n * tries and entry.rejected == n * tries == entry.rejected_contact
    assert np.isfinite(out).all() and out.shape == start.shape
    # the flagged particles are draws of the temporal model, not copies of their input
    assert not np.any(np.all(out[:, :D] == start[:, :D], axis=1))
    # start_frame resets the statistics
    propose.start_frame(grasp["matrix"][frame + 1])
    assert propose.stats.layers == [] and propose.stats.rejections == 0 and not propose.stats.flagged


def test_a_particle_at_the_bound_keeps_its_least_violating_draw(grasp) -> None:
    frame, tries = 20, 12
    std = 3.0 * _walk_std()
    start = _state(grasp, frame - 1, 1)
    replay = np.random.default_rng(8)
    draws = [diffuse(start[:, :D], std[:D], replay, grasp["model"].limits) for _ in range(tries)]
    violation = []
    for body in draws:
        errors, clearance = _violations(grasp, np.hstack([body, start[:, D:]]), frame, 1e-3, 15.0)
        violation.append(np.maximum(errors - 1e-3, 0.0).sum() + max(0.0, -PENETRATION_TOLERANCE_MM - clearance[0]))
    propose = _proposal(grasp, frame, threshold_mm=1e-3, max_tries=tries)
    out = propose(start, std, np.random.default_rng(8), 3)
    best = int(np.argmin(violation))
    assert best != tries - 1  # the last draw is not the best one: the test tells the two apart
    np.testing.assert_array_equal(out[:, :D], draws[best])


def test_interpenetration_is_rejected_and_the_tolerance_applies() -> None:
    """No hand in contact; a stick through the torso is rejected at every draw, one beside the
    body never; and a fixed pose (std 0) is accepted exactly when its clearance >= -tolerance."""
    model = body_model()
    pose = standing_pose(model)
    transforms = forward_kinematics(model, pose[None])
    torso = model.segment_index("torso")
    centre = transforms[0, torso, :3, 3] + transforms[0, torso, :3, 2] * 0.5 * model.lengths[torso]
    through = stick_through(centre, [1.0, 0.0, 0.0], 0.0)  # front to back through the chest
    beside = stick_through(centre + [0.0, 0.0, 1500.0], [1.0, 0.0, 0.0], 0.0)
    start = np.repeat(np.append(pose, [np.nan, np.nan])[None], 40, axis=0)
    std = _walk_std()
    for layer in (0, 1):
        propose = constrained_proposal(model, through, 2 * HALF, 15.0, max_tries=5)
        out = propose(start, std, np.random.default_rng(0), layer)
        entry = propose.stats.layers[0]
        assert entry.at_bound == 40 and entry.rejected_penetration == entry.draws == 200
        assert entry.rejected_contact == 0 and np.isnan(out[:, D:]).all()
        free = constrained_proposal(model, beside, 2 * HALF, 15.0, max_tries=5)
        free(start, std, np.random.default_rng(0), layer)
        assert free.stats.rejections == 0
    # The threshold: a stick grazing the chest's front; its clearance c (< 0) is accepted with a
    # tolerance of -c + 1 mm and rejected with -c - 1 mm.
    radius = model.cones[torso, 2] + (model.cones[torso, 3] - model.cones[torso, 2]) * 0.5
    graze = stick_through(centre + [radius + 15.0 - 8.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.0)
    body = forward_kinematics(model, pose[None])[:, model.rendered]
    clearance = stick_body_clearance(body, model.cones[model.rendered], graze[None], 2 * HALF, 15.0).min()
    assert -12.0 < clearance < -4.0
    zero = np.zeros(D + 2)
    for tolerance, rejected in ((-clearance + 1.0, 0), (-clearance - 1.0, 3)):
        propose = constrained_proposal(model, graze, 2 * HALF, 15.0, tolerance_mm=tolerance, max_tries=3)
        out = propose(start[:1], zero, np.random.default_rng(0), 1)
        assert propose.stats.rejections == rejected
        np.testing.assert_array_equal(out[:, :D], pose[None])


def test_a_hand_in_contact_is_exempt_from_interpenetration(grasp) -> None:
    """Frame 5: only the right hand holds the stick. Move the stick so its axis runs through the
    right hand's cone (E ~ 48 mm < T_E): accepted while the hand holds it, rejected at every
    draw once the hand is free (layer 1: no capture)."""
    model, frame = grasp["model"], 5
    transforms = forward_kinematics(model, grasp["poses"][frame:frame + 1])
    segment, row, normal = palm_geometry(model, "r")
    palm = joint_positions(model, transforms)[0, row]
    hand_axis_point = palm - transforms[0, segment, :3, :3] @ normal * np.linalg.norm(
        model.site_positions[row - model.n_segments][:2])
    matrix = grasp["matrix"][frame].copy()
    contact_point, _ = hand_contact_points(model, transforms, "r", grasp["radius"])
    matrix[:3, 3] += hand_axis_point - contact_point[0]  # the axis now passes the hand's own axis
    start = _state(grasp, frame, 10)
    zero = np.zeros(D + 2)
    held = constrained_proposal(model, matrix, grasp["length"], grasp["radius"], max_tries=4)
    held(start, zero, np.random.default_rng(0), 1)
    assert held.stats.rejections == 0
    free_state = start.copy()
    free_state[:, D + 1] = np.nan
    free = constrained_proposal(model, matrix, grasp["length"], grasp["radius"], max_tries=4)
    free(free_state, zero, np.random.default_rng(0), 1)
    entry = free.stats.layers[0]
    assert entry.at_bound == 10 and entry.rejected_penetration == entry.draws == 40


def test_eq4_applies_at_layer_0_only(grasp) -> None:
    frame, n = 20, 50
    std = 0.5 * _walk_std()
    start = _state(grasp, frame - 1, n)  # both hands held
    always = _proposal(grasp, frame, p_letgo=1.0)
    out = always(start, std, np.random.default_rng(0), 0)
    assert np.isnan(out[:, D:]).all() and always.stats.layers[0].let_go == 2 * n
    for layer in (1, 5):
        kept = always(start, std, np.random.default_rng(0), layer)
        np.testing.assert_array_equal(kept[:, D:], start[:, D:])
    # sliding only at layer 0 as well, and within the stick
    slide = _proposal(grasp, frame, p_letgo=0.0, slide_sigma_mm=10.0)
    moved = slide(start, std, np.random.default_rng(1), 0)
    assert np.all(moved[:, D:] != start[:, D:]) and np.all(np.abs(moved[:, D:]) <= grasp["length"] / 2)
    np.testing.assert_array_equal(slide(start, std, np.random.default_rng(1), 1)[:, D:], start[:, D:])


def test_capture_uses_the_proposed_pose(grasp) -> None:
    """Frame 9 to 10: the left hand reaches the stick. At layer 0 the free left hand is captured
    at the closest axis coordinate of the *returned* pose; at layer 1 it is never captured."""
    model, n = grasp["model"], 60
    start = _state(grasp, 9, n)
    assert np.isnan(start[0, D]) and not np.isnan(start[0, D + 1])
    std = _walk_std()
    propose = _proposal(grasp, 10, p_letgo=0.0)
    out = propose(start, std, np.random.default_rng(4), 0)
    distance, coordinate = hand_stick_distances(model, forward_kinematics(model, out[:, :D]), grasp["matrix"][10],
                                                grasp["length"], grasp["radius"])
    captured = ~np.isnan(out[:, D])
    np.testing.assert_array_equal(captured, distance[:, 0] < T_E)
    assert captured.mean() > 0.9
    np.testing.assert_array_equal(out[captured, D], coordinate[captured, 0])
    # the input pose's coordinate differs from the proposed pose's: the test tells them apart
    _, before = hand_stick_distances(model, forward_kinematics(model, start[:1, :D]), grasp["matrix"][10],
                                     grasp["length"], grasp["radius"])
    assert np.all(np.abs(out[captured, D] - before[0, 0]) > 1e-6)
    assert propose.stats.layers[0].captured == captured.sum()
    later = propose(start, std, np.random.default_rng(4), 1)
    assert np.isnan(later[:, D]).all()


def test_baseline_is_plain_diffusion_without_contact(grasp) -> None:
    model, n = grasp["model"], 40
    start = _state(grasp, 19, n)
    std = 3.0 * _walk_std()
    baseline = constrained_proposal(model, None, grasp["length"], grasp["radius"], object_context=False,
                                    threshold_mm=1e-3)
    for layer in (0, 1):
        out = baseline(start, std, np.random.default_rng(6), layer)
        np.testing.assert_array_equal(out[:, :D], diffuse(start[:, :D], std[:D], np.random.default_rng(6),
                                                          model.limits))
        assert np.isnan(out[:, D:]).all()
    assert baseline.stats.rejections == 0 and not baseline.stats.flagged and len(baseline.stats.layers) == 2
    # no object at all: the baseline needs no stick
    alone = constrained_proposal(model, None, None, None, object_context=False)
    np.testing.assert_array_equal(alone(start, std, np.random.default_rng(6), 0), out)
    with pytest.raises(ValueError, match="stick_matrix"):
        constrained_proposal(model, None, grasp["length"], grasp["radius"])


def test_proposal_is_deterministic_and_leaves_its_input(grasp) -> None:
    start = _state(grasp, 9, 30)
    before = start.copy()
    std = 2.0 * _walk_std()
    runs = []
    for seed in (3, 3, 4):
        propose = _proposal(grasp, 10, threshold_mm=50.0, p_letgo=0.2)
        runs.append((propose(start, std, np.random.default_rng(seed), 0), propose.stats.rejections))
    np.testing.assert_array_equal(start, before)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    assert not np.array_equal(runs[0][0], runs[2][0], equal_nan=True)
    propose = _proposal(grasp, 10)
    with pytest.raises(ValueError, match="particles"):
        propose(start[:, :D], std, np.random.default_rng(0), 0)
    with pytest.raises(ValueError, match="std"):
        propose(start, std[:D], np.random.default_rng(0), 0)
    with pytest.raises(ValueError, match="max_tries"):
        _proposal(grasp, 10, max_tries=0)


def test_anneal_with_the_proposal_tracks_contact_through_the_grasp(grasp) -> None:
    """A short run of the engine with the hook (a 3D joint-error stand-in for the silhouettes):
    the right hand stays in contact, the left hand is captured around the grasp (frame 10; the
    stand-in error lets the reaching arm lag a frame or two), stats per frame."""
    model, n = grasp["model"], 60
    joints = joint_positions(model, forward_kinematics(model, grasp["poses"]))
    limits = np.vstack([model.limits, [[-grasp["length"] / 2, grasp["length"] / 2]] * 2])
    propose = _proposal(grasp, 6)
    rng = np.random.default_rng(0)
    particles, weights = _state(grasp, 6, n), None  # the left hand ~200 mm from the stick
    for frame in range(7, 14):
        propose.start_frame(grasp["matrix"][frame])

        def error(p, frame=frame):
            return np.linalg.norm(joint_positions(model, forward_kinematics(model, p[:, :D])) - joints[frame],
                                  axis=-1).mean(axis=1) / 100.0

        result = anneal(particles, _walk_std(), error, AnnealingSchedule(layers=3), rng, weights=weights,
                        limits=limits, propose=propose)
        particles, weights = result.particles, result.weights
        assert len(propose.stats.layers) == 3 and not propose.stats.flagged
        errors, clearance = _violations(grasp, particles, frame, T_E, PENETRATION_TOLERANCE_MM)
        assert np.all(np.isnan(errors) | (errors < T_E)) and np.all(clearance >= -PENETRATION_TOLERANCE_MM)
        probability = contact_probability(particles[:, D:], weights)
        assert probability[1] > 0.95
        if frame == 7:
            assert probability[0] < 0.1
    assert probability[0] > 0.9
