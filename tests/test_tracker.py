"""The object stage of the tracker: the stick APF on all views of the shipped grasp capture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hoitrack_cli.capture import Capture
from hoitrack_cli.models.stick import stick_pose_to_matrix
from hoitrack_cli.render import ObservedMask
from hoitrack_cli.results import read_groundtruth
from hoitrack_cli.tracker import ObjectSettings, track_object

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


def _object_frames(capture: Capture, frames: range):
    for frame in frames:
        yield [ObservedMask.from_mask(capture.object_mask(view, frame)) for view in capture.views]


def _track(name: str, frames: range, seed: int = 0, particles: int = 500):
    capture = Capture.open(SAMPLE / name)
    truth = read_groundtruth(SAMPLE / name / "groundtruth.h5")
    cameras = [capture.camera(view) for view in capture.views]
    track = track_object(cameras, _object_frames(capture, frames), truth.object_pose[frames[0]],
                         1200.0, 15.0, np.random.default_rng(seed), ObjectSettings(particles=particles))
    return track, truth


def test_stick_is_tracked_within_the_issue_targets_on_grasp():
    # Issue 4's object targets: median stick-centre error <= 15 mm and axis-direction error <= 3
    # degrees, with the paper's settings (8 views, 500 particles, 10 layers). Measured on grasp,
    # seed 0: median 4.7 mm and 0.16 degrees.
    track, truth = _track("grasp", range(41))
    centre = [np.linalg.norm(f.matrix[:3, 3] - m[:3, 3]) for f, m in zip(track, truth.object_matrix)]
    axis = [np.degrees(np.arccos(min(1.0, abs(f.matrix[:3, 2] @ m[:3, 2])))) for f, m in zip(track, truth.object_matrix)]
    assert np.median(centre) <= 15.0
    assert np.median(axis) <= 3.0
    assert all(0.0 <= f.error < 0.5 for f in track)  # the estimate overlaps its masks in every frame


def test_same_seed_same_track_and_matrices_follow_poses():
    a, _ = _track("grasp", range(3), seed=1, particles=100)
    b, _ = _track("grasp", range(3), seed=1, particles=100)
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa.pose, fb.pose)
        np.testing.assert_allclose(fa.matrix, stick_pose_to_matrix(fa.pose))
    c, _ = _track("grasp", range(3), seed=2, particles=100)
    assert not np.array_equal(a[-1].pose, c[-1].pose)


def test_roll_gets_no_motion_noise():
    with pytest.raises(ValueError, match="roll"):
        ObjectSettings(motion_std=np.array([25.0, 25.0, 25.0, 0.08, 0.08, 0.01]))
    with pytest.raises(ValueError, match="6 non-negative"):
        ObjectSettings(motion_std=np.array([25.0, 25.0, 25.0, 0.08, -0.08, 0.0]))
