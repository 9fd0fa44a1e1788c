"""Coarse-to-fine annealing on the mask pyramid (issue 17): object.pyramid_level, human.pyramid_level.

Off (level 0, the default) the filters are the paper's bit for bit; on, layer a of the annealing is
weighted on pyramid level ``schedule[a]`` and the estimate's error stays at full resolution.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.config import ConfigError, load_config
from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.stick import stick_model, stick_pose_to_matrix
from hoitrack_cli.pipeline import observed_mask
from hoitrack_cli.render.pyramid import MaskPyramid
from hoitrack_cli.render.spans import ObservedMask
from hoitrack_cli.tracking import tracker
from hoitrack_cli.tracking.apf import AnnealingSchedule, anneal
from hoitrack_cli.tracking.likelihood import pyramid_schedule, silhouette_errors
from hoitrack_cli.tracking.partition import Partition, partitioned_pyramid_schedule
from hoitrack_cli.tracking.tracker import (
    HumanFilter,
    HumanSettings,
    ObjectFilter,
    ObjectSettings,
    object_error_function,
)

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
STICK_LENGTH, STICK_RADIUS = 1200.0, 15.0


@pytest.fixture(scope="module")
def grasp():
    capture = Capture.open(SAMPLE / "grasp")
    return capture, read_groundtruth(SAMPLE / "grasp" / "groundtruth.h5")


def _object_views(capture, frame: int, level: int):
    return [observed_mask(capture.object_mask(v, frame), level) for v in capture.views]


@pytest.fixture
def level_spy(monkeypatch):
    """The pyramid level of every silhouette_errors call the tracker makes, in call order."""
    levels = []

    def spy(cameras, observed, transforms, cones, ring_points=12, level=0):
        levels.append(level)
        return silhouette_errors(cameras, observed, transforms, cones, ring_points, level=level)

    monkeypatch.setattr(tracker, "silhouette_errors", spy)
    return levels


# --- the engine: one error function per layer ---------------------------------------------------


def test_anneal_weights_each_layer_by_its_own_error_function():
    calls = []

    def layer_fn(a):
        def errors(p):
            calls.append(a)
            return (a + 1.0) * np.abs(p).sum(axis=1)
        return errors

    schedule = AnnealingSchedule(layers=4)
    start = np.zeros((50, 2))
    anneal(start, np.ones(2), [layer_fn(a) for a in range(4)], schedule, np.random.default_rng(0))
    assert calls == [0, 1, 2, 3]

    single = layer_fn(0)
    one = anneal(start, np.ones(2), single, schedule, np.random.default_rng(3))
    repeated = anneal(start, np.ones(2), [single] * 4, schedule, np.random.default_rng(3))
    for name in ("particles", "weights", "errors", "beta", "ess"):
        np.testing.assert_array_equal(getattr(one, name), getattr(repeated, name))
    with pytest.raises(ValueError, match="one per layer"):
        anneal(start, np.ones(2), [single] * 3, schedule, np.random.default_rng(0))


def test_partitioned_schedule_ends_every_partition_at_full_resolution():
    parts = [Partition("trunk", (0,), 10, 3), Partition("l_arm", (1,), 10, 2)]
    assert partitioned_pyramid_schedule(parts, 2, 1) == (2, 2, 2, 0, 2, 0)
    assert partitioned_pyramid_schedule(parts, 1, 2) == (1, 1, 0, 0, 0, 0)
    assert partitioned_pyramid_schedule(parts, 0, 1) == (0,) * 6
    with pytest.raises(ValueError, match="l_arm"):
        partitioned_pyramid_schedule(parts, 1, 3)


# --- the object filter --------------------------------------------------------------------------


def test_object_error_function_at_level_k_is_silhouette_errors_at_level_k(grasp):
    capture, truth = grasp
    cameras = [capture.camera(v) for v in capture.views]
    observed = _object_views(capture, 5, 2)
    poses = truth.object_pose[5] + np.random.default_rng(0).normal(0, [20, 20, 20, 0.05, 0.05, 0], (30, 6))
    cones = stick_model(STICK_LENGTH, STICK_RADIUS).cones
    transforms = stick_pose_to_matrix(poses)[:, None]
    by_level = {}
    for level in (0, 1, 2):
        fn = object_error_function(cameras, observed, STICK_LENGTH, STICK_RADIUS, level=level)
        by_level[level] = fn(poses)
        expected = silhouette_errors(cameras, observed, transforms, cones, level=level).mean(axis=1)
        np.testing.assert_array_equal(by_level[level], expected)
    # The levels are different problems: a 1.2 m x 30 mm stick at 406 x 306 spans a few pixels
    # across, so the reduced grids give other IoUs, near the full-resolution ones.
    assert not np.array_equal(by_level[0], by_level[2])
    assert np.abs(by_level[2] - by_level[0]).max() < 0.25


@pytest.mark.parametrize("level, fine, expected", [(2, 3, [2, 2, 0, 0, 0]), (1, 1, [1, 1, 1, 1, 0]),
                                                   (0, 1, [0, 0, 0, 0, 0])])
def test_object_filter_layer_a_runs_at_schedule_a_and_the_estimate_at_full_resolution(grasp, level_spy, level,
                                                                                      fine, expected):
    capture, truth = grasp
    cameras = [capture.camera(v) for v in capture.views]
    settings = ObjectSettings(particles=40, layers=5, pyramid_level=level, pyramid_fine_layers=fine)
    assert list(pyramid_schedule(5, level, fine)) == expected
    filt = ObjectFilter(cameras, truth.object_pose[0], STICK_LENGTH, STICK_RADIUS, settings)
    frame = filt.step(_object_views(capture, 1, max(level, 1)), np.random.default_rng(0))
    assert level_spy == expected + [0]  # the layers, then ObjectFrame.error
    full = object_error_function(cameras, _object_views(capture, 1, 0), STICK_LENGTH, STICK_RADIUS)
    assert frame.error == full(frame.pose[None])[0]


def _object_track(capture, truth, frames, settings, level, seed=1, manual=False):
    cameras = [capture.camera(v) for v in capture.views]
    rng = np.random.default_rng(seed)
    if manual:  # the paper's filter written out: one error function for every layer
        particles, weights, poses = np.repeat(truth.object_pose[0][None], settings.particles, axis=0), None, []
        for f in frames:
            fn = object_error_function(cameras, _object_views(capture, f, level), STICK_LENGTH, STICK_RADIUS)
            result = anneal(particles, settings.motion_std, fn, AnnealingSchedule(layers=settings.layers), rng,
                            weights=weights)
            particles, weights = result.particles, result.weights
            poses.append(result.estimate)
        return np.array(poses)
    filt = ObjectFilter(cameras, truth.object_pose[0], STICK_LENGTH, STICK_RADIUS, settings)
    return np.array([filt.step(_object_views(capture, f, level), rng).pose for f in frames])


def test_object_pyramid_off_is_the_paper_filter_bit_for_bit(grasp):
    capture, truth = grasp
    settings = ObjectSettings(particles=60)
    paper = _object_track(capture, truth, range(1, 4), settings, 0, manual=True)
    np.testing.assert_array_equal(_object_track(capture, truth, range(1, 4), settings, 0), paper)
    # Level 0 on MaskPyramid observations is the same problem as on ObservedMask.
    np.testing.assert_array_equal(_object_track(capture, truth, range(1, 4), settings, 2), paper)
    coarse = _object_track(capture, truth, range(1, 4), ObjectSettings(particles=60, pyramid_level=2), 2)
    assert not np.array_equal(coarse, paper)


def test_object_filter_on_level_2_tracks_the_stick_within_the_issue_targets(grasp):
    # Issue 4's targets (median centre <= 15 mm, axis <= 3 degrees), here with 9 of the 10 layers
    # on masks reduced 4 times (a stick ~2-4 px wide at full resolution, ~1 px there). Measured on
    # frames 1-15, seed 0: see the README's Speed section for the full comparison over seeds.
    capture, truth = grasp
    frames = range(1, 16)
    poses = _object_track(capture, truth, frames, ObjectSettings(pyramid_level=2), 2, seed=0)
    matrices = stick_pose_to_matrix(poses)
    centre = np.linalg.norm(matrices[:, :3, 3] - truth.object_matrix[list(frames), :3, 3], axis=1)
    cos = np.abs(np.einsum("fi,fi->f", matrices[:, :3, 2], truth.object_matrix[list(frames), :3, 2]))
    assert np.median(centre) <= 15.0
    assert np.median(np.degrees(np.arccos(np.minimum(cos, 1.0)))) <= 3.0


def test_object_filter_at_a_level_needs_mask_pyramids(grasp):
    capture, truth = grasp
    cameras = [capture.camera(v) for v in capture.views]
    filt = ObjectFilter(cameras, truth.object_pose[0], STICK_LENGTH, STICK_RADIUS,
                        ObjectSettings(particles=10, layers=2, pyramid_level=1))
    with pytest.raises(ValueError, match="needs a MaskPyramid for camera"):
        filt.step(_object_views(capture, 1, 0), np.random.default_rng(0))


# --- the human filter ---------------------------------------------------------------------------


def _human_filter(capture, truth, settings):
    from hoitrack_cli.models.body import body_model

    model = body_model({"scale": capture.meta.subject["scale"]})
    return HumanFilter(model, capture.camera("cam0"), truth.human_pose[0], truth.contact[0],
                       np.full(model.n_params, 0.02), STICK_LENGTH, STICK_RADIUS, settings)


def test_human_filter_layer_a_runs_at_schedule_a(grasp, level_spy):
    capture, truth = grasp
    filt = _human_filter(capture, truth, HumanSettings(particles=12, layers=4, pyramid_level=2,
                                                       pyramid_fine_layers=2))
    observed = observed_mask(capture.silhouette("cam0", 1), 2)
    frame = filt.step([observed], truth.object_matrix[1], np.random.default_rng(0))
    assert level_spy == [2, 2, 0, 0, 0]  # 4 layers, then HumanFrame.error
    full = filt.error_function([observed.level(0)], truth.object_matrix[1])
    assert frame.error == full(np.concatenate([frame.pose, frame.contact])[None])[0]


def test_human_partitioned_search_follows_its_schedule(grasp, level_spy):
    capture, truth = grasp
    budgets = (("trunk", 8, 2), ("l_arm", 6, 2), ("r_arm", 6, 2), ("l_leg", 6, 2), ("r_leg", 6, 2))
    filt = _human_filter(capture, truth, HumanSettings(particles=8, search="partitioned", partitions=budgets,
                                                       pyramid_level=1))
    filt.step(observed_mask(capture.silhouette("cam0", 1), 1), truth.object_matrix[1], np.random.default_rng(0))
    assert level_spy == [1] + [1, 0] * 5 + [0]


def test_human_pyramid_off_is_bit_identical(grasp):
    capture, truth = grasp
    poses = []
    for level in (0, 2):  # settings off; observations plain or pyramids (level 0 of them used)
        filt = _human_filter(capture, truth, HumanSettings(particles=12, layers=3))
        rng = np.random.default_rng(4)
        poses.append([filt.step(observed_mask(capture.silhouette("cam0", f), level), truth.object_matrix[f], rng).pose
                      for f in (1, 2)])
    np.testing.assert_array_equal(poses[0], poses[1])


# --- settings, config and the pipeline's masks --------------------------------------------------


@pytest.mark.parametrize("override, key", [
    ("object.pyramid_level=3", "pyramid_level"), ("object.pyramid_level=-1", "pyramid_level"),
    ("object.pyramid_level=true", "pyramid_level"), ("object.pyramid_fine_layers=11", "pyramid_fine_layers"),
    ("object.pyramid_fine_layers=0", "pyramid_fine_layers"), ("human.pyramid_level=5", "pyramid_level"),
    ("human.pyramid_fine_layers=12", "pyramid_fine_layers"),
])
def test_config_rejects_bad_pyramid_keys_naming_them(override, key):
    section = override.split(".")[0]
    with pytest.raises(ConfigError, match=rf"{section}(: |\.){key}:"):
        load_config(REPO / "configs" / "walk_stick.yaml", [override])


def test_config_fine_layers_of_a_partitioned_search_count_a_partitions_layers():
    overrides = ["human.search=partitioned", "human.partitions.l_leg.layers=2"]
    cfg = load_config(REPO / "configs" / "walk_stick.yaml", overrides + ["human.pyramid_fine_layers=2"])
    assert cfg.human.pyramid_fine_layers == 2
    with pytest.raises(ConfigError, match="human: pyramid_fine_layers:"):
        load_config(REPO / "configs" / "walk_stick.yaml", overrides + ["human.pyramid_fine_layers=3"])


def test_settings_reject_bad_pyramid_values():
    with pytest.raises(ValueError, match="pyramid_fine_layers"):
        ObjectSettings(layers=3, pyramid_level=1, pyramid_fine_layers=4)
    with pytest.raises(ValueError, match="pyramid_level"):
        ObjectSettings(pyramid_level=-1)
    with pytest.raises(ValueError, match="pyramid_fine_layers"):
        HumanSettings(layers=5, pyramid_fine_layers=0)


def test_pipeline_builds_a_pyramid_only_when_asked(grasp):
    capture, _ = grasp
    mask = capture.object_mask("cam0", 3)
    plain = observed_mask(mask, 0)
    assert isinstance(plain, ObservedMask)
    pyramid = observed_mask(mask, 2)
    assert isinstance(pyramid, MaskPyramid) and len(pyramid.levels) == 3
    np.testing.assert_array_equal(pyramid.level(0).prefix, plain.prefix)
    assert pyramid.level(2).shape == (-(-mask.shape[0] // 4), -(-mask.shape[1] // 4))


def test_reduce_mask_is_the_majority_of_each_block_on_odd_sizes():
    # The per-frame reduction (strided sums) against the definition written out block by block.
    from hoitrack_cli.render.pyramid import reduce_mask

    rng = np.random.default_rng(5)
    for _ in range(40):
        height, width = rng.integers(1, 37, 2)
        mask = rng.random((height, width)) < rng.random()
        for level in (1, 2, 3, 4):
            b = 1 << level
            expected = np.array([[2 * mask[r:r + b, c:c + b].sum() >= mask[r:r + b, c:c + b].size
                                  for c in range(0, width, b)] for r in range(0, height, b)])
            np.testing.assert_array_equal(reduce_mask(mask, level), expected)
