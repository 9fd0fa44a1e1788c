"""`hoitrack track`: the run over a capture, its results file, exit codes, resume, reproducibility.

The runs here are short (a few frames of the shipped grasp capture with small filters) so that
the file contents, not the tracking accuracy, are under test; the accuracy of the paper's
settings is measured by ``benchmarks/track_accuracy.py`` and reported in the issue note.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import interrupt_after, results_datasets
from oracle import dense_masks
from typer.testing import CliRunner

from hoitrack_cli.cli.app import app
from hoitrack_cli.io.config import load_config
from hoitrack_cli.io.results import Status, read_groundtruth, read_results
from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import forward_kinematics
from hoitrack_cli.models.stick import stick_model
from hoitrack_cli.pipeline import plan_run, run_plan

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
FAST = {"object": {"particles": 60, "layers": 3}, "human": {"particles": 30, "layers": 3}}


def _config(tmp_path: Path, name: str = "grasp", n_frames: int = 4, **changes) -> Path:
    data = {
        "capture": str(SAMPLE / name),
        "views": {"human": "cam0"},
        "frames": {"start": 0, "stop": n_frames},
        **FAST,
        "output": str(tmp_path / f"{name}.h5"),
        "compare": True,
        "seed": 3,
    }
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _run(*args: str):
    return CliRunner().invoke(app, ["track", *map(str, args)])


def _datasets(path: Path) -> dict[str, np.ndarray]:
    return results_datasets(path, checkpoint=True)


# --- an end-to-end run through the command line --------------------------------------------------


def test_track_writes_every_dataset_of_the_schema(tmp_path):
    config = _config(tmp_path)
    result = _run(config, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["frames"] == 4 and summary["complete"] and set(summary["runs"]) == {"object_context", "baseline"}

    results = read_results(tmp_path / "grasp.h5")
    assert results.frames.tolist() == [0, 1, 2, 3]
    assert results.views == tuple(f"cam{i}" for i in range(8))
    assert results.heldout_views == tuple(f"cam{i}" for i in range(1, 8))  # auto: all but the human view
    assert len(results.param_names) == 40 and results.seed == 3
    assert yaml.safe_load(results.config_yaml)["human"]["particles"] == 30
    for run in (results.human, results.baseline):
        assert run.pose.shape == (4, 40) and run.joints.shape == (4, len(results.joint_names), 3)
        assert np.isfinite(run.pose).all() and np.isfinite(run.error).all()
        # Eq. 7 is the mean of the per-view errors over the held-out views, exactly.
        assert np.allclose(run.error, run.error_per_view[:, 1:].mean(axis=1), rtol=0, atol=1e-12)
        # The joints are the stored poses' forward kinematics (the capture's body model).
        model = body_model({"scale": 1.03})
        ends = forward_kinematics(model, run.pose)[:, model.segment_index("l_forearm"), :3, 3]
        assert np.allclose(ends, run.joints[:, results.joint_names.index("l_elbow")], atol=1e-9)
    # The right hand holds the stick from frame 0 (the true contact state); the baseline knows no contact.
    assert (results.human.contact_prob[:, 1] > 0.5).all() and np.isfinite(results.human.contact[:, 1]).all()
    assert np.isnan(results.baseline.contact).all() and (results.baseline.rejections == 0).all()
    assert results.object_pose.shape == (4, 6) and np.isfinite(results.object_error).all()


def test_stored_eq7_matches_an_independent_dense_rendering(tmp_path):
    # Eq. 7 recomputed by the dense ray caster (tests/oracle.py), sharing nothing with the renderer
    # but the camera model: body and tracked stick rendered in each held-out view, IoU against the
    # capture's silhouette. Tolerance 0.01: the fast outline path and the oracle disagree by up
    # to ~0.003 in IoU per view (test_render's oracle comparison); 0.01 leaves room for that.
    from hoitrack_cli.io.capture import Capture

    assert _run(_config(tmp_path, n_frames=2)).exit_code == 0
    results = read_results(tmp_path / "grasp.h5")
    capture = Capture.open(SAMPLE / "grasp")
    model = body_model(capture.meta.subject)
    stick = stick_model(1200.0, 15.0)
    frame = 1
    transforms = forward_kinematics(model, results.human.pose[frame][None])[:, model.rendered]
    parts = np.concatenate([transforms, results.object_matrix[frame][None, None]], axis=1)
    cones = np.concatenate([model.cones[model.rendered], stick.cones])
    for v, view in enumerate(results.views):
        rendered = dense_masks(capture.camera(view), parts, cones)[0]
        observed = capture.silhouette(view, frame)
        iou = (rendered & observed).sum() / (rendered | observed).sum()
        assert abs((1.0 - iou) - results.human.error_per_view[frame, v]) < 0.01, view


# --- exit codes and errors before work ------------------------------------------------------------


def test_an_existing_results_file_needs_overwrite_or_resume(tmp_path):
    config = _config(tmp_path, n_frames=2)
    assert _run(config, "--quiet").exit_code == 0
    before = (tmp_path / "grasp.h5").read_bytes()
    refused = _run(config, "--quiet")
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr
    assert (tmp_path / "grasp.h5").read_bytes() == before
    assert _run(config, "--quiet", "--overwrite").exit_code == 0
    # --resume of a complete run: nothing to do, success.
    again = _run(config, "--resume", "--json")
    assert again.exit_code == 0 and json.loads(again.stdout)["tracked_frames"] == 0
    assert _run(config, "--resume", "--overwrite").exit_code == 2


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"views": {"human": "cam9"}}, "views.human: no view named 'cam9'"),
        ({"views": {"human": "cam0", "object": ["cam0", "camX"]}}, "views.object: no view named 'camX'"),
        ({"frames": {"start": 0, "stop": 500}}, "frames [0, 500) out of range"),
        ({"human": {"motion_model": "/nonexistent/motion.yaml"}}, "/nonexistent/motion.yaml"),
        ({"human": {"particles": 0}}, "human: particles: must be >= 1"),
        ({"compare": True, "human": {"object_context": False}}, "compare"),
    ],
)
def test_bad_input_exits_2_naming_the_key_and_writes_nothing(tmp_path, changes, message):
    result = _run(_config(tmp_path, **changes))
    assert result.exit_code == 2, result.output
    assert message in result.stderr
    assert not (tmp_path / "grasp.h5").exists()


def test_groundtruth_init_needs_a_groundtruth(tmp_path):
    import shutil

    capture = tmp_path / "nogt"
    shutil.copytree(SAMPLE / "grasp", capture)
    (capture / "groundtruth.h5").unlink()
    result = _run(_config(tmp_path, capture=str(capture)))
    assert result.exit_code == 2 and "no groundtruth.h5" in result.stderr


# --- reproducibility and resume -------------------------------------------------------------------


def test_same_seed_same_datasets_and_another_seed_differs(tmp_path):
    first, second, other = (tmp_path / n for n in ("a", "b", "c"))
    for folder, seed in ((first, 3), (second, 3), (other, 4)):
        folder.mkdir()
        assert _run(_config(folder, n_frames=3, seed=seed), "--quiet").exit_code == 0
    a, b, c = (_datasets(folder / "grasp.h5") for folder in (first, second, other))
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name
    assert a["human/pose"].tobytes() != c["human/pose"].tobytes()


def test_an_interrupted_run_keeps_its_frames_and_resumes_to_the_same_file(tmp_path):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole.mkdir(), cut.mkdir()
    assert _run(_config(whole, n_frames=5), "--quiet").exit_code == 0

    plan = plan_run(load_config(_config(cut, n_frames=5)))

    with pytest.raises(KeyboardInterrupt):
        run_plan(plan, progress=interrupt_after(2))
    partial = read_results(cut / "grasp.h5", allow_incomplete=True)
    assert not partial.complete and partial.frames.tolist() == [0, 1]

    result = _run(_config(cut, n_frames=5), "--resume", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["resumed_from_frames"] == 2 and summary["tracked_frames"] == 3
    a, b = _datasets(whole / "grasp.h5"), _datasets(cut / "grasp.h5")
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name  # the checkpoint makes resuming exact


def test_resume_refuses_another_config(tmp_path):
    plan = plan_run(load_config(_config(tmp_path, n_frames=4)))
    with pytest.raises(KeyboardInterrupt):
        run_plan(plan, progress=lambda step: (_ for _ in ()).throw(KeyboardInterrupt))
    result = _run(_config(tmp_path, n_frames=4, seed=9), "--resume")
    assert result.exit_code == 2 and "seed" in result.stderr


# --- the baseline switch and the object-free run --------------------------------------------------


def test_baseline_alone_has_no_contact_and_no_rejections(tmp_path):
    config = _config(tmp_path, n_frames=3, compare=False, human={"object_context": False})
    assert _run(config, "--quiet").exit_code == 0
    results = read_results(tmp_path / "grasp.h5")
    assert results.baseline is None
    assert np.isnan(results.human.contact).all() and (results.human.contact_prob == 0).all()
    assert (results.human.rejections == 0).all() and (results.human.status == 0).all()
    assert results.object_pose is not None  # the object is still tracked (and rendered in Eq. 7)


def test_no_object_views_tracks_the_human_alone(tmp_path):
    config = _config(tmp_path, n_frames=2, compare=False, views={"human": "cam0", "object": []})
    assert _run(config, "--quiet").exit_code == 0
    results = read_results(tmp_path / "grasp.h5")
    assert results.object_pose is None and np.isnan(results.human.contact).all()


def test_pose_file_init_places_the_stick_from_its_masks(tmp_path):
    # Without ground truth for the stick, it is placed from its masks (initialise_object) and the
    # contact state comes from Eq. 4's capture test: at grasp's frame 0 the right hand holds it.
    from hoitrack_cli.io.results import read_groundtruth

    truth = read_groundtruth(SAMPLE / "grasp" / "groundtruth.h5")
    pose_file = tmp_path / "pose.npy"
    np.save(pose_file, truth.human_pose[0])
    config = _config(tmp_path, n_frames=2, compare=False, init={"pose": str(pose_file)})
    assert _run(config, "--quiet").exit_code == 0
    results = read_results(tmp_path / "grasp.h5")
    assert np.linalg.norm(results.object_matrix[0, :3, 3] - truth.object_matrix[0, :3, 3]) < 30.0
    assert results.human.contact_prob[0, 1] > 0.5 and results.human.contact_prob[0, 0] < 0.5


def test_status_flags_follow_the_estimate():
    from hoitrack_cli.pipeline import frame_status
    from hoitrack_cli.tracking.tracker import HumanFrame

    base = dict(pose=np.zeros(40), contact=np.full(2, np.nan), contact_prob=np.zeros(2), ess=10.0, rejections=0,
                error=0.1)
    assert frame_status(HumanFrame(**base, at_bound=0)) == Status.OK
    flags = frame_status(HumanFrame(**base, at_bound=3, degenerate=True, empty=True))
    assert flags == Status.REJECTION_BOUND | Status.DEGENERATE_WEIGHTS | Status.EMPTY_SILHOUETTE


@pytest.mark.integration
def test_bootstrap_init_tracks_without_any_ground_truth(tmp_path):
    # init.bootstrap: the body searched on frame 0 from the visual hull, the stick placed from
    # its masks, the contact state from Eq. 4's capture test. The issue's target for the first
    # pose: within 100 mm mean joint error of the truth (initialise_bootstrap measured 30-66 mm
    # over the sample captures and seeds 0-2 at these default settings); the tracked frame 0
    # is one annealed step from it.
    from hoitrack_cli.evaluation.evaluate import joint_errors
    from hoitrack_cli.io.results import read_groundtruth

    # views: all, the search before issue 19: on the tracking view alone it lands 340-930 mm
    # away (no depth from one view; see the report of issue 19), which is not this target.
    config = _config(tmp_path, n_frames=1, compare=False, init={"bootstrap": {"views": "all"}})
    result = _run(config, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["init"].startswith("bootstrap") and summary["init_views"] == [f"cam{i}" for i in range(8)]
    results = read_results(tmp_path / "grasp.h5")
    truth = read_groundtruth(SAMPLE / "grasp" / "groundtruth.h5")
    body = [n for n in results.joint_names if n in body_model({}).joint_names]
    error = joint_errors(results.human.joints[:, [results.joint_names.index(n) for n in body]], body,
                         truth.joints[:1, [truth.joint_names.index(n) for n in body]], body)
    assert error[0] < 100.0
    assert results.human.contact_prob[0, 1] > 0.5


# --- a capture of RGB frames: masks made by the run, then tracked -------------------------------


def test_track_makes_missing_masks_from_rgb_frames_and_tracks(tmp_path):
    # A real-looking capture (tests/rgb_capture.py: textured floor and wall, shaded subject, red
    # stick, sensor noise) with frames and background plates but no masks. The run config's
    # masks: section makes them (cached into the capture), then the run tracks on them.
    from rgb_capture import render_scene, write_image_capture

    from hoitrack_cli.io.results import read_groundtruth

    scene = render_scene(frames=(0, 1, 2))
    capture = write_image_capture(tmp_path / "rgb", scene)
    assert not (capture / "cam0" / "silhouette").exists()
    truth = read_groundtruth(SAMPLE / "grasp" / "groundtruth.h5")
    np.save(tmp_path / "pose.npy", truth.human_pose[0])
    masks = {"method": "plate",
             "object_colours": [{"hue_deg": [340.0, 25.0], "saturation": [0.55, 1.0], "value": [0.2, 1.0]}]}
    config = _config(tmp_path, n_frames=3, compare=True, capture=str(capture), masks=masks,
                     init={"pose": str(tmp_path / "pose.npy")})
    result = _run(config, "--json")
    assert result.exit_code == 0, result.output
    assert len(list((capture / "cam3" / "silhouette").glob("*.png"))) == 3
    results = read_results(tmp_path / "grasp.h5")
    assert results.views == tuple(scene.views) and results.frames.tolist() == [0, 1, 2]
    assert (results.human.contact_prob[:, 1] > 0.5).all()  # the right hand found holding the stick
    # The stick placed from the colour masks (3 views) and tracked: within 40 mm of the truth.
    assert np.linalg.norm(results.object_matrix[0, :3, 3] - truth.object_matrix[0, :3, 3]) < 40.0
    bad = _run(_config(tmp_path, n_frames=3, capture=str(capture), masks={"methd": "plate"}), "--overwrite")
    assert bad.exit_code == 2 and "methd" in bad.stderr


# --- the results file never loses data (issue 15) -------------------------------------------------


def test_overwrite_refuses_the_runs_own_inputs(tmp_path):
    import shutil

    capture = tmp_path / "capture"
    shutil.copytree(SAMPLE / "grasp", capture)
    config = _config(tmp_path, n_frames=2, capture=str(capture))
    targets = {
        config: "the run config",
        capture / "calibration.yaml": "the capture's calibration",
        capture / "capture.yaml": "the capture's description",
        capture / "groundtruth.h5": "the capture's ground truth",
        capture / "cam3" / "object" / "000001.png": "a object mask of view cam3",
    }
    for target, what in targets.items():
        assert target.exists(), target
        before = target.read_bytes()
        result = _run(config, "-o", target, "--overwrite", "--quiet")
        assert result.exit_code == 2, (target, result.output)
        assert f"{target}: is {what}, an input of this run" in result.stderr
        assert target.read_bytes() == before


def test_overwrite_refuses_a_results_file_another_process_writes(tmp_path):
    import subprocess
    import sys

    config = _config(tmp_path, n_frames=2, compare=False)
    assert _run(config, "--quiet").exit_code == 0
    hold = "import sys, time, h5py; f = h5py.File(sys.argv[1], 'r+'); print('open', flush=True); time.sleep(60)"
    holder = subprocess.Popen([sys.executable, "-c", hold, str(tmp_path / "grasp.h5")], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        result = _run(config, "--overwrite", "--set", "frames.stop=1", "--quiet")
    finally:
        holder.kill()
        holder.wait()
    assert result.exit_code == 2
    assert f"open for writing in another process (process {holder.pid} holds it open" in result.stderr
    assert read_results(tmp_path / "grasp.h5").n_frames == 2


def test_a_run_stopped_before_its_first_frame_keeps_the_old_results(tmp_path, monkeypatch):
    from hoitrack_cli import pipeline

    config = _config(tmp_path, n_frames=2, compare=False)
    assert _run(config, "--quiet").exit_code == 0
    before = (tmp_path / "grasp.h5").read_bytes()
    entries = sorted(tmp_path.iterdir())

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline._Session, "start", interrupted)
    result = _run(config, "--overwrite", "--set", "seed=5", "--quiet")
    assert result.exit_code == 130
    assert (tmp_path / "grasp.h5").read_bytes() == before and sorted(tmp_path.iterdir()) == entries


def test_an_output_path_that_cannot_be_written_exits_2_before_work(tmp_path):
    config = _config(tmp_path, n_frames=2, compare=False)
    (tmp_path / "afile").write_text("x")
    result = _run(config, "-o", tmp_path / "afile" / "sub" / "r.h5", "--quiet")
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"r.h5: cannot write the results there: {tmp_path / 'afile'} is a file, not a folder" in result.stderr

    import os
    import subprocess

    locked = tmp_path / "readonly"
    locked.mkdir()
    if os.geteuid() == 0:  # root writes into a mode-555 folder: a read-only file system refuses it
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(locked)],
                              capture_output=True, check=False)
        if done.returncode != 0:
            pytest.skip("root here, and cannot mount a read-only tmpfs")
    else:
        locked.chmod(0o555)
    try:
        result = _run(config, "-o", locked / "r.h5", "--quiet")
    finally:
        if os.geteuid() == 0:
            subprocess.run(["umount", str(locked)], check=True)
    assert result.exit_code == 2, result.output
    assert f"r.h5: cannot write the results there: folder {locked} is not writable" in result.stderr


def test_a_full_disk_exits_1_keeping_its_frames_and_resume_continues(tmp_path, monkeypatch):
    from hoitrack_cli.io.results import runs

    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole.mkdir(), cut.mkdir()
    assert _run(_config(whole, n_frames=4, compare=False), "--quiet").exit_code == 0
    free = iter([10**12, 10**12])
    monkeypatch.setattr(runs, "_free_bytes", lambda folder: next(free, 1000))
    result = _run(_config(cut, n_frames=4, compare=False), "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: disk full writing {cut / 'grasp.h5'} after frame 1 (2 frames written and intact)" in result.stderr
    assert read_results(cut / "grasp.h5", allow_incomplete=True).frames.tolist() == [0, 1]
    monkeypatch.setattr(runs, "_free_bytes", lambda folder: 10**12)
    assert _run(_config(cut, n_frames=4, compare=False), "--resume", "--quiet").exit_code == 0
    a, b = _datasets(whole / "grasp.h5"), _datasets(cut / "grasp.h5")
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


# --- the bootstrap's views and the run labels (issue 19, items 5-6) -------------------------------


@pytest.mark.parametrize("views, expected, text", [
    ({}, ("cam0",), "on the tracking view cam0"),
    ({"views": "all"}, tuple(f"cam{i}" for i in range(8)), "on all views cam0, cam1"),
    ({"views": ["cam0", "cam3"]}, ("cam0", "cam3"), "on views cam0, cam3"),
])
def test_the_bootstrap_searches_the_tracking_views_by_default(tmp_path, views, expected, text):
    plan = plan_run(load_config(_config(tmp_path, n_frames=1, compare=False, init={"bootstrap": views})))
    assert plan.init.views == expected and text in plan.init.source
    if not views:  # the default: no held-out view is seen by the search
        assert not set(plan.init.views) & set(plan.heldout_views)


def test_an_unknown_bootstrap_view_is_refused_before_work(tmp_path):
    result = _run(_config(tmp_path, n_frames=1, compare=False, init={"bootstrap": {"views": ["cam9"]}}))
    assert result.exit_code == 2 and "init.bootstrap.views" in result.stderr and "cam9" in result.stderr


def test_init_views_are_recorded_in_the_results(tmp_path, monkeypatch):
    # The search itself is stubbed (it takes seconds): what is checked is what reaches the file.
    import hoitrack_cli.init.bootstrap as bootstrap

    seen = {}

    def fake(model, cameras, silhouettes, rng, *args, **kwargs):
        seen["cameras"] = [c.name for c in cameras]
        truth = read_groundtruth(SAMPLE / "grasp" / "groundtruth.h5")
        return truth.human_pose[0], None

    monkeypatch.setattr(bootstrap, "bootstrap_pose", fake)
    config = _config(tmp_path, n_frames=1, compare=False, views={"human": "cam0", "object": []},
                     init={"bootstrap": {}})
    result = _run(config, "--json")
    assert result.exit_code == 0, result.output
    assert seen["cameras"] == ["cam0"]  # the held-out views' masks never reach the search
    summary = json.loads(result.stdout)
    assert summary["init_views"] == ["cam0"] and list(summary["runs"]) == ["human"]
    results = read_results(tmp_path / "grasp.h5")
    assert results.init_views == ("cam0",) and results.attrs["init_views"] == ["cam0"]
    assert results.attrs["run_labels"] == ["human"] and results.attrs["runs"] == [""]


def test_the_text_summary_names_the_run_for_what_it_is(tmp_path):
    result = CliRunner().invoke(app, ["track", str(_config(tmp_path, n_frames=1, compare=False,
                                                           views={"human": "cam0", "object": []}))])
    assert result.exit_code == 0, result.output
    assert "human: mean Eq. 7 error" in result.stdout and "object_context" not in result.stdout


def test_compare_mode_keeps_the_object_context_labels(tmp_path):
    assert _run(_config(tmp_path, n_frames=1), "--quiet").exit_code == 0
    results = read_results(tmp_path / "grasp.h5")
    assert dict(results.run_labels) == {"": "object_context", "baseline": "baseline"}
    assert results.init_views == ()  # init.pose: groundtruth: nothing searched
