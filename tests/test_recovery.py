"""Loss detection and recovery of the body (issue 16, item 6): hoitrack_cli.tracking.confidence,
hoitrack_cli.init.recovery, and ``human.recovery`` in a run.

The detector's decisions are checked on constructed indicators whose ratios are known in closed
form; the re-initialisation on clean silhouettes of a known pose; and the whole mechanism on a
deliberate loss: the shipped walk_stick capture tracked on 4 views, the particle set replaced at
frame K by the true pose turned 90 degrees and moved 300 mm. Without recovery the filter stays
there (a measured 200-330 mm mean joint error over the next 8 frames); with it the frame is
flagged lost and recovered and the error returns below 80 mm.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import interrupt_after, results_datasets

from hoitrack_cli.evaluation.evaluate import evaluate_results
from hoitrack_cli.init.recovery import (
    capture_test,
    recover_pose,
    recovered_contact,
    recovery_starts,
)
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.config import RecoveryConfig, load_config
from hoitrack_cli.io.results import (
    FrameRecord,
    ResultsWriter,
    RunRecord,
    Status,
    read_groundtruth,
    read_results,
)
from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import forward_kinematics, joint_positions
from hoitrack_cli.pipeline import _Session, plan_run
from hoitrack_cli.render.spans import ObservedMask, render_masks
from hoitrack_cli.tracking.confidence import (
    LossDetector,
    LossThresholds,
    assess,
    max_joint_speed,
    view_spread,
)
from hoitrack_cli.tracking.tracker import human_error_function

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
T = LossThresholds()  # fit_max 0.6, fit_ratio 1.8, spread_max 0.4, ess_min 0.05, speed 15 m/s


# --- the detector's decisions -------------------------------------------------------------------


def test_a_good_frame_has_the_margin_to_its_nearest_threshold():
    # fits 0.2, 0.3: fit 0.25 -> 0.25/0.6; relative 0.25/(1.8*0.25) = 0.556; spread 0.1/0.4 = 0.25;
    # ESS 0.05/0.5 = 0.1; speed 4500/15000 = 0.3. The largest ratio is 0.556.
    verdict = assess(np.array([0.2, 0.3]), 0.5, 4500.0, 0.25, T)
    assert not verdict.lost and verdict.reasons == ()
    np.testing.assert_allclose(verdict.ratios, [0.25 / 0.6, 0.25 / 0.45, 0.25, 0.1, 0.3])
    assert verdict.confidence == pytest.approx(1 - 0.25 / 0.45)
    np.testing.assert_allclose(verdict.terms, [0.25, 0.1, 0.5, 4500.0])


@pytest.mark.parametrize("fits, ess, speed, reference, reason", [
    ([0.65, 0.65], 0.5, 0.0, np.nan, "fit"),            # above fit_max, no reference yet
    ([0.4, 0.4], 0.5, 0.0, 0.2, "fit_ratio"),           # 0.4 > 1.8 x 0.2 though below fit_max
    ([0.1, 0.55], 0.5, 0.0, 0.3, "view_spread"),        # mean 0.325 fair, the views disagree by 0.45
    ([0.2, 0.2], 0.02, 0.0, 0.2, "ess_fraction"),       # 0.05 / 0.02 = 2.5
    ([0.2, 0.2], 0.5, 18000.0, 0.2, "joint_speed"),     # a joint 600 mm in a frame at 30 fps
])
def test_each_indicator_alone_says_lost(fits, ess, speed, reference, reason):
    verdict = assess(np.array(fits), ess, speed, reference, T)
    assert verdict.lost and verdict.reasons == (reason,) and verdict.confidence == 0.0


def test_indicators_that_do_not_apply_are_no_test():
    # One view: no spread; no previous frame: no speed; no good frame yet: no relative fit.
    verdict = assess(np.array([0.5]), 0.5, np.nan, np.nan, T)
    assert np.isnan(verdict.terms[1]) and np.isnan(verdict.ratios[[1, 2, 4]]).all()
    assert not verdict.lost and verdict.confidence == pytest.approx(1 - 0.5 / 0.6)
    assert np.isnan(view_spread(np.array([0.3])))
    assert np.isnan(max_joint_speed(np.zeros((3, 3)), None, 30.0))
    # A zero ESS is the worst case, not a skipped test.
    assert assess(np.array([0.2]), 0.0, np.nan, np.nan, T).reasons == ("ess_fraction",)


def test_joint_speed_is_the_fastest_joint_times_the_frame_rate():
    previous = np.zeros((3, 3))
    joints = previous.copy()
    joints[1] = [30.0, 40.0, 0.0]  # 50 mm
    assert max_joint_speed(joints, previous, 25.0) == pytest.approx(1250.0)


def test_the_reference_is_the_median_of_the_good_frames_only():
    detector = LossDetector(LossThresholds(window=3), fps=30.0)
    joints = np.zeros((2, 3))
    for fit in (0.2, 0.3, 0.25):
        detector.accept(joints, np.zeros(4), fit)
    assert detector.reference_fit == pytest.approx(0.25)
    detector.accept(joints, np.ones(4), None)  # a lost frame: neither the reference nor the last good pose
    assert detector.reference_fit == pytest.approx(0.25)
    np.testing.assert_array_equal(detector.last_good_pose, np.zeros(4))
    detector.accept(joints, np.zeros(4), 0.9)  # the window keeps the last 3 good fits: 0.3, 0.25, 0.9
    assert detector.reference_fit == pytest.approx(0.3)
    # The speed is measured from the previous accepted joints, whatever their verdict.
    assert detector.assess(np.array([0.3]), 0.5, np.full((2, 3), 10.0)).terms[3] == pytest.approx(
        np.sqrt(300.0) * 30.0)
    assert np.isnan(detector.assess(np.array([0.3]), 0.5, None).terms[3])


def test_retries_wait_and_the_state_round_trips():
    detector = LossDetector(T, fps=30.0)
    joints = np.zeros((2, 3))
    detector.accept(joints, np.zeros(4), None)
    assert detector.may_retry
    detector.hold_off(3)  # failed at frame 0: retried at frame 3
    retries = []
    for frame in (1, 2, 3):
        retries.append(detector.may_retry)
        detector.accept(joints, np.zeros(4), None)
    assert retries == [False, False, True]
    detector.accept(joints, np.full(4, 2.0), 0.3, np.array([np.nan, -120.0]))
    other = LossDetector(T, fps=30.0)
    other.restore(detector.state())
    assert other.state().keys() == detector.state().keys()
    for key, value in detector.state().items():
        np.testing.assert_array_equal(other.state()[key], value)
    with pytest.raises(ValueError, match="good_fits"):
        LossDetector(LossThresholds(window=4), 30.0).restore(detector.state())


def test_thresholds_are_checked():
    for bad in ({"fit_max": 0}, {"ess_min": 1.0}, {"window": 0}, {"speed_max_mm_s": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            LossThresholds(**bad)
    with pytest.raises(ValueError, match="retry_after"):
        RecoveryConfig(retry_after=0)


# --- the local re-initialisation ---------------------------------------------------------------------


def _joint_error(model, pose, truth_pose):
    a = joint_positions(model, forward_kinematics(model, np.stack([pose, truth_pose])))[:, : model.n_segments]
    return float(np.linalg.norm(a[0] - a[1], axis=1).mean())


@pytest.mark.integration
def test_a_pose_turned_and_moved_is_found_again_from_the_last_good_one():
    # grasp's true pose rendered on 4 of its cameras (clean silhouettes, no stick); the search
    # starts from the truth turned 60 degrees and moved 250 mm (as a lost filter would be) and
    # from the hull-centred copy of it. The truth is found again to within the error the 8-view
    # bootstrap reaches on frame 0 (< 60 mm), from a start over 150 mm off.
    capture = Capture.open(SAMPLE / "grasp")
    model = body_model(capture.meta.subject)
    truth = read_groundtruth(capture.groundtruth).human_pose[0]
    cameras = [capture.camera(v) for v in capture.views[::2]]
    transforms = np.ascontiguousarray(forward_kinematics(model, truth[None])[:, model.rendered])
    masks = [render_masks(c, transforms, model.cones[model.rendered])[0] for c in cameras]
    error_fn = human_error_function(model, cameras, [ObservedMask.from_mask(m) for m in masks])
    wrong = truth.copy()
    wrong[model.root_translation[:2]] += [250.0, 0.0]
    wrong[model.root_rotation[0]] += np.deg2rad(60)
    starts = recovery_starts(model, wrong, wrong, cameras, masks)
    assert len(starts) == 3  # the last good pose, the lost one, the hull-centred one
    np.testing.assert_allclose(starts[2][model.root_translation[:2]], truth[model.root_translation[:2]], atol=60.0)
    assert _joint_error(model, wrong, truth) > 150
    pose, report = recover_pose(model, error_fn, starts, np.random.default_rng(0))
    assert _joint_error(model, pose, truth) < 60
    # The fit: the lost starts score 0.45 after the trunk stage; found again, under half of it
    # (a well tracked body on the shipped, noisier masks scores 0.25).
    assert report.error < 0.2 and report.error < 0.5 * min(report.start_errors[:2])
    assert report.chosen == 2 and len(report.start_errors) == 3
    assert np.all((pose >= model.limits[:, 0]) & (pose <= model.limits[:, 1]))


def test_one_view_starts_from_the_last_good_pose_only():
    model = body_model()
    capture = Capture.open(SAMPLE / "grasp")
    pose = read_groundtruth(capture.groundtruth).human_pose[0]
    camera = capture.camera(capture.views[0])
    lost = pose + 0.1
    starts = recovery_starts(model, pose, lost, [camera], [capture.silhouette(capture.views[0], 0)])
    assert len(starts) == 1
    np.testing.assert_array_equal(starts[0], np.clip(pose, model.limits[:, 0], model.limits[:, 1]))


def test_a_held_hand_keeps_its_grasp_when_the_fit_allows():
    # walk_stick's frame 0: the right hand holds the stick. A pose with that arm a little off
    # (the shoulder 0.15 rad away) fails the capture test at a tight threshold; the recovered
    # contact moves the arm back onto the stick (Eq. 5's K) and keeps the grasp, because the
    # error (a constant here) allows it.
    capture = Capture.open(SAMPLE / "walk_stick")
    model = body_model(capture.meta.subject)
    truth = read_groundtruth(capture.groundtruth)
    pose, held, stick = truth.human_pose[0].copy(), truth.contact[0], truth.object_matrix[0]
    assert np.isnan(held[0]) and np.isfinite(held[1])
    length, radius = capture.meta.object.length_mm, capture.meta.object.radius_mm
    pose[model.param_names.index("r_shoulder_flex")] += 0.15
    assert np.isnan(capture_test(model, pose, stick, length, radius, threshold_mm=20.0)).all()
    std = np.full(model.n_params, 0.05)
    moved, contact, _ = recovered_contact(model, pose, held, lambda p: np.zeros(len(p)), stick, length, radius,
                                          20.0, std)
    assert contact[1] == held[1] and np.isnan(contact[0])
    assert np.isfinite(capture_test(model, moved, stick, length, radius, threshold_mm=20.0)[1])
    # An error that punishes the move keeps the pose and the capture test's verdict instead.
    penalty = lambda p: np.linalg.norm(p[:, : model.n_params] - pose, axis=1)  # noqa: E731
    kept, contact, _ = recovered_contact(model, pose, held, penalty, stick, length, radius, 20.0, std)
    np.testing.assert_array_equal(kept, pose)
    assert np.isnan(contact).all()


# --- results and evaluation ---------------------------------------------------------------------


def _write_two_frames(path: Path, statuses, confidences, complete: bool = True):
    writer = ResultsWriter.create(path, param_names=[f"p{i}" for i in range(3)], joint_names=["a", "b"],
                                  object_param_names=None, views=["cam0"], heldout_views=[], seed=0,
                                  config_yaml="capture: x\n", run_labels=["human"])
    with writer:
        for frame, (status, confidence) in enumerate(zip(statuses, confidences)):
            run = RunRecord(pose=np.zeros(3), joints=np.zeros((2, 3)), status=status, confidence=confidence,
                            confidence_terms=[0.2, np.nan, 0.5, 100.0 * frame])
            writer.append(FrameRecord(frame=frame, runs={"": run}))
        writer.close(complete=complete)


def test_lost_and_recovered_frames_are_stored_and_evaluated(tmp_path):
    statuses = [0, Status.LOST | Status.RECOVERED, Status.LOST]
    _write_two_frames(tmp_path / "r.h5", statuses, [0.4, 0.3, 0.0])
    results = read_results(tmp_path / "r.h5")
    np.testing.assert_array_equal(results.human.status, [0, 24, 8])
    np.testing.assert_array_equal(results.human.confidence, [0.4, 0.3, 0.0])
    np.testing.assert_array_equal(results.human.confidence_terms[:, 3], [0.0, 100.0, 200.0])
    summary = evaluate_results(results).summary()["runs"]["human"]
    assert (summary["lost_frames"], summary["recovered_frames"], summary["judged_lost_frames"]) == (2, 1, 1)
    assert summary["confidence"] == {"mean": pytest.approx(0.7 / 3), "min": 0.0}
    assert summary["lost_by_truth_frames"] is None  # no ground truth
    with pytest.raises(ValueError, match=r"confidence_terms"):
        with ResultsWriter.create(tmp_path / "bad.h5", param_names=["p"], joint_names=["a"], object_param_names=None,
                                  views=["cam0"], heldout_views=[], seed=0, config_yaml="capture: x\n") as writer:
            writer.append(FrameRecord(frame=0, runs={"": RunRecord(pose=[0.0], joints=np.zeros((1, 3)),
                                                                   confidence_terms=[1.0, 2.0])}))


def test_a_file_from_before_the_confidence_reads_as_not_assessed(tmp_path):
    path = tmp_path / "old.h5"
    _write_two_frames(path, [0, 0], [0.5, 0.5], complete=False)
    with h5py.File(path, "r+") as f:  # what a file written before issue 16 lacks
        del f["human/confidence"], f["human/confidence_terms"]
    results = read_results(path, allow_incomplete=True)
    assert np.isnan(results.human.confidence).all() and results.human.confidence_terms.shape == (2, 4)
    summary = evaluate_results(results).summary()["runs"]["human"]
    assert summary["judged_lost_frames"] is None and summary["confidence"] is None
    with ResultsWriter.resume(path, config_yaml="capture: x\n") as writer:  # resumable, without the datasets
        writer.append(FrameRecord(frame=2, runs={"": RunRecord(pose=np.zeros(3), joints=np.zeros((2, 3)),
                                                               confidence=0.7)}))
        writer.close(complete=True)
    assert read_results(path).n_frames == 3


# --- a deliberate loss in a run -----------------------------------------------------------------------

KNOCK_FRAME, FRAMES = 3, 9
# The paper's plain search, no refinement: the loss is measured on the filter the detector was
# calibrated on, not on whatever the shipped rig4 config adds.
FAST = ["object.particles=100", "object.layers=5", "human.search=paper", "human.refine.steps=0"]


def _knocked_run(enabled: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """walk_stick on 4 views; at KNOCK_FRAME the particle set is replaced by the truth turned 90
    degrees and moved 300 mm. Returns the mean joint error (mm), status and confidence per frame."""
    config = load_config(REPO / "configs" / "walk_stick_rig4.yaml",
                         [f"frames.stop={FRAMES}", f"human.recovery.enabled={str(enabled).lower()}", *FAST])
    plan = plan_run(config, output=Path("unused.h5"))
    truth = read_groundtruth(plan.capture.groundtruth)
    rows = [list(truth.joint_names).index(n) for n in plan.model.point_names]
    session = _Session(plan)
    session.start()
    errors, status, confidence = [], [], []
    for frame in plan.frames:
        if frame == KNOCK_FRAME:
            wrong = truth.human_pose[frame].copy()
            wrong[plan.model.root_translation[:2]] += 300.0 / np.sqrt(2)
            wrong[plan.model.root_rotation[0]] += np.pi / 2
            session.humans[""].reseed(wrong, np.full(2, np.nan))
        record = session.track(frame)[0].runs[""]
        errors.append(np.linalg.norm(record.joints - truth.joints[frame][rows], axis=1).mean())
        status.append(int(record.status))
        confidence.append(record.confidence)
    return np.array(errors), np.array(status), np.array(confidence)


@pytest.fixture(scope="module")
def knocked():
    return {enabled: _knocked_run(enabled) for enabled in (False, True)}


@pytest.mark.integration
def test_without_recovery_the_knocked_filter_stays_lost(knocked):
    errors, status, confidence = knocked[False]
    assert np.all(errors[:KNOCK_FRAME] < 80)          # tracked from the truth
    assert np.all(errors[KNOCK_FRAME:] > 150)         # lost from the knock to the end
    assert np.all(status == 0)                         # recovery off: nothing flagged, as before
    assert confidence[KNOCK_FRAME] == 0.0              # but the detector saw it


@pytest.mark.integration
def test_with_recovery_the_loss_is_flagged_and_the_error_returns(knocked):
    errors, status, confidence = knocked[True]
    off_errors = knocked[False][0]
    # Before the knock nothing is judged lost, so the run is the one without recovery.
    np.testing.assert_array_equal(errors[:KNOCK_FRAME], off_errors[:KNOCK_FRAME])
    assert np.all(status[:KNOCK_FRAME] == 0)
    assert status[KNOCK_FRAME] == Status.LOST | Status.RECOVERED
    # Back at once: the untouched track runs at 30-65 mm on these frames (measured), the lost one
    # above 150; the recovered one averages under 80 mm from the knock on, no frame above 100.
    assert errors[KNOCK_FRAME:].mean() < 80 and np.all(errors[KNOCK_FRAME:] < 100)
    assert confidence[KNOCK_FRAME] > 0


# --- resuming a run that recovered ---------------------------------------------------------------------


def _strict_config(folder: Path, n_frames: int) -> Path:
    """grasp on 2 views with small filters and a fit threshold every frame fails (fit_max 0.05):
    every frame is judged lost and searched again, 2 frames apart (retry_after 2)."""
    import yaml

    data = {"capture": str(SAMPLE / "grasp"), "views": {"human": ["cam0", "cam4"]},
            "frames": {"start": 0, "stop": n_frames}, "object": {"particles": 40, "layers": 2},
            "human": {"particles": 20, "layers": 2,
                      "recovery": {"enabled": True, "fit_max": 0.05, "particles": 10, "layers": 1, "retry_after": 2}},
            "output": str(folder / "run.h5"), "seed": 5}
    path = folder / "run.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.integration
def test_a_resumed_run_with_recoveries_writes_the_uninterrupted_rows(tmp_path):
    from hoitrack_cli.pipeline import run_plan

    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole.mkdir(), cut.mkdir()
    run_plan(plan_run(load_config(_strict_config(whole, 5))))

    with pytest.raises(KeyboardInterrupt):
        run_plan(plan_run(load_config(_strict_config(cut, 5))), progress=interrupt_after(3))
    run_plan(plan_run(load_config(_strict_config(cut, 5))), resume=True)
    status = read_results(whole / "run.h5").human.status
    # Every frame judged lost (none can pass fit_max 0.05, so none is recovered); searched again
    # at frames 0, 2 and 4 (retry_after 2): the cut at frame 3 falls after a re-seeded set.
    assert np.all(status & Status.LOST) and not np.any(status & Status.RECOVERED)
    a, b = results_datasets(whole / "run.h5"), results_datasets(cut / "run.h5")
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name
