"""The chamfer term's compiled per-view work (hoitrack_cli.tracking.chamfer_kernel) against its NumPy form.

The NumPy functions below are the package's code before the kernels (the reference): the
projection with distortion as :meth:`Camera.project` does it, the capsule outlines, the bilinear
look-ups and the residual glue. The refinement's accept/reject decisions and its forward-difference
Jacobian amplify any round-off, so the kernels must give these numbers bit for bit
(``np.array_equal``, NaN where NumPy has NaN). That holds with this NumPy (2.4: its plain matmul
loop on the strided axis operands, no fused multiply-add). Each test also checks 1e-12 relative,
which would survive a NumPy build that orders a three-term sum differently.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hoitrack_cli.core.camera import MIN_DEPTH_MM, Camera, distort_normalized
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import forward_kinematics
from hoitrack_cli.render.spans import ObservedMask, render_masks
from hoitrack_cli.tracking.chamfer import (
    HALF_PIXEL,
    OBSERVED_TRUNCATION_PX,
    ChamferView,
    bilinear_sample,
    chamfer_residuals,
    chamfer_terms,
    chamfer_views,
    distances_to_parts,
    outline_points,
    project_parts,
    view_distances,
)

ROOT = Path(__file__).resolve().parents[1]
MODEL = body_model()


# --- the NumPy reference --------------------------------------------------------------------------


def reference_project_parts(camera, transforms, cones, samples):
    t = np.linspace(0.0, 1.0, int(samples))
    z = cones[:, 0, None] + t * (cones[:, 1, None] - cones[:, 0, None])
    r = cones[:, 2, None] + t * (cones[:, 3, None] - cones[:, 2, None])
    origin = transforms[..., :3, 3] @ camera.R.T + camera.t
    axis = transforms[..., :3, 2] @ camera.R.T
    points = origin[:, :, None] + axis[:, :, None] * z[None, :, :, None]
    depth = points[..., 2]
    in_front = depth > MIN_DEPTH_MM
    safe = np.where(in_front, depth, 1.0)
    xd, yd = distort_normalized(points[..., 0] / safe, points[..., 1] / safe, camera.dist)
    K = camera.K
    centres = np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)
    centres[~in_front] = np.nan
    radii = np.where(in_front, K[0, 0] * r / safe, np.nan)
    return centres, radii


def reference_outline_points(centres, radii):
    axis = centres[:, :, -1] - centres[:, :, 0]
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    along = np.where(length > 1e-6, axis / np.where(length > 1e-6, length, 1.0), [1.0, 0.0])
    normal = np.stack([-along[..., 1], along[..., 0]], axis=-1)[:, :, None]
    offset = radii[..., None] * normal
    return np.concatenate([centres + offset, centres - offset], axis=2)


def reference_bilinear(image, uv):
    h, w = image.shape
    u, v = uv[..., 0], uv[..., 1]
    finite = np.isfinite(u) & np.isfinite(v)
    u = np.minimum(np.maximum(np.where(finite, u, 0.0), 0.0), w - 1.001)
    v = np.minimum(np.maximum(np.where(finite, v, 0.0), 0.0), h - 1.001)
    u0, v0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    fu, fv = u - u0, v - v0
    value = ((1 - fu) * (1 - fv) * image[v0, u0] + fu * (1 - fv) * image[v0, u0 + 1]
             + (1 - fu) * fv * image[v0 + 1, u0] + fu * fv * image[v0 + 1, u0 + 1])
    return np.where(finite, value, np.nan)


def reference_view_distances(camera, view, transforms, cones, samples):
    centres, radii = reference_project_parts(camera, transforms, cones, samples)
    if view.distance is None:
        return np.zeros((transforms.shape[0], 0)), np.zeros((transforms.shape[0], 0))
    outline = reference_outline_points(centres, radii).reshape(transforms.shape[0], -1, 2)
    to_observed = np.maximum(reference_bilinear(view.distance, outline) - HALF_PIXEL, 0.0)
    return to_observed, np.minimum(distances_to_parts(view.boundary, centres, radii), OBSERVED_TRUNCATION_PX)


def reference_chamfer_residuals(cameras, views, transforms, cones, samples):
    blocks = []
    for camera, view in zip(cameras, views):
        if view.distance is None:
            continue
        for d in reference_view_distances(camera, view, transforms, cones, samples):
            blocks.append(np.nan_to_num(d, nan=0.0) / (view.scale * np.sqrt(d.shape[1] * len(cameras))))
    if not blocks:
        return np.zeros((transforms.shape[0], 0))
    return np.concatenate(blocks, axis=1)


# --- random cases ---------------------------------------------------------------------------------


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _random_camera(rng, name="cam"):
    """A 320 x 240 camera 3 m from the origin looking roughly at it, with skew and all five
    distortion coefficients."""
    R = _random_rotation(rng)
    t = np.array([0.0, 0.0, 3000.0]) + rng.normal(0.0, 200.0, 3)
    K = np.array([[rng.uniform(250, 400), rng.uniform(-2, 2), rng.uniform(150, 170)],
                  [0.0, rng.uniform(250, 400), rng.uniform(110, 130)], [0.0, 0.0, 1.0]])
    dist = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05),
                     rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05)])
    return Camera(name, (320, 240), K, dist, R, t)


def _random_parts(rng, n_particles, n_parts, camera=None):
    """Part transforms (P, R, 4, 4) within about a metre of the origin, a few behind the camera
    (both ends or one) and one seen end-on; cones (R, 4)."""
    transforms = np.zeros((n_particles, n_parts, 4, 4))
    for p in range(n_particles):
        for j in range(n_parts):
            transforms[p, j, :3, :3] = _random_rotation(rng)
            transforms[p, j, :3, 3] = rng.normal(0.0, 500.0, 3)
            transforms[p, j, 3, 3] = 1.0
    cones = np.stack([rng.uniform(-50, 50, n_parts), rng.uniform(100, 400, n_parts),
                      rng.uniform(10, 60, n_parts), rng.uniform(10, 60, n_parts)], axis=1)
    if camera is not None:
        # particle 0, part 0 behind the camera; part 1 crossing the image plane; part 2 along the ray
        centre = camera.center
        transforms[0, 0, :3, 3] = centre - 200.0 * camera.viewing_direction
        transforms[0, 1, :3, 3] = centre - 100.0 * camera.viewing_direction
        transforms[0, 1, :3, :3] = _frame_with_z(camera.viewing_direction)
        transforms[0, 2, :3, 3] = centre + 2000.0 * camera.viewing_direction
        transforms[0, 2, :3, :3] = _frame_with_z(camera.viewing_direction)
    return transforms, cones


def _frame_with_z(z):
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _random_view(rng, camera):
    mask = np.zeros((camera.height, camera.width), dtype=bool)
    for _ in range(4):
        u0, v0 = rng.integers(0, camera.width - 60), rng.integers(0, camera.height - 60)
        mask[v0:v0 + rng.integers(10, 60), u0:u0 + rng.integers(10, 60)] = True
    return ChamferView.from_mask(mask)


def assert_identical(got, expected):
    """Bit for bit (NaN where NumPy has NaN), and 1e-12 relative (the check another NumPy build
    would still pass)."""
    assert got.shape == expected.shape and got.dtype == expected.dtype
    assert np.array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    assert np.array_equal(got, expected, equal_nan=True)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("samples", [2, 5, 7])
def test_project_parts_is_the_numpy_projection_bit_for_bit(seed, samples):
    rng = np.random.default_rng(seed)
    camera = _random_camera(rng)
    transforms, cones = _random_parts(rng, 20, 12, camera)
    centres, radii = project_parts(camera, transforms, cones, samples)
    expected_centres, expected_radii = reference_project_parts(camera, transforms, cones, samples)
    assert np.isnan(expected_centres[0, 0]).all() and np.isnan(expected_centres[0, 1]).any()  # the cases are there
    assert np.isfinite(expected_centres[1:]).any()
    assert_identical(centres, expected_centres)
    assert_identical(radii, expected_radii)


@pytest.mark.parametrize("seed", range(4))
def test_outline_points_are_the_numpy_outline_bit_for_bit(seed):
    rng = np.random.default_rng(10 + seed)
    camera = _random_camera(rng)
    transforms, cones = _random_parts(rng, 5, 8, camera)
    centres, radii = reference_project_parts(camera, transforms, cones, 5)
    centres[1, 3] = centres[1, 3, :1]  # a part seen end-on: offset along u
    assert_identical(outline_points(centres, radii), reference_outline_points(centres, radii))


def test_bilinear_sample_is_the_numpy_interpolation_bit_for_bit():
    rng = np.random.default_rng(5)
    image = rng.uniform(0.0, 30.0, (40, 50))
    uv = np.concatenate([rng.uniform(-5.0, 60.0, (500, 2)), [[np.nan, 3.0], [2.0, np.inf], [49.0, 39.0]]])
    assert_identical(bilinear_sample(image, uv), reference_bilinear(image, uv))


@pytest.mark.parametrize("seed", range(4))
def test_view_distances_and_residuals_are_numpys_bit_for_bit_on_random_views(seed):
    rng = np.random.default_rng(20 + seed)
    cameras = [_random_camera(rng, f"cam{i}") for i in range(3)]
    views = [_random_view(rng, c) for c in cameras[:2]] + [ChamferView.from_mask(np.zeros((240, 320), bool))]
    transforms, cones = _random_parts(rng, 7, 10, cameras[0])
    for camera, view in zip(cameras, views):
        got = view_distances(camera, view, transforms, cones, 4)
        expected = reference_view_distances(camera, view, transforms, cones, 4)
        for g, e in zip(got, expected):
            assert_identical(g, e)
    residuals = chamfer_residuals(cameras, views, transforms, cones, 4)
    expected = reference_chamfer_residuals(cameras, views, transforms, cones, 4)
    assert expected.shape == (7, 2 * (10 * 8) + views[0].boundary.shape[0] + views[1].boundary.shape[0])
    assert_identical(residuals, expected)


def _walk_stick_case(n_poses=41):
    """walk_stick frame 20 on its 8 views: body40's rendered parts and a stick, the true pose and
    the pose perturbed (n_poses, as the refinement's Jacobian sees them); observed masks of the
    true pose."""
    capture = Capture.open(ROOT / "sample_data" / "walk_stick")
    pose = read_groundtruth(ROOT / "sample_data" / "walk_stick" / "groundtruth.h5").human_pose[20]
    cameras = [capture.camera(f"cam{i}") for i in range(8)]
    poses = pose + np.random.default_rng(7).normal(0.0, 0.05, (n_poses, pose.size))
    poses[0] = pose
    cones = np.concatenate([MODEL.cones[MODEL.rendered], [[-700.0, 700.0, 15.0, 15.0]]])
    stick = np.eye(4)
    stick[:3, 3] = forward_kinematics(MODEL, pose[None])[0, 0, :3, 3] + [300.0, 0.0, 0.0]
    transforms = forward_kinematics(MODEL, poses)[:, MODEL.rendered]
    transforms = np.concatenate([transforms, np.broadcast_to(stick, (n_poses, 1, 4, 4))], axis=1)
    transforms = np.ascontiguousarray(transforms)
    masks = [render_masks(c, transforms[:1], cones)[0] for c in cameras]
    return cameras, chamfer_views([ObservedMask.from_mask(m) for m in masks]), transforms, cones


def test_residuals_and_terms_on_walk_stick_are_numpys_bit_for_bit():
    cameras, views, transforms, cones = _walk_stick_case()
    residuals = chamfer_residuals(cameras, views, transforms, cones)
    assert_identical(residuals, reference_chamfer_residuals(cameras, views, transforms, cones, 5))
    # the case means something: the true pose fits to sub-pixel outline error, the perturbed ones
    # (0.05 rad on every joint) cost more than ten times as much (measured: 36 times and more)
    cost = (residuals ** 2).sum(axis=1)
    assert cost[1:].min() > 10.0 * cost[0] > 0.0

    def reference_terms():
        # chamfer_terms' own arithmetic on the reference distances
        out = np.zeros((transforms.shape[0], len(cameras)))
        for v, (camera, view) in enumerate(zip(cameras, views)):
            total = 0.0
            for d in reference_view_distances(camera, view, transforms, cones, 5):
                count = np.isfinite(d).sum(axis=1)
                total = total + np.where(count > 0, np.where(np.isfinite(d), d, 0.0).sum(axis=1)
                                         / np.maximum(count, 1), np.nan)
            out[:, v] = np.where(np.isfinite(total), total, np.inf) / view.scale
        return out

    assert_identical(chamfer_terms(cameras, views, transforms, cones), reference_terms())


def test_bad_samples_and_shapes_are_refused():
    rng = np.random.default_rng(0)
    camera = _random_camera(rng)
    transforms, cones = _random_parts(rng, 2, 3)
    view = _random_view(rng, camera)
    with pytest.raises(ValueError, match="samples"):
        project_parts(camera, transforms, cones, 1)
    with pytest.raises(ValueError, match="samples"):
        view_distances(camera, view, transforms, cones, 1)
    with pytest.raises(ValueError, match="cones"):
        project_parts(camera, transforms, cones[:2])
    with pytest.raises(ValueError, match="transforms"):
        project_parts(camera, transforms[..., :3, :], cones)
    with pytest.raises(ValueError, match="does not match the camera"):
        view_distances(camera, ChamferView.from_mask(np.ones((10, 10), bool)), transforms, cones)
    with pytest.raises(ValueError, match="centres"):
        outline_points(np.zeros((2, 3, 4, 3)), np.zeros((2, 3, 4)))
