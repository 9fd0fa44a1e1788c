"""hoitrack_cli.evaluation.evaluate's results-file evaluation and the ``hoitrack evaluate`` command.

- Eq. 7 recomputed against an independent dense ray casting (tests/oracle.py) on a hand-built
  case, and against the stored values of a short end-to-end run (same renderer: exact);
- the ground-truth metrics on analytic cases (known offsets, rotations, contact timelines);
- comparisons and the table; bad, foreign and incomplete files exit 2; the --json keys.

The end-to-end run is 3 frames of the shipped grasp capture with small filters, made once per
module (a few seconds).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import typer
import yaml
from helpers import make_camera
from oracle import dense_masks
from typer.testing import CliRunner

from hoitrack_cli.cli.app import app as cli_app
from hoitrack_cli.cli.evaluate import evaluate_command, parse_frames, render_command, report_command
from hoitrack_cli.core.errors import InputError
from hoitrack_cli.core.geometry import make_transform
from hoitrack_cli.evaluation.evaluate import (
    JOINT_GROUPS,
    comparisons,
    evaluate_results,
    heldout_error,
    load_evaluation,
    mean_over_views,
    recompute_view_errors,
    sight_line_errors,
    summary_table,
    tracking_view,
)
from hoitrack_cli.io.config import config_from_dict
from hoitrack_cli.io.results import FrameRecord, GroundTruth, ResultsWriter, RunRecord, read_results
from hoitrack_cli.models.body import body_model, standing_pose
from hoitrack_cli.models.kinematic import forward_kinematics, joint_positions
from hoitrack_cli.models.stick import stick_model, stick_pose_to_matrix
from hoitrack_cli.pipeline import plan_run, run_plan

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
FAST = {"object": {"particles": 40, "layers": 2}, "human": {"particles": 20, "layers": 2}}

app = typer.Typer(pretty_exceptions_enable=False)
app.command("evaluate")(evaluate_command)
app.command("render")(render_command)
app.command("report")(report_command)
runner = CliRunner()


def short_run(folder: Path, n_frames: int = 3, seed: int = 1, name: str = "grasp") -> Path:
    """A tracked results file: ``n_frames`` of a shipped capture, small filters, compare mode."""
    data = {"capture": str(SAMPLE / name), "views": {"human": "cam0"}, "frames": {"start": 0, "stop": n_frames},
            **FAST, "output": str(folder / f"{name}.h5"), "compare": True, "seed": seed}
    plan = plan_run(config_from_dict(data))
    run_plan(plan)
    return plan.output


@pytest.fixture(scope="module")
def tracked(tmp_path_factory) -> Path:
    return short_run(tmp_path_factory.mktemp("run"))


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


# --- Eq. 7 recomputed -------------------------------------------------------------------------------


def test_recomputed_eq7_matches_an_independent_dense_ray_casting():
    # A hand-built case: the "observation" is the dense ray-cast silhouette of one pose (body and
    # stick), the estimate another (shifted 80 mm, an arm raised); the expected 1 - IoU is counted
    # pixel by pixel from the oracle's masks. Tolerance 0.01: the fast outline renderer and the
    # dense oracle differ by up to ~0.003 in IoU per view (test_render's oracle comparison).
    model = body_model()
    stick = stick_model(1200.0, 15.0)
    cameras = [make_camera((200, 150), 180.0, c, (0.0, 0.0, 1000.0), name=f"c{i}")
               for i, c in enumerate([(4000.0, 0.0, 1200.0), (0.0, -4000.0, 1500.0), (-2800.0, 2800.0, 900.0)])]
    truth = standing_pose(model)
    estimate = truth.copy()
    estimate[model.param_index("root_x")] += 80.0
    estimate[model.param_index("r_shoulder_abd")] = 1.2
    stick_matrix = stick_pose_to_matrix(np.array([300.0, 0.0, 1000.0, 1.5708, 1.5708, 0.0]))

    def parts(pose):
        body = forward_kinematics(model, pose[None])[:, model.rendered]
        return (np.concatenate([body, stick_matrix[None, None]], axis=1),
                np.concatenate([model.cones[model.rendered], stick.cones]))

    observed = [dense_masks(cam, *parts(truth))[0] for cam in cameras]
    predicted = [dense_masks(cam, *parts(estimate))[0] for cam in cameras]
    expected = np.array([1.0 - (p & o).sum() / (p | o).sum() for p, o in zip(predicted, observed)])
    assert expected.min() > 0.1  # the case is not trivial: the estimate is visibly off in every view

    got = recompute_view_errors(model, cameras, [observed, observed], np.stack([estimate, truth]),
                                np.stack([stick_matrix, stick_matrix]), stick.cones)
    assert got.shape == (2, 3)
    assert np.abs(got[0] - expected).max() < 0.01
    assert np.abs(got[1]).max() < 0.01  # the true pose against its own silhouette
    # One stick per run: the same sticks give the same errors; the truth's stick moved away
    # (out of every view's silhouette) raises the truth's error only.
    away = stick_matrix.copy()
    away[:3, 3] += [0.0, 0.0, 3000.0]
    per_run = recompute_view_errors(model, cameras, [observed], np.stack([estimate, truth])[:, None],
                                    np.stack([stick_matrix, away])[:, None], stick.cones)
    assert np.array_equal(per_run[0, 0], got[0]) and (per_run[1, 0] > got[1] + 0.02).all()
    with pytest.raises(ValueError, match="stick_matrices must have shape"):
        recompute_view_errors(model, cameras, [observed], truth[None], np.stack([stick_matrix] * 2)[:, None],
                              stick.cones)


def test_mean_over_views_is_heldout_error():
    rng = np.random.default_rng(0)
    per_view = rng.random((5, 4))
    views, held = ["a", "b", "c", "d"], ["b", "d"]
    means = mean_over_views(per_view, views, held)
    assert means.tolist() == [heldout_error(row, views, held) for row in per_view]
    assert np.isnan(mean_over_views(per_view, views, [])).all()
    with pytest.raises(ValueError, match="x"):
        mean_over_views(per_view, views, ["x"])


def test_stored_and_recomputed_eq7_agree_on_a_tracked_run(tracked):
    ev = load_evaluation(tracked)
    results = read_results(tracked)
    assert set(ev.runs) == {"object_context", "baseline"}
    for name, run in (("object_context", results.human), ("baseline", results.baseline)):
        r = ev.runs[name]
        # Same renderer, model and masks as the tracker: equal to round-off.
        assert np.abs(r.error - run.error).max() < 1e-12
        assert np.abs(r.error_per_view - run.error_per_view[:, 1:]).max() < 1e-12
        assert ev.summary()["runs"][name]["eq7"]["max_abs_diff"] < 1e-12
    # Chosen views: the mean over those columns of the stored per-view errors.
    two = load_evaluation(tracked, views=["cam2", "cam5"])
    stored = results.human.error_per_view[:, [2, 5]].mean(axis=1)
    assert np.allclose(two.main.stored_error, stored, rtol=0, atol=1e-12)
    assert np.allclose(two.main.error, stored, rtol=0, atol=1e-12)


def test_the_agreement_check_catches_another_capture(tracked):
    # The same poses scored on another sequence's masks must disagree visibly (the check can fail).
    result = invoke("evaluate", tracked, "--capture", SAMPLE / "walk_stick", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["evaluations"][0]["runs"]["object_context"]["eq7"]["max_abs_diff"] > 0.05
    assert any("differs from the stored" in w for w in summary["warnings"])


# --- ground-truth metrics on analytic cases -------------------------------------------------------


def _write_results(path: Path, poses: np.ndarray, object_matrices: np.ndarray, contact_prob: np.ndarray,
                   model, *, complete: bool = True, capture: str = "/nonexistent/capture") -> Path:
    n = len(poses)
    joints = joint_positions(model, forward_kinematics(model, poses))
    writer = ResultsWriter.create(
        path, param_names=model.param_names, joint_names=model.point_names,
        object_param_names=("x", "y", "z", "azimuth", "tilt", "roll"), views=("cam0", "cam1"),
        heldout_views=("cam1",), seed=0, config_yaml=yaml.safe_dump({"capture": capture}), runs=("", "baseline"),
        overwrite=True)
    with writer:
        for f in range(n):
            run = RunRecord(pose=poses[f], joints=joints[f], contact_prob=contact_prob[f], error=0.25 + 0.01 * f,
                            error_per_view=[0.1, 0.25 + 0.01 * f])
            base = RunRecord(pose=poses[f], joints=joints[f] + [0.0, 0.0, 20.0], contact_prob=[0.0, 0.0],
                             error=0.5, error_per_view=[0.2, 0.5])
            writer.append(FrameRecord(frame=f, runs={"": run, "baseline": base}, object_pose=np.zeros(6),
                                      object_matrix=object_matrices[f]))
        writer.close(complete=complete)
    return path


def _truth(model, poses, object_matrices, contact) -> GroundTruth:
    return GroundTruth(
        frames=np.arange(len(poses)), human_pose=poses, param_names=model.param_names,
        joints=joint_positions(model, forward_kinematics(model, poses)), joint_names=model.point_names,
        object_pose=np.zeros((len(poses), 6)), object_param_names=("x", "y", "z", "azimuth", "tilt", "roll"),
        object_matrix=object_matrices, contact=contact)


def test_ground_truth_metrics_on_an_analytic_case(tmp_path):
    model = body_model()
    n = 8
    truth_poses = np.repeat(standing_pose(model)[None], n, axis=0)
    poses = truth_poses.copy()
    poses[:, model.param_index("root_x")] += 30.0  # every point 30 mm off, along x
    poses[:, model.param_index("root_y")] += 40.0  # and 40 along y: 50 mm
    truth_matrices = np.repeat(np.eye(4)[None], n, axis=0)
    tilt = np.radians(30.0)
    rotation = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    matrices = np.repeat(make_transform(rotation, np.array([6.0, 8.0, 0.0]))[None], n, axis=0)  # 10 mm, 30 deg
    # Left hand grasps at frame 3 (truth); detected from frame 5. Right holds throughout, detected.
    contact = np.full((n, 2), np.nan)
    contact[3:, 0] = 100.0
    contact[:, 1] = -100.0
    prob = np.zeros((n, 2))
    prob[5:, 0] = 0.9
    prob[:, 1] = 0.8
    path = _write_results(tmp_path / "a.h5", poses, matrices, prob, model)
    ev = evaluate_results(read_results(path), truth=_truth(model, truth_poses, truth_matrices, contact))
    main = ev.main
    for group in ("all", *JOINT_GROUPS):
        assert np.allclose(main.joint_error[group], 50.0, atol=1e-9), group
    assert np.allclose(ev.baseline.joint_error["all"], np.sqrt(30**2 + 40**2 + 20**2), atol=1e-9)
    assert np.allclose(ev.object_centre_error, 10.0) and np.allclose(ev.object_axis_error, 30.0)
    assert main.contact_accuracy.tolist() == [6 / 8, 1.0]  # frames 3 and 4 wrong on the left
    assert main.detection_lag == [2, None]  # the right hand never grasps: held from the start
    s = ev.summary()
    assert s["object"]["centre_error_mm"] == {"mean": pytest.approx(10.0), "median": pytest.approx(10.0)}
    assert s["runs"]["object_context"]["detection_lag_frames"] == {"left": 2, "right": None}
    assert s["runs"]["baseline"]["contact_accuracy"] == {"left": 3 / 8, "right": 0.0}
    # No capture: the stored Eq. 7 only, over the held-out view cam1.
    assert s["runs"]["object_context"]["eq7"]["recomputed_mean"] is None
    assert s["runs"]["object_context"]["eq7"]["mean"] == pytest.approx(np.mean(0.25 + 0.01 * np.arange(n)))


def test_sight_line_split_on_an_analytic_case():
    # Camera at (0, 0, -1000); true points on its optical axis and off it. A point moved along
    # its own ray by 100 mm is all "along"; moved 30 mm sideways (perpendicular to the ray) is
    # all "across"; a general error splits as its projections, |e|^2 = along^2 + across^2.
    centre = np.array([0.0, 0.0, -1000.0])
    truth = np.array([[[0.0, 0.0, 2000.0], [300.0, 400.0, 1000.0], [0.0, 0.0, 0.0]]])
    ray = (truth[0, 1] - centre) / np.linalg.norm(truth[0, 1] - centre)
    sideways = np.cross(ray, [0.0, 0.0, 1.0])
    sideways /= np.linalg.norm(sideways)
    ours = truth.copy()
    ours[0, 0] += [0.0, 0.0, 100.0]  # along the optical axis = its ray
    ours[0, 1] += 30.0 * sideways
    ours[0, 2] += [30.0, 0.0, 40.0]  # on the axis: 40 along, 30 across
    names = ("a", "b", "c")
    split = sight_line_errors(ours, names, truth, names, centre)
    assert split["along"] == pytest.approx([(100.0 + 0.0 + 40.0) / 3])
    assert split["across"] == pytest.approx([(0.0 + 30.0 + 30.0) / 3])
    # Only the points both name count, in either order.
    split = sight_line_errors(ours[:, :2], ("a", "b"), truth[:, ::-1], ("c", "b", "a"), centre)
    assert split["along"] == pytest.approx([50.0]) and split["across"] == pytest.approx([15.0])
    with pytest.raises(ValueError, match="no point"):
        sight_line_errors(ours, ("x", "y", "z"), truth, names, centre)


def test_tracking_view_reads_the_stored_config():
    class Stored:
        def __init__(self, text):
            self.config_yaml = text

    assert tracking_view(Stored("views: {human: cam3}")) == "cam3"
    assert tracking_view(Stored("views: {human: [cam2]}")) == "cam2"
    assert tracking_view(Stored("views: {human: [cam2, cam3]}")) is None  # several: no one line of sight
    assert tracking_view(Stored("views: [")) is None


def test_ground_truth_without_the_results_frames_is_refused(tmp_path):
    model = body_model()
    poses = np.repeat(standing_pose(model)[None], 4, axis=0)
    path = _write_results(tmp_path / "a.h5", poses, np.repeat(np.eye(4)[None], 4, axis=0), np.zeros((4, 2)), model)
    truth = _truth(model, poses[:2], np.repeat(np.eye(4)[None], 2, axis=0), np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="no frame"):
        evaluate_results(read_results(path), truth=truth)


def _synthetic_grasp(tmp_path: Path, noise: str) -> Path:
    """31 frames of grasp at 203x153, the subject the tracker's own body (scale 1)."""
    subject = tmp_path / "subject.yaml"
    subject.write_text("scale: 1.0\n")
    folder = tmp_path / f"grasp_{noise}"
    result = CliRunner().invoke(cli_app, ["synth", "grasp", "-o", str(folder), "--frames", "31", "--noise", noise,
                                          "--resolution", "203x153", "--subject", str(subject), "-q"])
    assert result.exit_code == 0, result.output
    return folder


def test_the_true_pose_eq7_is_the_floor_the_masks_leave(tmp_path):
    # Noise-free masks of the tracker's own body: the true pose scores ~0 (the renderer against
    # the ray caster that drew the masks: <= ~0.003 per view, so 0.01 is the bound). With the
    # medium segmentation noise of the sample data the same poses score far above it: the floor
    # is the masks', not the tracker's.
    from hoitrack_cli.io.capture import Capture
    from hoitrack_cli.io.results import read_groundtruth

    frames = 3
    floors = {}
    for noise in ("none", "medium"):
        folder = _synthetic_grasp(tmp_path, noise)
        capture = Capture.open(folder)
        truth = read_groundtruth(capture.groundtruth)
        model = body_model(capture.meta.subject)
        # "Tracked" poses: the truth itself (and the true stick), so the run's Eq. 7 must equal the floor.
        path = _write_results(tmp_path / f"{noise}.h5", truth.human_pose[:frames], truth.object_matrix[:frames],
                              np.zeros((frames, 2)), model, capture=str(folder))
        ev = evaluate_results(read_results(path), capture=capture, truth=truth)
        assert ev.truth_error.shape == (frames,)
        assert np.abs(ev.truth_error - ev.main.error).max() < 1e-12
        floors[noise] = ev.summary()["groundtruth_eq7"]["mean"]
    assert floors["none"] < 0.01
    assert floors["medium"] > 0.05


def test_no_floor_without_a_ground_truth(tracked):
    ev = evaluate_results(read_results(tracked))  # no capture, no truth
    assert ev.truth_error is None and ev.summary()["groundtruth_eq7"] is None


# --- comparisons and the table ------------------------------------------------------------------


def _summary(label, eq7, joints, baseline=None):
    def run(e, j):
        return {"eq7": {"mean": e, "mean_from_frame_20": e}, "joint_error_mm": {"all": {"mean": j}, "arms": {"mean": j}}}
    runs = {"object_context": run(eq7, joints)}
    if baseline:
        runs["baseline"] = run(*baseline)
    return {"label": label, "runs": runs}


def test_comparisons_are_ratios_of_errors():
    one = _summary("a", 0.2, 50.0, baseline=(0.4, 100.0))
    two = _summary("b", 0.3, 25.0)
    pairs = comparisons([one, two])
    assert [(p["run"], p["reference"]) for p in pairs] == [("a:object_context", "a:baseline"),
                                                           ("b:object_context", "a:object_context")]
    assert pairs[0]["ratios"] == {"eq7.mean": 0.5, "eq7.mean_from_frame_20": 0.5, "joint_error_mm.all.mean": 0.5,
                                  "joint_error_mm.arms.mean": 0.5}
    assert pairs[1]["ratios"]["eq7.mean"] == pytest.approx(1.5)
    assert pairs[1]["ratios"]["joint_error_mm.all.mean"] == pytest.approx(0.5)
    header, rows = summary_table([one])
    assert header == ["metric", "object context", "baseline", "ratio"]
    eq7_row = next(r for r in rows if r[0] == "Eq. 7 mean")
    assert eq7_row == ["Eq. 7 mean", "0.200", "0.400", "0.50"]


def test_parse_frames():
    frames = np.arange(5, 15)
    assert frames[parse_frames("7:10", frames)].tolist() == [7, 8, 9]
    assert frames[parse_frames(":7", frames)].tolist() == [5, 6]
    assert frames[parse_frames("13:", frames)].tolist() == [13, 14]
    assert frames[parse_frames("9", frames)].tolist() == [9]
    for bad in ("a:b", "20:30"):
        with pytest.raises(InputError):
            parse_frames(bad, frames)


# --- the command line -----------------------------------------------------------------------------


def test_evaluate_json_keys_and_text_table(tracked, tmp_path):
    result = invoke("evaluate", tracked, "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert set(out) == {"evaluations", "comparisons", "plots", "warnings"}
    (ev,) = out["evaluations"]
    assert set(ev) == {"file", "label", "complete", "frames", "first_frame", "last_frame", "capture",
                       "groundtruth", "views", "eq7_heldout", "object", "groundtruth_eq7", "runs"}
    assert ev["frames"] == 3 and ev["views"] == [f"cam{i}" for i in range(1, 8)] and ev["eq7_heldout"] is True
    assert set(ev["groundtruth_eq7"]) == {"mean", "mean_from_frame_20"}
    assert 0.05 < ev["groundtruth_eq7"]["mean"] < 0.5  # the shipped masks' noise: far from 0, far from 1
    assert ev["groundtruth_eq7"]["mean_from_frame_20"] is None  # 3 frames: none from frame 20
    assert set(ev["runs"]) == {"object_context", "baseline"}
    run = ev["runs"]["object_context"]
    assert set(run) == {"eq7", "joint_error_mm", "joint_error_sight_mm", "contact_accuracy", "detection_lag_frames",
                        "contact_frames", "flagged_frames", "lost_frames", "recovered_frames", "judged_lost_frames",
                        "lost_by_truth_frames", "confidence"}
    # The joint error's lost frames (> 150 mm) are counted against the truth; recovery was off.
    assert run["lost_frames"] == run["recovered_frames"] == 0 and 0 <= run["lost_by_truth_frames"] <= 3
    assert set(run["confidence"]) == {"mean", "min"} and 0 <= run["confidence"]["min"] <= 1
    sight, joints = run["joint_error_sight_mm"], run["joint_error_mm"]["all"]
    assert set(sight) == {"along", "across"} and set(sight["along"]) == {"mean", "median"}
    # Each point's error is at least its along and its across part, and at most their sum.
    assert max(sight["along"]["mean"], sight["across"]["mean"]) <= joints["mean"] + 1e-9
    assert joints["mean"] <= sight["along"]["mean"] + sight["across"]["mean"] + 1e-9
    assert set(run["eq7"]) == {"mean", "mean_from_frame_20", "stored_mean", "stored_mean_from_frame_20",
                               "recomputed_mean", "max_abs_diff"}
    assert set(run["joint_error_mm"]) == {"all", *JOINT_GROUPS}
    assert set(run["contact_accuracy"]) == {"left", "right"}
    assert set(ev["object"]) == {"centre_error_mm", "axis_error_deg"}
    assert out["comparisons"][0]["run"] == "grasp:object_context"
    assert out["comparisons"][0]["reference"] == "grasp:baseline"
    assert out["plots"] == [] and out["warnings"] == []

    text = invoke("evaluate", tracked, tracked.parent / "grasp.h5", "--views", "cam1,cam3")
    assert text.exit_code == 0, text.output
    assert "Eq. 7 mean" in text.stdout and "3D joint error mm, mean" in text.stdout
    assert "cam1, cam3" in text.stdout and "ratio" in text.stdout


def test_evaluate_several_files_side_by_side(tracked, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(tracked, other / "second.h5")
    result = invoke("evaluate", tracked, other / "second.h5", "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert [e["label"] for e in out["evaluations"]] == ["grasp", "second"]
    cross = out["comparisons"][-1]
    assert cross["run"] == "second:object_context" and cross["reference"] == "grasp:object_context"
    assert cross["ratios"]["eq7.mean"] == pytest.approx(1.0)  # the same run twice


def _corrupt(src: Path, dst: Path, edit) -> Path:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


@pytest.mark.parametrize("case", ["missing", "not_hdf5", "groundtruth", "schema", "no_group"])
def test_bad_results_files_exit_2_with_a_clear_message(tracked, tmp_path, case):
    if case == "missing":
        path, message = tmp_path / "nope.h5", "no such file"
    elif case == "not_hdf5":
        path, message = tmp_path / "text.h5", "not an HDF5 file"
        path.write_text("hello")
    elif case == "groundtruth":
        path, message = SAMPLE / "grasp" / "groundtruth.h5", "not a tracking results file"
    elif case == "schema":
        path = _corrupt(tracked, tmp_path / "s.h5", lambda f: f.attrs.modify("schema_version", 99))
        message = "schema version 99 is newer"
    else:
        path = _corrupt(tracked, tmp_path / "g.h5", lambda f: f.__delitem__("baseline/eval"))
        message = "group /baseline/eval is missing"
    for command in (["evaluate", path], ["report", path, "-o", tmp_path / "r.html"],
                    ["render", path, "--view", "cam0", "-o", tmp_path / "frames"]):
        result = invoke(*command)
        assert result.exit_code == 2, (command, result.output)
        assert message in result.stderr and "Traceback" not in result.output


def test_incomplete_file_needs_allow_incomplete(tmp_path):
    model = body_model({"scale": 1.03})
    poses = np.repeat(standing_pose(model)[None], 3, axis=0)
    path = _write_results(tmp_path / "cut.h5", poses, np.repeat(np.eye(4)[None], 3, axis=0), np.zeros((3, 2)), model,
                          complete=False, capture=str(SAMPLE / "grasp"))
    refused = invoke("evaluate", path)
    assert refused.exit_code == 2 and "incomplete" in refused.stderr and "--allow-incomplete" in refused.stderr
    allowed = invoke("evaluate", path, "--allow-incomplete", "--json", "--views", "cam1")
    assert allowed.exit_code == 0, allowed.output
    out = json.loads(allowed.stdout)
    assert out["evaluations"][0]["complete"] is False and out["evaluations"][0]["frames"] == 3
    assert "incomplete" in allowed.stderr and "--allow-incomplete" in allowed.stderr


def test_a_missing_capture_exits_2_and_names_the_option(tmp_path):
    model = body_model()
    poses = np.repeat(standing_pose(model)[None], 2, axis=0)
    path = _write_results(tmp_path / "a.h5", poses, np.repeat(np.eye(4)[None], 2, axis=0), np.zeros((2, 2)), model)
    result = invoke("evaluate", path)
    assert result.exit_code == 2 and "/nonexistent/capture" in result.stderr and "--capture" in result.stderr
    unknown_view = invoke("evaluate", path, "--capture", SAMPLE / "grasp", "--views", "cam9")
    assert unknown_view.exit_code == 2 and "cam9" in unknown_view.stderr


# --- labels that follow the run (issue 19, item 6) ----------------------------------------------------


@pytest.fixture(scope="module")
def alone(tmp_path_factory) -> Path:
    """Two frames of grasp tracked without an object (views.object: [])."""
    folder = tmp_path_factory.mktemp("alone")
    data = {"capture": str(SAMPLE / "grasp"), "views": {"human": "cam0", "object": []},
            "frames": {"start": 0, "stop": 2}, **FAST, "output": str(folder / "alone.h5"), "compare": False, "seed": 1}
    plan = plan_run(config_from_dict(data))
    run_plan(plan)
    return plan.output


def test_a_run_without_an_object_is_labelled_human_everywhere(alone, tmp_path):
    assert read_results(alone).label("") == "human"
    result = invoke("evaluate", alone, "--json", "--plot", tmp_path / "plots")
    assert result.exit_code == 0, result.output
    (summary,) = json.loads(result.stdout)["evaluations"]
    assert list(summary["runs"]) == ["human"]
    assert "object_context" not in result.stdout
    # no contact to plot without an object: no contact_probability.png
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["eq7_error.png", "joint_error.png"]
    text = invoke("evaluate", alone)
    assert text.exit_code == 0 and "object context" not in text.stdout and "human" in text.stdout


def test_render_and_export_accept_the_new_name_and_refuse_the_old_one(alone, tmp_path):
    bad = invoke("render", alone, "--view", "cam1", "-o", tmp_path / "frames", "--run", "object_context")
    assert bad.exit_code == 2 and "main run" in bad.output and "'human'" in bad.output
    ok = invoke("render", alone, "--view", "cam1", "-o", tmp_path / "frames", "--run", "human", "--frames", "0", "-q")
    assert ok.exit_code == 0, ok.output


def test_the_overlay_of_a_run_without_an_object_has_no_object_caption_or_key(alone, monkeypatch):
    from hoitrack_cli.cli import evaluate as cli_evaluate
    from hoitrack_cli.evaluation import overlay
    from hoitrack_cli.io.capture import Capture

    keys = []
    monkeypatch.setattr(overlay, "put_legend", lambda image, groups=(): keys.append(tuple(groups)) or image)
    results = read_results(alone)
    drawer = cli_evaluate._Drawer(results, Capture.open(SAMPLE / "grasp"), "cam1", "", "masks", "fill", 0.5)
    assert drawer.run_title == "human alone (no object)"
    drawer.draw(0)
    assert keys == [("torso", "left", "right")]


def test_files_written_before_the_labels_read_as_object_context(tracked, tmp_path):
    old = tmp_path / "old.h5"
    shutil.copy(tracked, old)
    with h5py.File(old, "r+") as f:
        del f.attrs["run_labels"], f.attrs["init_views"]
    result = invoke("evaluate", old, "--json")
    assert result.exit_code == 0, result.output
    (summary,) = json.loads(result.stdout)["evaluations"]
    assert list(summary["runs"]) == ["object_context", "baseline"]
