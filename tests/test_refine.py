"""Local refinement of the annealed body estimate (hoitrack_cli.tracking.refine) and its hook in HumanFilter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hoitrack_cli.tracking.tracker as tracker_module
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import forward_kinematics, joint_positions
from hoitrack_cli.render.spans import ObservedMask, render_masks
from hoitrack_cli.tracking.chamfer import chamfer_views
from hoitrack_cli.tracking.optimise import JACOBIAN_STEP, LMResult, levenberg_marquardt
from hoitrack_cli.tracking.refine import refine_body_pose
from hoitrack_cli.tracking.tracker import HumanFilter, HumanSettings

ROOT = Path(__file__).resolve().parents[1]
MODEL = body_model()
# A start a few cm and degrees off: the root 30, -20, 15 mm, five joints 8 degrees (64 mm mean
# joint error). Measured: 5 steps bring it to 5 mm on 8 rendered views.
ROOT_OFFSET_MM = np.array([30.0, -20.0, 15.0])
JOINT_OFFSETS = ("l_shoulder_flex", "r_elbow_flex", "l_knee_flex", "r_hip_flex", "torso_twist")


def _frame():
    """walk_stick's true pose at frame 20 rendered with the tracker's body on its 8 views, and a start off it."""
    capture = Capture.open(ROOT / "sample_data" / "walk_stick")
    pose = read_groundtruth(ROOT / "sample_data" / "walk_stick" / "groundtruth.h5").human_pose[20]
    cameras = [capture.camera(f"cam{i}") for i in range(8)]
    transforms = forward_kinematics(MODEL, pose[None])[:, MODEL.rendered]
    observed = [ObservedMask.from_mask(render_masks(c, transforms, MODEL.cones[MODEL.rendered])[0]) for c in cameras]
    start = pose.copy()
    start[MODEL.root_translation] += ROOT_OFFSET_MM
    for name in JOINT_OFFSETS:
        start[MODEL.param_names.index(name)] += np.radians(8.0)
    return pose, start, cameras, observed


def _joint_error(pose: np.ndarray, truth: np.ndarray) -> float:
    joints = joint_positions(MODEL, forward_kinematics(MODEL, np.stack([pose, truth])))
    return float(np.linalg.norm(joints[0] - joints[1], axis=1).mean())


def test_refinement_recovers_a_known_pose_perturbed_by_a_few_centimetres():
    truth, start, cameras, observed = _frame()
    assert _joint_error(start, truth) > 50.0
    result = refine_body_pose(MODEL, cameras, chamfer_views(observed), start, 5)
    assert result.iterations <= 5
    assert _joint_error(result.x, truth) < 12.0
    assert np.all(result.x >= MODEL.limits[:, 0]) and np.all(result.x <= MODEL.limits[:, 1])


def _filter(settings: HumanSettings, start: np.ndarray, cameras) -> HumanFilter:
    # No diffusion: the annealing keeps every particle at the start, so what moves it is the refinement.
    return HumanFilter(MODEL, cameras, start, np.full(2, np.nan), np.zeros(MODEL.n_params), None, None, settings)


def test_an_accepted_refinement_replaces_the_estimate_and_moves_every_particle():
    truth, start, cameras, observed = _frame()
    settings = HumanSettings(particles=6, layers=1, object_context=False)
    plain = _filter(settings, start, cameras).step(observed, None, np.random.default_rng(0))
    assert np.allclose(plain.pose, start)  # nothing else moves it
    refining = _filter(HumanSettings(particles=6, layers=1, object_context=False, refine_steps=5), start, cameras)
    frame = refining.step(observed, None, np.random.default_rng(0))
    assert refining.refined_frames == 1
    assert _joint_error(frame.pose, truth) < 12.0
    assert frame.error < plain.error  # the reported error is the refined pose's
    assert np.allclose(refining.particles[:, : MODEL.n_params], frame.pose)  # the set's mean moved with it


def test_a_refinement_that_raises_the_error_is_refused(monkeypatch):
    _, start, cameras, observed = _frame()
    worse = start.copy()
    worse[MODEL.root_translation] += [200.0, 0.0, 0.0]  # far off: a larger 1 - IoU
    monkeypatch.setattr(tracker_module, "refine_body_pose",
                        lambda *args, **kwargs: LMResult(x=worse, cost=0.0, iterations=1))
    refining = _filter(HumanSettings(particles=6, layers=1, object_context=False, refine_steps=3), start, cameras)
    frame = refining.step(observed, None, np.random.default_rng(0))
    assert refining.refined_frames == 0
    assert np.allclose(frame.pose, start)
    assert np.allclose(refining.particles[:, : MODEL.n_params], start)


def test_refine_steps_must_be_positive():
    _, start, cameras, observed = _frame()
    with pytest.raises(ValueError, match="steps"):
        refine_body_pose(MODEL, cameras, chamfer_views(observed), start, 0)


def test_a_per_parameter_step_equal_to_the_default_changes_nothing():
    # levenberg_marquardt's new ``step`` argument: the default path (scalar) is the old one.
    target = np.array([1.0, -2.0, 0.5])

    def residuals(x):
        return np.concatenate([x - target, 0.1 * x[:, :1] ** 2], axis=1)

    x0 = np.zeros(3)
    bounds = np.full(3, -10.0), np.full(3, 10.0)
    default = levenberg_marquardt(residuals, x0, np.arange(3), *bounds, 10)
    arrayed = levenberg_marquardt(residuals, x0, np.arange(3), *bounds, 10, step=np.full(3, JACOBIAN_STEP))
    assert np.array_equal(default.x, arrayed.x) and default.cost == arrayed.cost
