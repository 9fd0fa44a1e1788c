"""Motion prediction of the human filter (``human.predict``): a damped constant-velocity shift
before Eq. 2's diffusion, kept inside the limits and under the contact constraints, saved with the
filter's state so a resumed run stays exact, and off by default."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import interrupt_after, results_datasets
from typer.testing import CliRunner

from hoitrack_cli.cli.app import app
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.config import load_config
from hoitrack_cli.io.motion_file import read_motion_model
from hoitrack_cli.io.results import read_groundtruth, read_results
from hoitrack_cli.models.body import body_model
from hoitrack_cli.pipeline import plan_run, run_plan
from hoitrack_cli.render.spans import ObservedMask
from hoitrack_cli.tracking.contact import contact_errors
from hoitrack_cli.tracking.motion import (
    predicted_columns,
    shift_particles,
    velocity_shift,
)
from hoitrack_cli.tracking.tracker import HumanFilter, HumanSettings

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"
MODEL = body_model()
NAMES = list(MODEL.param_names)
FAST = {"object": {"particles": 60, "layers": 3}, "human": {"particles": 30, "layers": 3}}


# --- the shift ---------------------------------------------------------------------------------


def test_velocity_shift_is_the_damped_step_with_root_angles_wrapped():
    periodic = np.array([False, True, True])
    previous = np.array([100.0, np.pi - 0.1, 0.2])
    last = np.array([160.0, -np.pi + 0.1, 0.5])  # the yaw crossed +-pi by 0.2 rad
    shift = velocity_shift(previous, last, 0.5, periodic)
    np.testing.assert_allclose(shift, [30.0, 0.1, 0.15], atol=1e-12)
    with pytest.raises(ValueError, match="damping"):
        velocity_shift(previous, last, 1.5, periodic)


def test_shift_particles_reflects_into_the_limits_and_leaves_the_contact_columns():
    particles = np.array([[0.0, 0.9, 5.0, np.nan], [0.0, 0.2, np.nan, -3.0]])
    limits = np.array([[-np.inf, np.inf], [-1.0, 1.0]])
    out = shift_particles(particles, np.array([10.0, 0.3]), limits)
    np.testing.assert_allclose(out[:, :2], [[10.0, 0.8], [10.0, 0.5]])  # 0.9 + 0.3 = 1.2 -> 0.8
    np.testing.assert_array_equal(out[:, 2:], particles[:, 2:])


def test_root_velocity_moves_the_root_only():
    columns = predicted_columns("root_velocity", NAMES)
    assert [NAMES[i] for i in np.flatnonzero(columns)] == ["root_x", "root_y", "root_z", "root_yaw", "root_pitch",
                                                           "root_roll"]
    assert predicted_columns("velocity", NAMES).all() and not predicted_columns("none", NAMES).any()


# --- the filter: a constant-velocity translation extrapolated ----------------------------------------


def _filter(predict: str, damping: float = 1.0, **settings) -> HumanFilter:
    std = read_motion_model(ROOT / "configs" / "motion_body40.yaml").std_at(30.0)
    pose = read_groundtruth(SAMPLE / "walk_stick" / "groundtruth.h5").human_pose[0]
    settings = HumanSettings(particles=30, layers=2, object_context=False, predict=predict, predict_damping=damping,
                             **settings)
    return HumanFilter(MODEL, [], pose, np.full(2, np.nan), std, None, None, settings)


@pytest.mark.parametrize("predict", ["velocity", "root_velocity"])
def test_a_constant_velocity_translation_moves_the_set_to_the_extrapolated_pose(predict):
    # Two estimates 110 mm apart along x and 20 mm up (a run's step): with damping 1 the set's
    # mean after the shift is the pose extrapolated one step further; with damping 0.8, 80 % of
    # the step; without prediction it stays where it was.
    for choice, damping, expected_step in ((predict, 1.0, 1.0), (predict, 0.8, 0.8), ("none", 1.0, 0.0)):
        tracker = _filter(choice, damping)
        start = tracker.particles[0, : tracker.dim].copy()
        step = np.zeros(tracker.dim)
        step[[NAMES.index("root_x"), NAMES.index("root_z")]] = [110.0, 20.0]
        last = start + step
        offsets = np.random.default_rng(0).normal(0.0, 0.01, (15, tracker.dim))
        tracker.particles[:, : tracker.dim] = last + np.concatenate([offsets, -offsets])  # mean exactly ``last``
        tracker.history = np.stack([start, last])
        tracker._predict()
        mean = tracker.particles[:, : tracker.dim].mean(axis=0)
        np.testing.assert_allclose(mean, last + expected_step * step, atol=1e-9)
        assert np.isnan(tracker.particles[:, tracker.dim:]).all()


def test_the_adaptive_std_widens_the_predicted_columns_by_the_speed_in_quadrature():
    # root_x moved 120 mm and the left knee 0.3 rad in the last frame: with predict_widen 0.5 the
    # root's std becomes sqrt(std^2 + 60^2); root_velocity leaves the knee's (not predicted) as
    # it was, and so does every column with widen 0.
    std = read_motion_model(ROOT / "configs" / "motion_body40.yaml").std_at(30.0)
    x, knee = NAMES.index("root_x"), NAMES.index("l_knee_flex")
    for widen, predict in ((0.5, "root_velocity"), (0.5, "velocity"), (0.0, "velocity")):
        tracker = _filter(predict, 0.8, predict_widen=widen)
        last = tracker.particles[0, : tracker.dim].copy()
        step = np.zeros(tracker.dim)
        step[[x, knee]] = [120.0, 0.3]
        tracker.history = np.stack([last - step, last])
        frame_std = tracker._predict()
        expected = np.concatenate([std, [0.0, 0.0]])
        expected[x] = np.hypot(std[x], widen * 120.0)
        if predict == "velocity":
            expected[knee] = np.hypot(std[knee], widen * 0.3)
        np.testing.assert_allclose(frame_std, expected, rtol=1e-12)


def test_no_shift_before_two_estimates_nor_right_after_a_reseed():
    tracker = _filter("velocity")
    before = tracker.particles.copy()
    tracker._predict()  # no estimate yet
    np.testing.assert_array_equal(tracker.particles, before)
    pose = tracker.particles[0, : tracker.dim] + 50.0
    tracker.history = np.stack([pose - 100.0, pose])
    tracker.reseed(pose, np.full(2, np.nan))  # a re-initialised body: the lost estimates' step is no velocity
    reseeded = tracker.particles.copy()
    tracker._predict()
    np.testing.assert_array_equal(tracker.particles, reseeded)


class _Recorder:
    """A proposal hook that keeps the particles it was given at layer 0, delegating the rest."""

    def __init__(self, proposal) -> None:
        self.proposal, self.layer0, self.std0 = proposal, [], []

    def __call__(self, particles, std, rng, layer):
        if layer == 0:
            self.layer0.append(np.array(particles))
            self.std0.append(np.array(std))
        return self.proposal(particles, std, rng, layer)

    def __getattr__(self, name):
        return getattr(self.proposal, name)


def test_the_shift_reaches_the_first_layer_and_a_held_hand_still_holds_the_stick():
    # walk_stick: the right hand holds the stick. A predicted step of 150 mm sideways (beyond
    # T_E = 100 mm) goes into the temporal layer's proposal, whose Eq. 5 K and rejection sampling
    # then bring every held hand back within T_E of this frame's stick. The adaptive std
    # (predict_widen 0.5) reaches the same layer: root_y's std is sqrt(std^2 + 75^2) there.
    truth = read_groundtruth(SAMPLE / "walk_stick" / "groundtruth.h5")
    capture = Capture.open(SAMPLE / "walk_stick")
    cameras = [capture.camera(v) for v in ("cam0", "cam2", "cam4", "cam6")]
    std = read_motion_model(ROOT / "configs" / "motion_body40.yaml").std_at(30.0)
    settings = HumanSettings(particles=30, layers=2, predict="velocity", predict_damping=1.0, flip_probability=0.0,
                             predict_widen=0.5)
    tracker = HumanFilter(MODEL, cameras, truth.human_pose[0], truth.contact[0], std, 1200.0, 15.0, settings)
    rng = np.random.default_rng(0)

    def observed(t):
        return [ObservedMask.from_mask(capture.silhouette(v, t)) for v in ("cam0", "cam2", "cam4", "cam6")]

    for t in range(2):
        tracker.step(observed(t), truth.object_matrix[t], rng)
    recorder = _Recorder(tracker.proposal)
    tracker.proposal = recorder
    step = np.zeros(tracker.dim)
    step[NAMES.index("root_y")] = 150.0
    tracker.history = np.stack([tracker.history[1] - step, tracker.history[1]])
    before = np.average(tracker.particles[:, 1], weights=tracker.weights)  # root_y
    tracker.step(observed(2), truth.object_matrix[2], rng)
    assert abs(recorder.layer0[0][:, 1].mean() - (before + 150.0)) < 20.0  # resampled, then shifted
    np.testing.assert_allclose(recorder.std0[0][1], np.hypot(std[1], 75.0), rtol=1e-9)
    held = np.isfinite(tracker.particles[:, -1])
    assert held.mean() > 0.9
    e = contact_errors(MODEL, tracker.particles[held, :-2], tracker.particles[held, -2:], truth.object_matrix[2],
                       15.0)
    assert np.nanmax(e) < 100.0


def test_settings_refuse_an_unknown_prediction_and_a_damping_out_of_range():
    with pytest.raises(ValueError, match="predict"):
        HumanSettings(predict="second_order")
    with pytest.raises(ValueError, match="predict_damping"):
        HumanSettings(predict="velocity", predict_damping=-0.1)
    with pytest.raises(ValueError, match="predict_widen"):
        HumanSettings(predict="velocity", predict_widen=float("nan"))
    assert HumanSettings().predict == "none"
    assert "history" not in _filter("none").state()


# --- the run over a capture: default unchanged, resume exact ------------------------------------------


def _config(tmp_path: Path, n_frames: int, human: dict | None = None) -> Path:
    data = {"capture": str(SAMPLE / "grasp"), "views": {"human": ["cam0", "cam2"]},
            "frames": {"start": 0, "stop": n_frames}, **FAST, "output": str(tmp_path / "grasp.h5"),
            "compare": False, "seed": 3}
    data["human"] = {**data["human"], **(human or {})}
    path = tmp_path / "grasp.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _track(config: Path):
    return CliRunner().invoke(app, ["track", str(config), "--quiet"])


def test_the_default_is_eq2_and_a_zero_damping_changes_nothing(tmp_path):
    # damping 0 takes the whole prediction path (history, shift, reflection) with a zero shift:
    # it must reproduce the default run bit for bit (no extra random draw, no moved particle);
    # damping 0.8 must not.
    runs = {"default": None, "zero": {"predict": "velocity", "predict_damping": 0.0},
            "on": {"predict": "velocity", "predict_damping": 0.8}}
    results = {}
    for name, human in runs.items():
        folder = tmp_path / name
        folder.mkdir()
        assert _track(_config(folder, 4, human)).exit_code == 0
        results[name] = results_datasets(folder / "grasp.h5")
    assert results["default"].keys() == results["zero"].keys()
    for key in results["default"]:
        if key != "meta/config_yaml" and "config" not in key:
            assert results["default"][key].tobytes() == results["zero"][key].tobytes(), key
    assert results["default"]["human/pose"].tobytes() != results["on"]["human/pose"].tobytes()


@pytest.mark.parametrize("predict", ["velocity", "root_velocity"])
def test_an_interrupted_run_with_prediction_resumes_to_the_same_file(tmp_path, predict):
    # Interrupted after 2 frames: frame 2 is the first to predict, from the two estimates the
    # checkpoint must carry.
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole.mkdir(), cut.mkdir()
    human = {"predict": predict}
    assert _track(_config(whole, 5, human)).exit_code == 0
    plan = plan_run(load_config(_config(cut, 5, human)))

    with pytest.raises(KeyboardInterrupt):
        run_plan(plan, progress=interrupt_after(2))
    assert read_results(cut / "grasp.h5", allow_incomplete=True).frames.tolist() == [0, 1]
    result = CliRunner().invoke(app, ["track", str(_config(cut, 5, human)), "--resume", "--quiet"])
    assert result.exit_code == 0, result.output
    a, b = results_datasets(whole / "grasp.h5"), results_datasets(cut / "grasp.h5")
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key


def test_an_unknown_prediction_in_the_config_is_refused_naming_the_key(tmp_path):
    result = _track(_config(tmp_path, 2, {"predict": "quadratic"}))
    assert result.exit_code == 2 and "predict" in result.output + result.stderr
