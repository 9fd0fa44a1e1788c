"""The subject's shape (``init.shape``; issue 16 item 5): a known shape recovered from rendered
silhouettes, the factor layout, the floor term, and the run's ``/subject`` (written, read back by
``evaluate`` and by ``--resume``)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from helpers import interrupt_after, results_datasets
from typer.testing import CliRunner

from hoitrack_cli.cli.app import app
from hoitrack_cli.evaluation.evaluate import load_evaluation
from hoitrack_cli.init.shape import ShapeLayout, estimate_shape, shape_groups
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.config import load_config
from hoitrack_cli.io.results import read_groundtruth, read_results
from hoitrack_cli.models.body import body_model, lowest_points, standing_pose
from hoitrack_cli.models.kinematic import forward_kinematics, joint_positions
from hoitrack_cli.pipeline import plan_run, run_plan
from hoitrack_cli.render.spans import ObservedMask, render_masks
from hoitrack_cli.synth.masks import noise_from_level, shadow_mask
from hoitrack_cli.tracking.chamfer import mask_from_observed

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"

# The subject the silhouettes are rendered with, as factors of the default body: a slim torso,
# heavy thighs and upper arms (radii -12 %, +12 %, +10 %), a short torso and long legs (lengths
# -5 %, +5 %, +4 %): the synthetic subjects' range (up to 5 % and 12 %).
TRUE_RADII = {"radius.torso": 0.88, "radius.thigh": 1.12, "radius.upperarm": 1.10}
SHADOW_MM = noise_from_level("medium").shadow_mm
TRUE_FACTORS = {**TRUE_RADII, "length.torso": 0.95, "length.thigh": 1.05, "length.shin": 1.04}


def _true_layout_factors(layout: ShapeLayout, true: dict) -> np.ndarray:
    factors = np.ones(layout.size)
    for name, value in true.items():
        factors[layout.names().index(name)] = value
    return factors


def _scene(true: dict):
    """walk_stick's true pose at frame 20 worn by the subject of factors ``true``, standing on the
    floor (its lowest point at z = 0), rendered exactly on the capture's 8 views."""
    layout = ShapeLayout.of({})
    truth_model = layout.model(_true_layout_factors(layout, true))
    pose = read_groundtruth(SAMPLE / "walk_stick" / "groundtruth.h5").human_pose[20].copy()
    transforms = forward_kinematics(truth_model, pose[None])[:, truth_model.rendered]
    pose[truth_model.root_translation[2]] -= lowest_points(transforms, truth_model.cones[truth_model.rendered])[0]
    transforms = forward_kinematics(truth_model, pose[None])[:, truth_model.rendered]
    capture = Capture.open(SAMPLE / "walk_stick")
    cameras = [capture.camera(f"cam{i}") for i in range(8)]
    masks = [render_masks(c, transforms, truth_model.cones[truth_model.rendered])[0] for c in cameras]
    return layout, truth_model, pose, cameras, [ObservedMask.from_mask(m) for m in masks]


def _shape_error_mm(model, truth_model, pose) -> float:
    """Mean joint distance between two bodies at the same angles: the part of a joint error
    that only the shape can remove."""
    a = joint_positions(truth_model, forward_kinematics(truth_model, pose[None]))[0]
    b = joint_positions(model, forward_kinematics(model, pose[None]))[0]
    return float(np.linalg.norm(a - b, axis=1).mean())


@pytest.fixture(scope="module")
def radii_scene():
    return _scene(TRUE_RADII)


@pytest.fixture(scope="module")
def scene():
    return _scene(TRUE_FACTORS)


def test_the_radii_of_a_known_subject_are_recovered(radii_scene):
    layout, truth_model, pose, cameras, observed = radii_scene
    subject, poses, report = estimate_shape({}, cameras, [observed], pose, np.random.default_rng(0), lengths=False)
    # Exact masks: 1 - IoU is lowest at the true radii, which lie on the search's grid (steps
    # 0.12, 0.06, 0.03 from 1), so they come out to the digit (measured). A tolerance of 0.015 is
    # half the finest step: one grid point off fails.
    for name, truth in TRUE_RADII.items():
        assert report.factors[name] == pytest.approx(truth, abs=0.015), name
    fitted = body_model(subject)
    j = fitted.segment_index("l_thigh")
    assert fitted.cones[j, 2] == pytest.approx(body_model().cones[j, 2] * report.factors["radius.thigh"], abs=0.01)
    # lengths: false keeps every length and the stature
    assert np.array_equal(fitted.lengths, body_model().lengths) and subject["scale"] == 1.0
    assert report.cost_end < report.cost_start


def test_lengths_and_radii_together_remove_most_of_the_shape_error(scene):
    layout, truth_model, pose, cameras, observed = scene
    before = _shape_error_mm(body_model(), truth_model, pose)
    subject, poses, report = estimate_shape({}, cameras, [observed], pose, np.random.default_rng(0))
    after = _shape_error_mm(body_model(subject), truth_model, pose)
    # Measured: 19.1 -> 3.2 mm (the pelvis shortened where the torso should have: one frame
    # cannot tell the two apart). A third of the start fails a fit that left the lengths alone
    # or moved them the wrong way.
    assert before > 15.0
    assert after < before / 3, (before, after, report)
    assert report.factors["length.thigh"] > 1.02


def test_with_a_shadow_under_the_feet_the_floor_term_keeps_the_legs_right(scene):
    # Real silhouettes carry a flat shadow around the feet (the synthetic captures do too): the
    # legs can then grow into it at no cost in 1 - IoU while the pelvis rises. The floor term
    # holds the soles on z = 0; without it the fitted shape is further from the truth.
    layout, truth_model, pose, cameras, observed = scene
    joints = joint_positions(truth_model, forward_kinematics(truth_model, pose[None]))[0]
    feet = joints[[truth_model.point_names.index("l_ankle"), truth_model.point_names.index("r_ankle")], :2]
    shadowed = [ObservedMask.from_mask(mask_from_observed(o) | shadow_mask(c, feet, SHADOW_MM))
                for o, c in zip(observed, cameras)]
    fits = [estimate_shape({}, cameras, [shadowed], pose, np.random.default_rng(0), floor=floor)[0]
            for floor in (True, False)]
    errors = [_shape_error_mm(body_model(s), truth_model, pose) for s in fits]
    assert errors[0] < errors[1], errors


def test_the_floor_term_holds_the_lowest_point_on_the_floor():
    model = body_model()
    stand = standing_pose(model)  # the soles on z = 0 by construction
    transforms = forward_kinematics(model, np.stack([stand, stand + np.eye(model.n_params)[2] * 25.0]))
    low = lowest_points(transforms[:, model.rendered], model.cones[model.rendered])
    assert low == pytest.approx([0.0, 25.0], abs=1e-9)


def test_the_layout_at_unit_factors_is_the_starting_subject_and_pairs_the_sides():
    base = {"scale": 1.03, "lengths": {"l_thigh": 450.0, "r_thigh": 450.0}, "radii": {"torso": [120.0, 150.0]}}
    layout = ShapeLayout.of(base)
    same, start = layout.model(np.ones(layout.size)), body_model(base)
    for field in ("lengths", "cones", "offsets", "site_positions"):
        assert np.allclose(getattr(same, field), getattr(start, field), equal_nan=True), field
    groups = dict(shape_groups(start))
    assert [start.segment_names[j] for j in groups["thigh"]] == ["l_thigh", "r_thigh"]
    assert "radius.clavicle" not in layout.names()  # not rendered: no radius to fit
    factors = np.ones(layout.size)
    factors[layout.names().index("length.thigh")] = 1.1
    longer = layout.model(factors)
    for side in ("l_thigh", "r_thigh"):
        assert longer.lengths[longer.segment_index(side)] == pytest.approx(1.1 * 450.0 * 1.03)


# --- the run: /subject written, read by evaluate and by --resume ---------------------------------------

FAST = {"object": {"particles": 40, "layers": 3}, "human": {"particles": 30, "layers": 3}}


def _config(folder: Path, n_frames: int, shape: dict | None) -> Path:
    data = {"capture": str(SAMPLE / "grasp"), "views": {"human": ["cam0", "cam2", "cam4", "cam6"]},
            "frames": {"start": 0, "stop": n_frames}, **FAST, "output": str(folder / "grasp.h5"),
            "compare": False, "seed": 3, "init": {"pose": "groundtruth"}}
    if shape is not None:
        data["init"]["shape"] = shape
    path = folder / "grasp.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_run_with_init_shape_tracks_with_and_stores_the_fitted_subject(tmp_path):
    plain, fitted = tmp_path / "plain", tmp_path / "fitted"
    plain.mkdir(), fitted.mkdir()
    shape = {"frames": 1, "rounds": 1}
    for folder, setting in ((plain, None), (fitted, shape)):
        result = CliRunner().invoke(app, ["track", str(_config(folder, 3, setting)), "--quiet"])
        assert result.exit_code == 0, result.output
    a, b = read_results(plain / "grasp.h5"), read_results(fitted / "grasp.h5")
    assert a.subject_source == "capture.yaml" and a.subject == Capture.open(SAMPLE / "grasp").meta.subject
    assert b.subject_source.startswith("init.shape") and b.subject != a.subject
    with h5py.File(fitted / "grasp.h5", "r") as f:
        radii = f["subject/radii"][()]
        names = list(f["subject"].attrs["segment_names"])
    assert np.allclose(radii, body_model(b.subject).cones[:, 2:4], equal_nan=True)
    assert names == list(body_model().segment_names)
    # The stored joints are the fitted body's, and evaluate renders Eq. 7 again with it: the
    # stored and recomputed errors agree (with the capture's subject they would not).
    model = body_model(b.subject)
    joints = joint_positions(model, forward_kinematics(model, b.human.pose))
    assert np.allclose(joints, b.human.joints, atol=1e-6)
    run = load_evaluation(fitted / "grasp.h5").main
    assert run.error is not None and np.nanmax(np.abs(run.error - run.stored_error)) < 1e-9
    assert not np.allclose(b.human.pose, a.human.pose)


def test_a_resumed_run_with_init_shape_reads_its_subject_back(tmp_path):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole.mkdir(), cut.mkdir()
    shape = {"frames": 1, "rounds": 1}
    assert CliRunner().invoke(app, ["track", str(_config(whole, 4, shape)), "--quiet"]).exit_code == 0
    plan = plan_run(load_config(_config(cut, 4, shape)))

    with pytest.raises(KeyboardInterrupt):
        run_plan(plan, progress=interrupt_after(2))
    result = CliRunner().invoke(app, ["track", str(_config(cut, 4, shape)), "--resume", "--quiet"])
    assert result.exit_code == 0, result.output
    a, b = results_datasets(whole / "grasp.h5"), results_datasets(cut / "grasp.h5")
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key


def test_bad_init_shape_settings_are_refused_naming_the_key(tmp_path):
    path = _config(tmp_path, 2, {"frames": 0})
    result = CliRunner().invoke(app, ["track", str(path), "--quiet"])
    assert result.exit_code == 2 and "init.shape" in result.output + result.stderr and "frames" in result.output + result.stderr
    path = _config(tmp_path, 2, {"views": ["cam9"]})
    result = CliRunner().invoke(app, ["track", str(path), "--quiet"])
    assert result.exit_code != 0 and "init.shape.views" in result.output + result.stderr


def test_the_tracker_floor_term_costs_only_a_body_below_the_floor():
    # human.floor_weight: a body sunk 30 mm into the floor costs 3 x floor_weight more than the
    # same silhouettes' 1 - IoU; one standing on it or lifted costs nothing more; weight 0 is the
    # plain error, bit for bit.
    from hoitrack_cli.tracking.tracker import (
        FLOOR_MM,
        HumanSettings,
        human_error_function,
    )

    model = body_model()
    capture = Capture.open(SAMPLE / "walk_stick")
    cameras = [capture.camera(f"cam{i}") for i in (0, 2)]
    observed = [ObservedMask.from_mask(capture.silhouette(c.name, 0)) for c in cameras]
    stand = standing_pose(model)
    poses = np.stack([stand, stand, stand])
    poses[1, model.root_translation[2]] -= 3 * FLOOR_MM
    poses[2, model.root_translation[2]] += 50.0
    plain = human_error_function(model, cameras, observed)(poses)
    weighted = human_error_function(model, cameras, observed, floor_weight=0.01)(poses)
    assert weighted[1] - plain[1] == pytest.approx(0.03, abs=1e-9)
    assert weighted[0] == plain[0] and weighted[2] == plain[2]
    assert human_error_function(model, cameras, observed, floor_weight=0.0)(poses).tobytes() == plain.tobytes()
    with pytest.raises(ValueError, match="floor_weight"):
        HumanSettings(floor_weight=-1.0)


def test_the_track_summary_says_where_the_body_came_from(tmp_path):
    result = CliRunner().invoke(app, ["track", str(_config(tmp_path, 2, {"frames": 1, "rounds": 1})), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout[result.stdout.index("{"):])
    assert summary["subject"].startswith("init.shape: fitted on frames 0-0 of views cam0, cam2, cam4, cam6")
    text = CliRunner().invoke(app, ["track", str(_config(tmp_path, 2, {"frames": 1, "rounds": 1})), "--overwrite"])
    assert "body: init.shape" in text.output
