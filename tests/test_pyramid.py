"""The mask pyramid: reduced masks and cameras defined exactly, and the span kernel exact at every level."""

import numpy as np
import pytest
from oracle import dense_masks
from test_render import (
    BODY,
    BODY_CONES,
    body_parts,
    iou,
    random_body_poses,
    subject_camera,
)

from hoitrack_cli.models.kinematic import clamp_to_limits
from hoitrack_cli.render.pyramid import MaskPyramid, full_resolution, level_camera, reduce_mask
from hoitrack_cli.render.spans import ObservedMask, render_masks
from hoitrack_cli.tracking.likelihood import (
    iou_from_counts,
    pyramid_schedule,
    silhouette_errors,
)

LEVELS = (0, 1, 2)

# --- definitions -------------------------------------------------------------------------------


def test_reduce_mask_takes_the_majority_of_each_block_ties_included():
    # A 5 x 6 mask at level 1: blocks of 2 x 2, the last block row (row 4) holds 1 x 2 pixels.
    mask = np.array(
        [
            [1, 1, 1, 0, 0, 0],
            [1, 1, 1, 0, 0, 1],
            [0, 0, 0, 0, 1, 0],
            [0, 1, 0, 0, 1, 0],
            [1, 0, 0, 0, 0, 0],
        ],
        dtype=bool,
    )
    expected = np.array(
        [
            [1, 1, 0],  # 4/4, 2/4 (a tie: foreground), 1/4
            [0, 0, 1],  # 1/4, 0/4, 2/4 (tie)
            [1, 0, 0],  # 1/2 of a partial block (tie), 0/2, 0/2
        ],
        dtype=bool,
    )
    assert np.array_equal(reduce_mask(mask, 1), expected)
    assert np.array_equal(reduce_mask(mask, 0), mask)


def test_reduce_mask_level_2_counts_partial_blocks_by_their_pixels_in_the_image():
    # 6 x 5 at level 2: blocks 4 x 4 (16 pixels), 4 x 1 (4), 2 x 4 (8), 2 x 1 (2).
    mask = np.zeros((6, 5), dtype=bool)
    mask[:4, :4].flat[:8] = True  # 8 of 16: tie, foreground
    mask[:3, 4] = True  # 3 of 4
    mask[4:, :3] = True  # 6 of 8
    expected = np.array([[1, 1], [1, 0]], dtype=bool)
    assert np.array_equal(reduce_mask(mask, 2), expected)
    mask[0, 0] = False  # 7 of 16: background
    assert not reduce_mask(mask, 2)[0, 0]


@pytest.mark.parametrize("level", [-1, 5, 1.5, True, "1"])
def test_bad_levels_raise_value_error(level):
    with pytest.raises(ValueError, match="pyramid level"):
        reduce_mask(np.zeros((4, 4), dtype=bool), level)


@pytest.mark.parametrize("level", LEVELS[1:] + (3,))
def test_level_camera_maps_every_point_to_its_block_centre_coordinates(level):
    # The level-k pixel coordinate of any world point is (u + 0.5) / 2^k - 0.5 of its full-resolution
    # one: the grid is the same rays, pixel centres at block centres (distortion unchanged).
    rng = np.random.default_rng(level)
    camera = subject_camera(rng, (643, 483), "cam")
    coarse = level_camera(camera, level)
    points = rng.normal([0.0, 0.0, 900.0], [400.0, 400.0, 600.0], size=(200, 3))
    full_px, _ = camera.project(points)
    coarse_px, _ = coarse.project(points)
    block = 2**level
    np.testing.assert_allclose(coarse_px, (full_px + 0.5) / block - 0.5, rtol=0, atol=1e-9)
    assert coarse.size == (-(-643 // block), -(-483 // block))
    np.testing.assert_array_equal(coarse.dist, camera.dist)
    assert level_camera(camera, 0) is camera


def test_pyramid_levels_are_the_reduced_masks():
    rng = np.random.default_rng(3)
    mask = rng.random((37, 50)) < 0.4
    pyramid = MaskPyramid.from_mask(mask, n_levels=3)
    assert pyramid.shape == (37, 50) and pyramid.area == mask.sum()
    for k in LEVELS:
        expected = ObservedMask.from_mask(reduce_mask(mask, k))
        np.testing.assert_array_equal(pyramid.level(k).prefix, expected.prefix)
        assert pyramid.level(k).area == expected.area
    with pytest.raises(ValueError, match="levels 0..2"):
        pyramid.level(3)


# --- the kernel at every level against the dense ray caster ------------------------------------


@pytest.fixture(scope="module")
def pyramid_cases():
    """Body poses in two cameras (odd sizes: partial blocks), full-resolution oracle observations."""
    rng = np.random.default_rng(7)
    cases = []
    for i, size in enumerate([(321, 241), (643, 483)]):
        camera = subject_camera(rng, size, f"view{i}")
        poses = random_body_poses(rng, 3)
        cases.append((camera, poses, body_parts(poses)))
    return cases


@pytest.mark.parametrize("level", LEVELS)
def test_kernel_masks_match_the_oracle_at_every_level(pyramid_cases, level):
    # Same bounds as at full resolution (test_render): the polygon's error is a fraction of a
    # pixel that shrinks with the grid, so the differing pixels shrink with the area and the IoU
    # bound carries over. Measured IoU >= 0.992, median 0.999 at levels 0-2, 0-30 differing pixels
    # (boundary pixels only) of silhouettes of 220-17,600 pixels.
    ious = []
    for camera, _, transforms in pyramid_cases:
        coarse = level_camera(camera, level)
        oracle = dense_masks(coarse, transforms, BODY_CONES)
        fast = render_masks(coarse, transforms, BODY_CONES)
        for f, o in zip(fast, oracle):
            assert o.sum() > 150  # the subject is in view at every level
            either = f | o
            interior = np.roll(either, 1, 0) & np.roll(either, -1, 0) & np.roll(either, 1, 1) & np.roll(either, -1, 1)
            assert np.count_nonzero(f ^ o) <= 0.1 * np.count_nonzero(either & ~interior) + 2
            ious.append(iou(f, o))
    assert min(ious) >= 0.99, ious
    assert np.median(ious) >= 0.997, ious


@pytest.mark.parametrize("level", LEVELS)
def test_silhouette_errors_at_every_level_match_the_oracle_iou(pyramid_cases, level):
    # The errors silhouette_errors(level=k) computes from a MaskPyramid are 1 - IoU of the oracle's
    # level-k silhouette against the level-k reduced observation, within 0.01 (the full-resolution
    # requirement). Observations: the oracle silhouette of a nearby pose with 0.2 % of the pixels
    # flipped, so the IoUs are those of a filter's particles, not of copies.
    rng = np.random.default_rng(99 + level)
    diffs, values = [], []
    for camera, poses, transforms in pyramid_cases:
        nearby = poses.copy()
        nearby[:, 6:] += rng.normal(0.0, 0.1, size=(len(poses), BODY.n_params - 6))
        nearby[:, :3] += rng.normal(0.0, 30.0, size=(len(poses), 3))
        observed_full = dense_masks(camera, body_parts(clamp_to_limits(BODY, nearby)), BODY_CONES)
        observed_full ^= rng.random(observed_full.shape) < 0.002
        oracle = dense_masks(level_camera(camera, level), transforms, BODY_CONES)
        for p, observed in enumerate(observed_full):
            pyramid = MaskPyramid.from_mask(observed, n_levels=3)
            fast = silhouette_errors([camera], [pyramid], transforms[p : p + 1], BODY_CONES, level=level)[0, 0]
            exact = 1.0 - iou(oracle[p], reduce_mask(observed, level))
            diffs.append(abs(fast - exact))
            values.append(exact)
    assert max(diffs) <= 0.01, diffs
    assert min(values) > 0.1  # the observations are not copies of the rendered silhouettes


def test_silhouette_errors_at_a_level_equal_the_counts_of_that_levels_masks(pyramid_cases):
    # Multi-view, level 1: exactly the IoU of the kernel's own level-1 masks against the level-1
    # observation (the pyramid path swaps camera and mask, nothing else).
    cameras = [camera for camera, _, _ in pyramid_cases]
    transforms = pyramid_cases[0][2]
    observed = [render_masks(camera, pyramid_cases[1][2][:1], BODY_CONES)[0] for camera in cameras]
    pyramids = [MaskPyramid.from_mask(m) for m in observed]
    errors = silhouette_errors(cameras, pyramids, transforms, BODY_CONES, level=1)
    for v, camera in enumerate(cameras):
        masks = render_masks(level_camera(camera, 1), transforms, BODY_CONES)
        reduced = reduce_mask(observed[v], 1)
        inter = (masks & reduced).sum(axis=(1, 2))
        expected = 1.0 - iou_from_counts(inter, masks.sum(axis=(1, 2)), reduced.sum())
        np.testing.assert_array_equal(errors[:, v], expected)
    # Level 0 of a pyramid is the plain ObservedMask path, bit for bit.
    plain = silhouette_errors(cameras, [ObservedMask.from_mask(m) for m in observed], transforms, BODY_CONES)
    np.testing.assert_array_equal(silhouette_errors(cameras, pyramids, transforms, BODY_CONES), plain)


def test_levels_need_a_pyramid_and_name_the_camera(pyramid_cases):
    camera, _, transforms = pyramid_cases[0]
    mask = ObservedMask.from_mask(np.zeros((camera.height, camera.width), dtype=bool))
    with pytest.raises(ValueError, match="view0"):
        silhouette_errors([camera], [mask], transforms, BODY_CONES, level=1)
    shallow = MaskPyramid.from_mask(np.zeros((camera.height, camera.width), dtype=bool), n_levels=2)
    with pytest.raises(ValueError, match="levels 0..1"):
        silhouette_errors([camera], [shallow], transforms, BODY_CONES, level=2)


# --- the schedule ------------------------------------------------------------------------------


def test_pyramid_schedule_runs_the_last_layers_at_full_resolution():
    assert pyramid_schedule(10, 1) == (1,) * 9 + (0,)
    assert pyramid_schedule(5, 2, fine_layers=2) == (2, 2, 2, 0, 0)
    assert pyramid_schedule(3, 0) == (0, 0, 0)
    assert pyramid_schedule(2, 1, fine_layers=4) == (0, 0)


@pytest.mark.parametrize("args", [(0, 1), (3, -1), (3, 1, -1), (2.5, 1), (3, True), (3, 5)])
def test_pyramid_schedule_rejects_bad_arguments(args):
    with pytest.raises(ValueError):
        pyramid_schedule(*args)


def test_full_resolution_is_the_mask_itself_or_a_pyramids_level_0():
    mask = np.zeros((12, 16), dtype=bool)
    mask[3:9, 4:11] = True
    observed = ObservedMask.from_mask(mask)
    pyramid = MaskPyramid.from_mask(mask, 3)
    assert full_resolution(observed) is observed
    assert full_resolution(pyramid) is pyramid.levels[0]
    assert full_resolution(pyramid).area == mask.sum() and full_resolution(pyramid).shape == (12, 16)
