"""Tests of hoitrack_cli.init.bootstrap: the visual hull and the first-frame search."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import ring_rig

from hoitrack_cli.init.bootstrap import SEARCH_STD, bootstrap_pose, search_std, shoulder_axis_heading
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import forward_kinematics, joint_positions
from hoitrack_cli.render.hull import default_hull_bounds, visual_hull
from hoitrack_cli.render.spans import render_masks

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
TARGET_MM = 100.0  # the target: mean 3D joint error on frame 0


def _box_masks(cameras, lower, upper):
    """Exact silhouettes of an axis-aligned box: the convex hull of its projected corners."""
    corners = np.array([[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1])
                        for z in (lower[2], upper[2])])
    masks = []
    for camera in cameras:
        pixels, _ = camera.project(corners)
        mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
        hull = cv2.convexHull(np.round(pixels * 16).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
        masks.append(mask.astype(bool))
    return masks


BOX_LOWER = np.array([-50.0, -250.0, 0.0])
BOX_UPPER = np.array([350.0, 50.0, 1000.0])


def test_visual_hull_of_a_box_has_its_centre_and_extent():
    cameras = list(ring_rig(8, (320, 320)))
    masks = _box_masks(cameras, BOX_LOWER, BOX_UPPER)
    hull = visual_hull(cameras, masks, voxel_mm=30.0, tolerance=0)
    # Voxel centres lie within half a voxel of the box faces (15 mm); the cameras look down from
    # 1.5 m, so rays grazing the top face's far edge keep voxels up to ~30 mm above it (a
    # visual hull is a superset of the object), and the 8 views' slabs widen the x, y extent by a
    # few mm more through perspective. 45 mm bounds both; the error of the wrong box would be
    # hundreds of mm.
    tol = 45.0
    np.testing.assert_allclose(hull.lower, BOX_LOWER, atol=tol)
    np.testing.assert_allclose(hull.upper, BOX_UPPER, atol=tol)
    # The centroid: within a voxel of the box's centre (the top bulge shifts it up slightly).
    np.testing.assert_allclose(hull.centre, (BOX_LOWER + BOX_UPPER) / 2, atol=30.0)
    # Its volume is the box's within the bulges (1.2e8 mm^3 box; the hull is a superset).
    box_volume = np.prod(BOX_UPPER - BOX_LOWER)
    assert box_volume * 0.9 < hull.volume_mm3 < box_volume * 1.3


def test_visual_hull_tolerates_one_bad_view_only_when_asked():
    cameras = list(ring_rig(8, (320, 320)))
    masks = _box_masks(cameras, BOX_LOWER, BOX_UPPER)
    masks[3] = np.zeros_like(masks[3])  # one view's segmentation failed
    assert len(visual_hull(cameras, masks, tolerance=0).points) == 0
    hull = visual_hull(cameras, masks, tolerance=1)
    np.testing.assert_allclose(hull.centre, (BOX_LOWER + BOX_UPPER) / 2, atol=40.0)


def test_visual_hull_rejects_bad_input():
    cameras = list(ring_rig(3, (64, 48)))
    masks = [np.zeros((48, 64), dtype=bool)] * 3
    with pytest.raises(ValueError, match="masks"):
        visual_hull(cameras, masks[:2])
    with pytest.raises(ValueError, match="masks"):
        visual_hull(cameras, [np.zeros((10, 10), dtype=bool)] * 3)
    with pytest.raises(ValueError, match="voxel_mm"):
        visual_hull(cameras, masks, voxel_mm=0.0)
    with pytest.raises(ValueError, match="tolerance"):
        visual_hull(cameras, masks, tolerance=3)
    empty = visual_hull(cameras, masks)
    assert empty.points.shape == (0, 3) and np.isnan(empty.centre).all()


def test_shoulder_axis_heading_is_perpendicular_to_the_long_horizontal_axis():
    # A slab wide along y (the shoulder line) and thin along x: the subject faces +-x.
    cameras = list(ring_rig(8, (320, 320)))
    hull = visual_hull(cameras, _box_masks(cameras, [-100, -250, 0], [100, 250, 1000]), tolerance=0)
    assert abs(shoulder_axis_heading(hull)) < np.deg2rad(5)
    hull = visual_hull(cameras, _box_masks(cameras, [-250, -100, 0], [250, 100, 1000]), tolerance=0)
    assert abs(abs(shoulder_axis_heading(hull)) - np.pi / 2) < np.deg2rad(5)


def test_search_std_covers_every_parameter_and_respects_groups():
    model = body_model()
    std = search_std(model)
    assert std.shape == (model.n_params,) and (std > 0).all()
    assert std[model.param_index("root_yaw")] == SEARCH_STD["root_yaw"]  # not root_y's 100 mm
    left = search_std(model, ("l_shoulder",))
    on = {model.param_names[d] for d in np.flatnonzero(left)}
    assert on == {"l_shoulder_flex", "l_shoulder_abd", "l_shoulder_twist"}


def test_bootstrap_rejects_an_empty_scene():
    model = body_model()
    cameras = list(ring_rig(4, (64, 48)))
    with pytest.raises(ValueError, match="visual hull is empty"):
        bootstrap_pose(model, cameras, [np.zeros((48, 64), dtype=bool)] * 4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="silhouettes"):
        bootstrap_pose(model, cameras, [np.zeros((48, 64), dtype=bool)] * 3, np.random.default_rng(0))


def _joint_error(model, pose, truth_joints):
    est = joint_positions(model, forward_kinematics(model, pose[None]))[0, : model.n_segments]
    return float(np.linalg.norm(est - truth_joints, axis=1).mean())


@pytest.mark.integration
def test_bootstrap_on_grasp_frame0_lands_within_target():
    capture = Capture.open(SAMPLE / "grasp")
    model = body_model(capture.meta.subject)
    truth = read_groundtruth(capture.groundtruth)
    cameras = [capture.camera(v) for v in capture.views]
    silhouettes = [capture.silhouette(v, 0) for v in capture.views]
    objects = [capture.object_mask(v, 0) for v in capture.views]
    pose, report = bootstrap_pose(model, cameras, silhouettes, np.random.default_rng(0), object_masks=objects)
    rows = [list(truth.joint_names).index(n) for n in model.joint_names]
    # Measured 39, 55 and 30 mm with seeds 0-2 (a search that ends in the 180-degree flip gives
    # ~240 mm): the target is the bound.
    assert _joint_error(model, pose, truth.joints[0, rows]) < TARGET_MM
    assert np.all((pose >= model.limits[:, 0]) & (pose <= model.limits[:, 1]))
    assert report.error < 0.4 and report.hull_voxels > 0


@pytest.mark.integration
@pytest.mark.parametrize("turn_deg", [90.0, 180.0])
def test_bootstrap_finds_a_turned_subject(turn_deg):
    # grasp's true pose turned about the vertical through its root, rendered in grasp's cameras
    # (clean silhouettes, no stick): the search must find the new heading, front and back included.
    capture = Capture.open(SAMPLE / "grasp")
    model = body_model(capture.meta.subject)
    truth = read_groundtruth(capture.groundtruth)
    pose_true = truth.human_pose[0].copy()
    yaw = model.root_rotation[0]
    pose_true[yaw] += np.deg2rad(turn_deg)
    cameras = [capture.camera(v) for v in capture.views]
    transforms = np.ascontiguousarray(forward_kinematics(model, pose_true[None])[:, model.rendered])
    cones = model.cones[model.rendered]
    silhouettes = [render_masks(c, transforms, cones)[0] for c in cameras]
    pose, _ = bootstrap_pose(model, cameras, silhouettes, np.random.default_rng(1))
    heading_error = (pose[yaw] - pose_true[yaw] + np.pi) % (2 * np.pi) - np.pi
    # The heading stage's hypotheses are 45 degrees apart and root yaw trades against torso
    # twist; 40 degrees still tells the right quarter (a flip would be 180).
    assert abs(heading_error) < np.deg2rad(40)
    truth_joints = joint_positions(model, forward_kinematics(model, pose_true[None]))[0, : model.n_segments]
    assert _joint_error(model, pose, truth_joints) < TARGET_MM


def test_one_view_searches_in_the_rigs_box_and_reports_its_view():
    # init.bootstrap.views: tracking on a one-view run: the hull is that view's cone, carved in
    # the box the run gives (the whole rig's; one camera's centre alone is no box).
    model = body_model()
    cameras = list(ring_rig(4, (64, 48)))
    masks = _box_masks(cameras, np.array([-200.0, -150.0, 0.0]), np.array([200.0, 150.0, 1700.0]))
    pose, report = bootstrap_pose(model, cameras[:1], masks[:1], np.random.default_rng(0), particles=8, layers=1,
                                  n_headings=0, stages=((None, 0.1),), bounds=default_hull_bounds(cameras))
    assert report.settings["views"] == [cameras[0].name] and report.hull_voxels > 0
    lower, upper = default_hull_bounds(cameras)
    assert np.all(report.hull_centre >= lower) and np.all(report.hull_centre <= upper)
    assert np.all((pose >= model.limits[:, 0]) & (pose <= model.limits[:, 1]))


def test_restarts_search_each_heading_again_and_keep_the_best(monkeypatch):
    # Each full search is replaced by one whose error is the call's number counted down, so a
    # later try is the better one: restarts=3 must keep the third try of each heading, make
    # three times the full searches, and restarts=1 the first.
    import hoitrack_cli.init.bootstrap as bootstrap_module

    model = body_model()
    cameras = list(ring_rig(4, (64, 48)))
    masks = _box_masks(cameras, np.array([-200.0, -150.0, 0.0]), np.array([200.0, 150.0, 1700.0]))
    calls = []

    def fake_stages(model, error_fn, particles, weights, stages, layers, rng, std_factor=1.0):
        calls.append(len(calls))
        pose = particles[0].copy()
        pose[model.param_names.index("l_elbow_flex")] = 0.1 * len(calls)  # which try this was
        result = type("Result", (), {"estimate": pose, "particles": pose[None], "errors": np.zeros(1)})()
        return result, 1

    def fake_best(result, error_fn, limits):
        return result.estimate, 10.0 - result.estimate[model.param_names.index("l_elbow_flex")]

    monkeypatch.setattr(bootstrap_module, "anneal_stages", fake_stages)
    monkeypatch.setattr(bootstrap_module, "best_of_set", fake_best)
    kept = {}
    for restarts in (1, 3):
        calls.clear()
        pose, report = bootstrap_pose(model, cameras, masks, np.random.default_rng(0), particles=8, layers=1,
                                      n_headings=0, restarts=restarts)
        assert len(calls) == 2 * restarts  # two headings (the best and its partner), each searched anew
        kept[restarts] = pose[model.param_names.index("l_elbow_flex")]
    assert kept[1] == pytest.approx(0.2) and kept[3] == pytest.approx(0.6)  # the last try of the last heading
    with pytest.raises(ValueError, match="restarts"):
        bootstrap_pose(model, cameras, masks, np.random.default_rng(0), restarts=0)


@pytest.mark.integration
@pytest.mark.parametrize("face_deg", [-90.0, 90.0])
def test_bootstrap_finds_a_subject_lying_on_the_floor(face_deg):
    # A subject lying on the floor at frame 0 (face up at -90, face down at +90; a knee and an
    # elbow bent), rendered in grasp's 8 cameras: the standing starts cannot reach it (715-875 mm
    # on getup_faceup's first frame before the lying starts existed); the lying starts must.
    from hoitrack_cli.init.bootstrap import is_lying
    from hoitrack_cli.models.body import lowest_points, standing_pose

    capture = Capture.open(SAMPLE / "grasp")
    model = body_model(capture.meta.subject)
    pose_true = standing_pose(model, (100.0, -50.0), 0.6)
    pose_true[model.root_rotation[1]] = np.deg2rad(face_deg)
    for name, degrees in (("l_knee_flex", 60.0), ("l_hip_flex", 40.0), ("r_elbow_flex", 70.0)):
        pose_true[model.param_names.index(name)] = np.deg2rad(degrees)
    transforms = forward_kinematics(model, pose_true[None])[:, model.rendered]
    pose_true[model.root_translation[2]] -= lowest_points(transforms, model.cones[model.rendered])[0]
    cameras = [capture.camera(v) for v in capture.views]
    transforms = np.ascontiguousarray(forward_kinematics(model, pose_true[None])[:, model.rendered])
    silhouettes = [render_masks(c, transforms, model.cones[model.rendered])[0] for c in cameras]
    hull = visual_hull(cameras, silhouettes, 30.0, tolerance=1, bounds=default_hull_bounds(cameras))
    assert is_lying(model, hull)
    pose, report = bootstrap_pose(model, cameras, silhouettes, np.random.default_rng(0), particles=200)
    truth_joints = joint_positions(model, forward_kinematics(model, pose_true[None]))[0, : model.n_segments]
    # The first-frame bound; a standing start, or lying face the wrong way, is 300+ mm off.
    assert _joint_error(model, pose, truth_joints) < TARGET_MM
    assert len(report.candidate_errors) == 4  # every lying start searched in full


def test_a_standing_subject_is_not_taken_for_lying():
    from hoitrack_cli.init.bootstrap import is_lying

    capture = Capture.open(SAMPLE / "grasp")
    model = body_model(capture.meta.subject)
    cameras = [capture.camera(v) for v in capture.views]
    hull = visual_hull(cameras, [capture.silhouette(v, 0) for v in capture.views], 30.0, tolerance=1,
                       bounds=default_hull_bounds(cameras))
    assert not is_lying(model, hull)
