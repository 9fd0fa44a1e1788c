"""Tests of hoitrack_cli.render.spans: the span renderer against the dense ray-cast oracle (tests/oracle.py),
analytic silhouettes, exactness of the overlap counts, input validation and determinism.

Lens distortions here are moderate (|k1| <= 0.15, |k2| <= 0.05, |p| <= 0.005, |k3| <= 0.02): the oracle
undistorts pixels iteratively and the fast path projects outline points through the distortion
polynomial, and both are only meaningful where that polynomial is monotonic over the scene.
"""

import numba
import numpy as np
import pytest
from helpers import make_camera, segment_transform
from oracle import dense_masks, pixel_rays, ray_hits_cone

from hoitrack_cli.core.camera import Camera
from hoitrack_cli.models.body import body_model, standing_pose
from hoitrack_cli.models.kinematic import clamp_to_limits, forward_kinematics
from hoitrack_cli.models.stick import stick_model
from hoitrack_cli.render.spans import (
    DEFAULT_RING_POINTS,
    ObservedMask,
    overlap_counts,
    overlap_counts_views,
    render_masks,
)
from hoitrack_cli.tracking.likelihood import iou_from_counts

BODY = body_model()
BODY_CONES = BODY.cones[BODY.rendered]
SUBJECT_CENTRE = np.array([0.0, 0.0, 900.0])  # roughly the middle of a standing subject, mm

# --- scene builders ----------------------------------------------------------------------------



def moderate_distortion(rng, scale=1.0):
    return scale * np.array(
        [
            rng.uniform(-0.15, 0.15),  # k1
            rng.uniform(-0.05, 0.05),  # k2
            rng.uniform(-0.005, 0.005),  # p1
            rng.uniform(-0.005, 0.005),  # p2
            rng.uniform(-0.02, 0.02),  # k3
        ]
    )


def subject_camera(rng, size, name, distance=(3500.0, 4500.0), dist_scale=1.0):
    """A camera 3.5-4.5 m from a standing subject, framing its ~1.8 m in 70-90 % of the image height."""
    width, height = size
    d = rng.uniform(*distance)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    center = np.array([d * np.cos(azimuth), d * np.sin(azimuth), rng.uniform(800.0, 1800.0)])
    f = rng.uniform(0.7, 0.9) * height * d / 1800.0
    offset = rng.uniform(-3.0, 3.0, size=2)
    return make_camera(size, f, center, SUBJECT_CENTRE + rng.normal(0.0, 50.0, 3), moderate_distortion(rng, dist_scale),
                       name, principal=((width - 1) / 2 + offset[0], (height - 1) / 2 + offset[1]))


def random_body_poses(rng, n, sigma=0.3):
    """``standing_pose`` with every joint angle perturbed by N(0, sigma) (clipped to the limits) and a
    random heading, shape (n, 40)."""
    poses = np.tile(standing_pose(BODY), (n, 1))
    poses[:, 6:] += rng.normal(0.0, sigma, size=(n, BODY.n_params - 6))
    poses[:, BODY.root_rotation[0]] = rng.uniform(-np.pi, np.pi, size=n)
    return clamp_to_limits(BODY, poses)


def body_parts(poses):
    """Part-to-world transforms (P, R, 4, 4) of the rendered body parts."""
    return forward_kinematics(BODY, poses)[:, BODY.rendered]



def stick_parts(pose, length=1200.0, radius=15.0):
    """(transforms (1, 1, 4, 4), cones (1, 4)) of a stick at ``pose`` (centre, azimuth, tilt, roll)."""
    model = stick_model(length, radius)
    return forward_kinematics(model, np.atleast_2d(pose)), model.cones[model.rendered]


def iou(a, b):
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 1.0


def pixel_centres_within(centre, half_extent, n):
    """Number of pixel centres 0..n-1 within ``[centre - half_extent, centre + half_extent]``."""
    c = np.arange(n)
    return int(np.count_nonzero(np.abs(c - centre) <= half_extent))


# --- the oracle's own tests --------------------------------------------------------------------

CYLINDER = (0.0, 100.0, 10.0, 10.0)
TAPER = (0.0, 100.0, 20.0, 10.0)  # radius slope k = -0.1


@pytest.mark.parametrize(
    "origin, direction, cone, hit",
    [
        # Along the axis from below: for a cylinder A = 0 and B = 0 (the "flat" linear case), for a
        # taper A = -k^2 < 0 (concave).
        ((0, 0, -100), (0, 0, 1), CYLINDER, True),
        ((0, 0, -100), (0, 0, 1), TAPER, True),
        ((0, 0, -100), (0, 0, -1), CYLINDER, False),  # pointing away: the hit would be at s < 0
        ((0, 0, 200), (0, 0, -1), TAPER, True),  # from above, through both caps
        ((0, 0, 50), (0, 0, 1), TAPER, True),  # starting inside the solid
        ((0, 0, 50), (1, 0, 0), TAPER, True),  # inside, perpendicular (ez = 0: parallel to the slab)
        ((9, 0, -100), (0, 0, 1), CYLINDER, True),  # parallel to the axis, inside the radius
        ((11, 0, -100), (0, 0, 1), CYLINDER, False),  # parallel to the axis, outside
        ((-1000, 0, 50), (1, 0, 0), CYLINDER, True),  # side-on through the axis (A > 0, two roots)
        ((-1000, 0, 150), (1, 0, 0), CYLINDER, False),  # beside the slab, parallel to it
        ((-1000, 10.001, 50), (1, 0, 0), CYLINDER, False),  # just misses (no real root)
        ((-1000, 9.999, 50), (1, 0, 0), CYLINDER, True),  # just grazes
        # Parallel to a generator of the taper (direction (-0.1, 0, 1)): A = 0 exactly, B != 0.
        ((15, 0, -50), (-0.1, 0, 1), TAPER, True),  # enters the bottom cap at x = 10 < 20
        ((40, 0, -50), (-0.1, 0, 1), TAPER, False),  # stays outside: x = 35 at z0, 25 at z1
        ((-1000, 0, 95), (1, 0, 0), TAPER, True),  # near the narrow end: r(95) = 10.5
        ((-1000, 10.6, 95), (1, 0, 0), TAPER, False),
    ],
)
def test_ray_hits_cone_known_cases(origin, direction, cone, hit):
    result = ray_hits_cone(np.array(origin, dtype=float), np.array([direction], dtype=float), cone)
    assert result.tolist() == [hit]


def test_ray_hits_cone_agrees_with_point_sampling():
    """Decide each random ray by sampling points along it: a sample inside the cone *shrunk* by
    delta proves a hit; no sample inside the cone *grown* by delta proves a miss, because the
    grown solid contains a ball of radius delta / 2 around every solid point (|dr/dz| <= 1) and
    the samples are delta / 4 apart. Rays that graze within delta stay undecided."""
    rng = np.random.default_rng(7)
    delta, step = 1.0, 0.25
    s = np.arange(0.0, 2500.0, step)
    decided = 0
    for _ in range(200):
        length = rng.uniform(50.0, 400.0)
        r0, r1 = rng.uniform(0.0, 120.0, size=2)
        if rng.random() < 0.2:
            r0 = 0.0  # an apex
        r1 = min(r1, r0 + length)  # keep |dr/dz| <= 1
        cone = (0.0, length, r0, r1)
        aim = rng.uniform([-150, -150, -50], [150, 150, length + 50])
        origin = aim + rng.normal(size=3) * rng.uniform(100.0, 1000.0) if rng.random() < 0.9 else aim * 0.1
        direction = aim - origin if np.linalg.norm(aim - origin) > 1 else rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        points = origin + s[:, None] * direction
        k = (r1 - r0) / length
        rho = np.hypot(points[:, 0], points[:, 1])
        radius = r0 + k * points[:, 2]
        z = points[:, 2]
        in_shrunk = np.any((z >= delta) & (z <= length - delta) & (rho <= radius - delta))
        in_grown = np.any((z >= -delta) & (z <= length + delta) & (rho <= radius + delta))
        hit = bool(ray_hits_cone(origin, direction[None], cone)[0])
        if in_shrunk:
            assert hit, (origin, direction, cone)
        if not in_grown:
            assert not hit, (origin, direction, cone)
        decided += in_shrunk or not in_grown
    assert decided >= 190  # the test decides almost every ray, it does not pass vacuously


def test_oracle_pixel_rays_reproject_to_their_pixels():
    """Each ray, projected back with the camera model, lands on its pixel centre (to 1e-6 px)."""
    dist = np.array([0.1, -0.03, 0.002, -0.003, 0.01])
    camera = make_camera((64, 48), 60.0, (0, -3000, 1000), (0, 0, 900), dist=dist)
    centre, directions = pixel_rays(camera)
    np.testing.assert_allclose(centre, camera.center)
    pixels, in_front = camera.project(centre + 1000.0 * directions)
    v, u = np.mgrid[0:48, 0:64]
    assert in_front.all()
    np.testing.assert_allclose(pixels, np.stack([u.ravel(), v.ravel()], axis=-1), atol=1e-6)


def side_on_scene(length, radius, depth, f, size):
    """A cylinder along world x centred at the origin, seen side-on by a distortion-free camera at
    distance ``depth`` on -y (image u along +x, v along -z, principal point at the image centre)."""
    camera = make_camera(size, f, (0.0, -depth, 0.0), (0.0, 0.0, 0.0))
    transforms, cones = stick_parts([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0], length, radius)
    # Exact perspective extents: the end caps reach farthest at their near points (depth d - r),
    # the side at the tangent rays of the cross-section circle (half-angle asin(r / d)).
    half_length = f * (length / 2) / (depth - radius)
    half_width = f * radius / np.sqrt(depth**2 - radius**2)
    return camera, transforms, cones, half_length, half_width


def test_oracle_side_on_short_fat_cylinder_has_the_analytic_rectangle_extent():
    # A sphere-like cylinder (length 200, radius 100) at 2 m: its image is a rectangle with
    # rounded corners; rows and columns of the bounding box are exactly the pixel centres within
    # the analytic extents (chosen so that no boundary is within 0.05 px of a pixel centre).
    camera, transforms, cones, half_length, half_width = side_on_scene(200.0, 100.0, 2000.0, 410.0, (71, 51))
    cx, cy = camera.K[0, 2], camera.K[1, 2]  # 35, 25: pixel centres at integer offsets
    assert max(abs(half_length % 1 - 0.5), abs(half_width % 1 - 0.5)) < 0.45  # 21.58, 20.53
    mask = dense_masks(camera, transforms, cones)[0]
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    assert rows.tolist() == list(range(5, 46)) == [v for v in range(51) if abs(v - cy) <= half_width]
    assert cols.tolist() == list(range(14, 57)) == [u for u in range(71) if abs(u - cx) <= half_length]
    # Along the centre lines the silhouette is the full extent; the corners are cut by the caps.
    assert np.count_nonzero(mask[int(cy)]) == len(cols)
    assert np.count_nonzero(mask[:, int(cx)]) == len(rows)
    assert not mask[rows[0], cols[0]]


def test_oracle_ray_through_the_axis_hits_and_behind_the_camera_misses():
    camera = make_camera((41, 31), 50.0, (0.0, -2000.0, 0.0), (0.0, 0.0, 0.0))
    transforms, cones = stick_parts([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0], 400.0, 40.0)
    assert dense_masks(camera, transforms, cones)[0, 15, 20]  # the principal point's ray
    behind = make_camera((41, 31), 50.0, (0.0, -2000.0, 0.0), (0.0, -4000.0, 0.0))
    assert not dense_masks(behind, transforms, cones).any()


# --- fast path against the oracle --------------------------------------------------------------

ORACLE_SIZES = [(320, 240), (160, 120), (320, 240), (160, 120), (241, 181)]
POSES_PER_CAMERA = 4


@pytest.fixture(scope="module")
def body_cases():
    """Random body poses seen by cameras 3.5-4.5 m away, with the oracle's masks."""
    rng = np.random.default_rng(2024)
    cases = []
    for i, size in enumerate(ORACLE_SIZES):
        camera = subject_camera(rng, size, f"view{i}")
        poses = random_body_poses(rng, POSES_PER_CAMERA)
        transforms = body_parts(poses)
        cases.append((camera, poses, transforms, dense_masks(camera, transforms, BODY_CONES)))
    return cases


def test_fast_masks_match_the_oracle_on_body_poses(body_cases):
    # Measured with the default 16 ring points: IoU min 0.9967, median 0.9995 over these 20 cases,
    # 0-4 differing pixels per silhouette of 800-6500 (boundary pixels only: arc sampling, and
    # straight polygon edges under distortion). The issue requires the fast path within 0.01 of
    # the oracle: that is the per-case bound. The median bound catches a systematic loss of
    # accuracy the per-case bound could miss (shifting every outline by 0.1 px brings the median
    # to ~0.989; 8 ring points give 0.9977, 32 give 0.9998).
    ious = []
    for camera, _, transforms, oracle in body_cases:
        fast = render_masks(camera, transforms, BODY_CONES)
        assert fast.shape == oracle.shape == (POSES_PER_CAMERA, camera.height, camera.width)
        for f, o in zip(fast, oracle):
            assert o.sum() > 500  # the subject is in view
            ious.append(iou(f, o))
    assert min(ious) >= 0.99, ious
    assert np.median(ious) >= 0.997, ious


def test_iou_from_overlap_counts_matches_the_oracle_iou(body_cases):
    # The requirement: the IoU against an observed mask computed from the fast counts is
    # within 0.01 of the IoU computed from the oracle's masks. The observed mask is the oracle
    # silhouette of a nearby pose (joints moved by N(0, 0.1 rad), root by N(0, 30 mm)) with 0.2 %
    # of the image's pixels flipped, so the IoUs span 0.42-0.73, as for the particles of a filter.
    # Measured: max |difference| 0.001, median 0.0002.
    rng = np.random.default_rng(99)
    diffs, values = [], []
    for camera, poses, transforms, oracle in body_cases:
        nearby = poses.copy()
        nearby[:, 6:] += rng.normal(0.0, 0.1, size=(len(poses), BODY.n_params - 6))
        nearby[:, :3] += rng.normal(0.0, 30.0, size=(len(poses), 3))
        observed_masks = dense_masks(camera, body_parts(clamp_to_limits(BODY, nearby)), BODY_CONES)
        observed_masks ^= rng.random(observed_masks.shape) < 0.002
        for p, observed in enumerate(observed_masks):
            prepared = ObservedMask.from_mask(observed)
            inter, area = overlap_counts(camera, transforms[p : p + 1], BODY_CONES, prepared)
            fast = iou_from_counts(inter, area, prepared.area)[0]
            exact = iou(oracle[p], observed)
            diffs.append(abs(fast - exact))
            values.append(exact)
    assert max(diffs) <= 0.01, diffs
    assert max(values) < 0.9  # the observed masks are not copies of the rendered ones


def test_random_cones_match_the_oracle_without_distortion():
    """Single cones of every shape (apexes, flaring, tapering) seen from every side, camera inside
    the cone's extension beyond either end included: the outline logic (contour rulings, which
    end arcs, end-on rings) is exact up to arc sampling. With 64 ring points the polygon is within
    ~0.1 px of the true outline, so the masks may differ only in pixels whose centre lies that
    close to the boundary: at most 0.2 per boundary pixel, plus 2 for tiny silhouettes (measured: at
    most 3 differing pixels in any case; 37 with the default 16 ring points)."""
    rng = np.random.default_rng(11)
    size = (161, 121)
    tested = visible = 0
    while tested < 120:
        center = rng.normal(size=3)
        center *= rng.uniform(800.0, 3000.0) / np.linalg.norm(center)
        camera = make_camera(size, rng.uniform(160.0, 300.0), center, rng.normal(0.0, 100.0, 3), up=rng.normal(size=3))
        a = rng.normal(0.0, 150.0, 3)
        T, length = segment_transform(a, a + rng.normal(0.0, 300.0, 3))
        r0, r1 = rng.uniform(0.0, 150.0, size=2)
        if tested % 5 == 0:
            r0 = 0.0
        cones = np.array([[0.0, length, r0, r1]])
        # Skip cones reaching within 50 mm of the camera plane (the fast path drops those).
        ring = np.linspace(0.0, 2.0 * np.pi, 64)
        rim = np.concatenate([np.stack([r * np.cos(ring), r * np.sin(ring), np.full(64, z)], axis=1)
                              for z, r in ((0.0, r0), (length, r1))])
        if camera.world_to_camera(rim @ T[:3, :3].T + T[:3, 3])[:, 2].min() < 50.0:
            continue
        tested += 1
        oracle = dense_masks(camera, T[None, None], cones)[0]
        fast = render_masks(camera, T[None, None], cones, ring_points=64)[0]
        either = oracle | fast
        interior = np.roll(either, 1, 0) & np.roll(either, -1, 0) & np.roll(either, 1, 1) & np.roll(either, -1, 1)
        boundary = either & ~interior
        assert np.count_nonzero(oracle ^ fast) <= 0.2 * np.count_nonzero(boundary) + 2, (center, a, cones)
        visible += np.count_nonzero(oracle) >= 50
    assert visible >= 100  # most cones are in view (measured 114)


@pytest.mark.parametrize("k1", [0.15, -0.15, 0.05])
def test_stick_under_distortion_matches_the_oracle(k1):
    # The object tracker's stick (1200 x 15 mm) at 3 m, horizontal, 700 mm below the optical axis
    # of a 640x480 camera (f = 800 px) with only radial k1. The image of its axis is a curve
    # bowing by ~1 px against a band 8 px wide; the fast path joins the two end tangent points
    # by one straight edge per side. Measured IoU (fast vs oracle): 0.80 at k1 = 0.15, 0.83 at
    # -0.15, 0.92 at 0.05 (the requirement is 0.99). The same scene without distortion gives 1.0
    # (and so does the oracle against densely projected surface points with distortion).
    camera = make_camera((640, 480), 800.0, (-3000.0, 0.0, 1000.0), (0.0, 0.0, 1000.0), dist=np.array([k1, 0, 0, 0, 0]))
    transforms, cones = stick_parts([0.0, 0.0, 300.0, np.pi / 2, np.pi / 2, 0.0])
    oracle = dense_masks(camera, transforms, cones)[0]
    fast = render_masks(camera, transforms, cones)[0]
    assert oracle.sum() > 2000
    assert iou(fast, oracle) >= 0.99


def test_part_reaching_beyond_the_distortion_fold_still_renders():
    # Camera at the world origin looking down +z, dist = (0.1, -0.015, 0, 0, 0): the distorted
    # radius r (1 + k1 r^2 + k2 r^4) peaks at r = 2.57 (69 degrees off axis) and turns negative
    # at r = 3.58. Every pixel of the 160x120 image is inside the monotonic range (the oracle
    # round-trips them), but the far end of this stick (normalised x = 4) projects to u = -912,
    # on the wrong side. Oracle: 1920 pixels (rows 45-74 across the image); fast path: 0.
    camera = Camera("fold", (160, 120), [[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]],
                    [0.1, -0.015, 0, 0, 0], np.eye(3), np.zeros(3))
    T, length = segment_transform([-500.0, 0.0, 1000.0], [4000.0, 0.0, 1000.0])
    cones = np.array([[0.0, length, 30.0, 30.0]])
    oracle = dense_masks(camera, T[None, None], cones)[0]
    assert oracle.sum() == 1920
    assert iou(render_masks(camera, T[None, None], cones)[0], oracle) >= 0.99


# --- exactness of the counts -------------------------------------------------------------------


def cropped_camera(rng, size, name):
    """A camera 1.5-2.5 m from the subject aimed off-centre, so parts leave the image on any side.
    Distortion is milder (k1 only, |k1| <= 0.05): parts reach ~50 degrees off axis here."""
    d = rng.uniform(1500.0, 2500.0)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    center = np.array([d * np.cos(azimuth), d * np.sin(azimuth), rng.uniform(500.0, 1500.0)])
    target = SUBJECT_CENTRE + rng.uniform(-500.0, 500.0, 3)
    return make_camera(size, 1.2 * size[0], center, target, np.array([rng.uniform(-0.05, 0.05), 0, 0, 0, 0]), name)


def test_overlap_counts_equal_the_counts_of_the_rendered_masks():
    # Both come from the same spans, so they agree exactly, also for parts clipped at the image
    # border; the observed mask is random noise so every span boundary matters.
    rng = np.random.default_rng(3)
    touched_border = 0
    for i, size in enumerate([(160, 120), (97, 73), (200, 150), (64, 64)]):
        for camera in (subject_camera(rng, size, f"far{i}"), cropped_camera(rng, size, f"near{i}")):
            transforms = body_parts(random_body_poses(rng, 12))
            observed = rng.random((camera.height, camera.width)) < 0.5
            inter, area = overlap_counts(camera, transforms, BODY_CONES, ObservedMask.from_mask(observed))
            masks = render_masks(camera, transforms, BODY_CONES)
            np.testing.assert_array_equal(area, masks.sum(axis=(1, 2)))
            np.testing.assert_array_equal(inter, (masks & observed).sum(axis=(1, 2)))
            assert inter.dtype == area.dtype == np.int64
            border = masks[:, 0].any(1) | masks[:, -1].any(1) | masks[:, :, 0].any(1) | masks[:, :, -1].any(1)
            touched_border += int(border.sum())
    assert touched_border >= 20  # clipping was exercised


def test_one_call_over_views_equals_the_counts_of_each_views_masks():
    # overlap_counts_views scores every (view, particle) pair in one compiled call: views of
    # different sizes (the scratch rows are the tallest view's), and a view 65,536 pixels wide
    # whose table is int32 (scored in a call of its own, its column put back in place). Each
    # column must equal the counts of that view's own rendered masks.
    rng = np.random.default_rng(8)
    cameras = [subject_camera(rng, (160, 120), "a"), subject_camera(rng, (97, 201), "b"),
               make_camera((65536, 3), 400.0, (3000.0, 0.0, 900.0), SUBJECT_CENTRE, name="wide"),
               cropped_camera(rng, (64, 48), "c")]
    transforms = body_parts(random_body_poses(rng, 9))
    observed = [rng.random((camera.height, camera.width)) < 0.5 for camera in cameras]
    prepared = [ObservedMask.from_mask(mask) for mask in observed]
    assert prepared[2].prefix.dtype == np.int32 and prepared[0].prefix.dtype == np.uint16
    inter, area = overlap_counts_views(cameras, transforms, BODY_CONES, prepared)
    assert inter.shape == area.shape == (9, 4)
    for v, camera in enumerate(cameras):
        masks = render_masks(camera, transforms, BODY_CONES)
        np.testing.assert_array_equal(area[:, v], masks.sum(axis=(1, 2)))
        np.testing.assert_array_equal(inter[:, v], (masks & observed[v]).sum(axis=(1, 2)))
    assert area[:, 2].sum() > 0 and area[:, 0].min() > 0  # the wide view sees the subject too


def test_observed_prefix_counts_are_each_rows_running_foreground_count():
    # The row tables the kernel reads: against a plain cumulative sum, for a bool mask, an
    # 8-bit 0/255 mask and a 0/2 float mask (nonzero is foreground), and the int32 table of a
    # view 65,536 pixels wide.
    rng = np.random.default_rng(12)
    for shape, kind in (((48, 64), bool), ((31, 17), np.uint8), ((7, 65536), np.float64), ((1, 1), bool)):
        foreground = rng.random(shape) < 0.4
        mask = foreground if kind is bool else (foreground * (255 if kind is np.uint8 else 2)).astype(kind)
        prepared = ObservedMask.from_mask(mask)
        expected = np.concatenate([np.zeros((shape[0], 1), np.int64), np.cumsum(foreground, axis=1)], axis=1)
        assert prepared.prefix.dtype == (np.int32 if shape[1] >= 65536 else np.uint16)
        np.testing.assert_array_equal(prepared.prefix, expected)
        assert prepared.area == foreground.sum()


def test_one_call_over_views_checks_every_view():
    rng = np.random.default_rng(9)
    cameras = [subject_camera(rng, (160, 120), "good"), subject_camera(rng, (160, 120), "bad")]
    transforms = body_parts(random_body_poses(rng, 2))
    masks = [ObservedMask.from_mask(np.zeros((120, 160), dtype=bool)), ObservedMask.from_mask(np.zeros((120, 161)))]
    with pytest.raises(ValueError, match="'bad'"):
        overlap_counts_views(cameras, transforms, BODY_CONES, masks)
    with pytest.raises(ValueError, match="2 cameras but 1"):
        overlap_counts_views(cameras, transforms, BODY_CONES, masks[:1])
    inter, area = overlap_counts_views([], transforms, BODY_CONES, [])
    assert inter.shape == area.shape == (2, 0)


def test_clipped_parts_match_the_oracle():
    # Parts partly outside the image: the clipped spans agree with the oracle as well as in full
    # views (the 0.01). Measured IoU min 0.9986.
    rng = np.random.default_rng(8)
    for i in range(3):
        camera = cropped_camera(rng, (160, 120), f"near{i}")
        transforms = body_parts(random_body_poses(rng, 3))
        oracle = dense_masks(camera, transforms, BODY_CONES)
        fast = render_masks(camera, transforms, BODY_CONES)
        for f, o in zip(fast, oracle):
            assert o[0].any() or o[-1].any() or o[:, 0].any() or o[:, -1].any()  # clipped
            assert iou(f, o) >= 0.99


@pytest.mark.parametrize("size", [(1, 1), (7, 5), (33, 17), (161, 121), (97, 203)])
def test_odd_image_sizes(size):
    # Masks have shape (P, H, W) = (P, height, width), agree with the counts and with the oracle.
    width, height = size
    camera = make_camera(size, 1.0 * max(size), (0.0, -3000.0, 900.0), SUBJECT_CENTRE)
    transforms = body_parts(random_body_poses(np.random.default_rng(width), 2))
    masks = render_masks(camera, transforms, BODY_CONES)
    assert masks.shape == (2, height, width) and masks.dtype == bool
    observed = np.ones((height, width), dtype=bool)
    inter, area = overlap_counts(camera, transforms, BODY_CONES, ObservedMask.from_mask(observed))
    np.testing.assert_array_equal(area, masks.sum(axis=(1, 2)))
    np.testing.assert_array_equal(inter, area)
    oracle = dense_masks(camera, transforms, BODY_CONES)
    # Tiny images have few pixels, a differing boundary pixel weighs much: compare pixel counts.
    assert np.count_nonzero(masks ^ oracle) <= max(2, 0.01 * np.count_nonzero(masks | oracle))


# --- analytic silhouettes ----------------------------------------------------------------------


def test_end_on_cylinder_renders_as_the_near_disc():
    # Stick (length 400, radius 40) with its axis on the optical axis, near end at depth 1000,
    # f = 810 px: the near disc (radius 32.4 px) hides the far one (23.1 px). The area is within
    # 2 % of pi r^2 (the 16-gon is area-preserving, and counting pixel centres of a 32 px disc
    # errs by a few tenths of a percent: measured 0.6 %); the IoU with the pixel-centre disc
    # >= 0.97 (measured 0.992: a 16-gon departs from its circle by up to 0.6 px).
    camera = make_camera((161, 121), 810.0, (-1200.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    transforms, cones = stick_parts([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0], 400.0, 40.0)
    mask = render_masks(camera, transforms, cones)[0]
    r_px = 810.0 * 40.0 / 1000.0
    assert abs(mask.sum() - np.pi * r_px**2) <= 0.02 * np.pi * r_px**2
    v, u = np.mgrid[0:121, 0:161]
    disc = (u - 80.0) ** 2 + (v - 60.0) ** 2 <= r_px**2
    assert iou(mask, disc) >= 0.97
    # The oracle is exact (no pixel centre lies on the circle: u^2 + v^2 = 1049.76 has no integer
    # solution).
    np.testing.assert_array_equal(dense_masks(camera, transforms, cones)[0], disc)
    inter, area = overlap_counts(camera, transforms, cones, ObservedMask.from_mask(disc))
    assert area[0] == mask.sum() and inter[0] == (mask & disc).sum()


def test_side_on_cylinder_has_the_perspective_width_and_length():
    # Stick (length 400, radius 40) side-on at 2 m, f = 800 px, no distortion: width
    # 2 f r / sqrt(d^2 - r^2) = 32.0 px (~ 2 f r / d) and length 2 f (L / 2) / (d - r) = 163.3 px
    # (f L / d = 160 plus the near halves of the end caps) within 1 px, the pixel-centre
    # quantisation of a span.
    camera, transforms, cones, half_length, half_width = side_on_scene(400.0, 40.0, 2000.0, 800.0, (240, 120))
    cx, cy = camera.K[0, 2], camera.K[1, 2]
    mask = render_masks(camera, transforms, cones)[0]
    centre_row = np.count_nonzero(mask[int(round(cy))])  # cy = 59.5: the row below the axis
    centre_col = np.count_nonzero(mask[:, int(round(cx))])
    assert abs(centre_col - 2 * half_width) <= 1.0
    assert abs(centre_row - 2 * half_length) <= 1.0
    assert abs(2 * half_width - 2 * 800.0 * 40.0 / 2000.0) < 0.01
    # The contour rulings are exact lines without distortion: the column count is exactly the
    # number of pixel centres between them.
    assert centre_col == pixel_centres_within(cy, half_width, 120)


def test_part_entirely_behind_the_camera_contributes_nothing():
    camera = make_camera((160, 120), 150.0, (0.0, -3000.0, 900.0), SUBJECT_CENTRE)
    transforms = body_parts(random_body_poses(np.random.default_rng(1), 3))
    behind, length = segment_transform([0.0, -3500.0, 900.0], [100.0, -3900.0, 1000.0])
    observed = ObservedMask.from_mask(np.ones((120, 160), dtype=bool))
    alone = overlap_counts(camera, behind[None, None], np.array([[0.0, length, 50.0, 50.0]]), observed)
    assert alone[0][0] == alone[1][0] == 0
    assert not dense_masks(camera, behind[None, None], np.array([[0.0, length, 50.0, 50.0]])).any()
    with_it = np.concatenate([transforms, np.broadcast_to(behind, (3, 1, 4, 4))], axis=1)
    cones = np.concatenate([BODY_CONES, [[0.0, length, 50.0, 50.0]]])
    expected = overlap_counts(camera, transforms, BODY_CONES, observed)
    np.testing.assert_array_equal(expected, overlap_counts(camera, with_it, cones, observed))


def test_part_straddling_the_camera_plane_is_dropped():
    # Documented behaviour of render.py: a part with any outline point closer than MIN_DEPTH_MM to
    # the camera plane contributes nothing (tracking cameras stand metres from the subject). The
    # oracle shows what is dropped: the part's front half would cover many pixels.
    camera = make_camera((160, 120), 150.0, (0.0, -3000.0, 900.0), SUBJECT_CENTRE)
    straddler, length = segment_transform([50.0, -3300.0, 900.0], [50.0, -2000.0, 900.0])
    cones = np.array([[0.0, length, 40.0, 40.0]])
    assert dense_masks(camera, straddler[None, None], cones).sum() > 100
    observed = ObservedMask.from_mask(np.ones((120, 160), dtype=bool))
    assert overlap_counts(camera, straddler[None, None], cones, observed)[1][0] == 0
    assert not render_masks(camera, straddler[None, None], cones).any()
    transforms = body_parts(random_body_poses(np.random.default_rng(2), 3))
    with_it = np.concatenate([transforms, np.broadcast_to(straddler, (3, 1, 4, 4))], axis=1)
    expected = overlap_counts(camera, transforms, BODY_CONES, observed)
    actual = overlap_counts(camera, with_it, np.concatenate([BODY_CONES, cones]), observed)
    np.testing.assert_array_equal(expected, actual)


def test_overlapping_parts_are_counted_once():
    # Two crossing sticks: the rendered area is the area of the union of their masks, exactly,
    # and less than the sum of their areas.
    camera = make_camera((160, 120), 200.0, (0.0, -3000.0, 0.0), (0.0, 0.0, 0.0))
    a, length = segment_transform([-600.0, 0.0, -300.0], [600.0, 0.0, 300.0])
    b, _ = segment_transform([-600.0, 0.0, 300.0], [600.0, 0.0, -300.0])
    cones = np.array([[0.0, length, 60.0, 60.0]] * 2)
    both = np.stack([a, b])[None]
    single = [render_masks(camera, T[None, None], cones[:1])[0] for T in (a, b)]
    observed = ObservedMask.from_mask(np.ones((120, 160), dtype=bool))
    area = overlap_counts(camera, both, cones, observed)[1][0]
    assert area == np.count_nonzero(single[0] | single[1]) == render_masks(camera, both, cones)[0].sum()
    overlap = np.count_nonzero(single[0] & single[1])
    assert overlap > 50 and area == single[0].sum() + single[1].sum() - overlap
    # The same part twice is the same area.
    twice = np.stack([a, a])[None]
    assert overlap_counts(camera, twice, cones, observed)[1][0] == single[0].sum()


@pytest.mark.parametrize("where", [(-2500.0, 0.0), (2500.0, 0.0), (0.0, -2000.0), (0.0, 2000.0)])
def test_parts_outside_the_image_have_zero_area(where):
    # In front of the camera but beside the field of view (left, right, above, below).
    camera = make_camera((160, 120), 160.0, (0.0, -3000.0, 0.0), (0.0, 0.0, 0.0))
    x, z = where
    T, length = segment_transform([x - 200.0, 0.0, z], [x + 200.0, 0.0, z + 100.0])
    cones = np.array([[0.0, length, 50.0, 30.0]])
    assert camera.world_to_camera(T[:3, 3])[2] > 0
    observed = ObservedMask.from_mask(np.ones((120, 160), dtype=bool))
    inter, area = overlap_counts(camera, T[None, None], cones, observed)
    assert inter[0] == area[0] == 0
    assert not render_masks(camera, T[None, None], cones).any()
    assert not dense_masks(camera, T[None, None], cones).any()


def test_part_covering_the_image_fills_every_pixel():
    # A 2 m-radius drum in front of the camera covers the whole image: every row's span is clipped
    # on both sides.
    camera = make_camera((97, 73), 100.0, (0.0, -3000.0, 0.0), (0.0, 0.0, 0.0), dist=np.array([0.1, 0, 0, 0, 0]))
    T, length = segment_transform([0.0, -1500.0, 0.0], [0.0, 500.0, 0.0])
    cones = np.array([[0.0, length, 2000.0, 2000.0]])
    observed = np.zeros((73, 97), dtype=bool)
    observed[10:20, 5:50] = True
    inter, area = overlap_counts(camera, T[None, None], cones, ObservedMask.from_mask(observed))
    assert area[0] == 97 * 73 and inter[0] == 450


def test_empty_batches():
    camera = make_camera((32, 24), 40.0, (0.0, -3000.0, 900.0), SUBJECT_CENTRE)
    observed = ObservedMask.from_mask(np.ones((24, 32), dtype=bool))
    inter, area = overlap_counts(camera, np.zeros((0, 15, 4, 4)), BODY_CONES, observed)
    assert inter.shape == area.shape == (0,)
    assert render_masks(camera, np.zeros((0, 15, 4, 4)), BODY_CONES).shape == (0, 24, 32)
    inter, area = overlap_counts(camera, np.zeros((3, 0, 4, 4)), np.zeros((0, 4)), observed)
    assert inter.tolist() == area.tolist() == [0, 0, 0]


# --- input validation --------------------------------------------------------------------------


def small_scene():
    camera = make_camera((64, 48), 60.0, (0.0, -3000.0, 900.0), SUBJECT_CENTRE, name="side")
    transforms = body_parts(random_body_poses(np.random.default_rng(0), 2))
    return camera, transforms, ObservedMask.from_mask(np.ones((48, 64), dtype=bool))


@pytest.mark.parametrize(
    "transforms_shape, cones_shape",
    [((2, 15, 4), (15, 4)), ((15, 4, 4), (15, 4)), ((2, 15, 3, 4), (15, 4)), ((2, 15, 4, 4), (15, 3)),
     ((2, 15, 4, 4), (14, 4)), ((2, 15, 4, 4), (15,))],
)
def test_bad_shapes_raise_value_error(transforms_shape, cones_shape):
    camera, _, observed = small_scene()
    transforms, cones = np.zeros(transforms_shape), np.ones(cones_shape)
    with pytest.raises(ValueError, match="shape"):
        overlap_counts(camera, transforms, cones, observed)
    with pytest.raises(ValueError, match="shape"):
        render_masks(camera, transforms, cones)


def test_non_finite_cones_raise_value_error():
    camera, transforms, observed = small_scene()
    cones = BODY_CONES.copy()
    cones[3, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        overlap_counts(camera, transforms, cones, observed)


@pytest.mark.parametrize("cone", [(100.0, 100.0, 50.0, 50.0), (100.0, 0.0, 50.0, 50.0), (0.0, 100.0, -50.0, 40.0)])
def test_degenerate_cones_raise_value_error(cone):
    camera, _, observed = small_scene()
    T, _ = segment_transform([0.0, 0.0, 900.0], [0.0, 0.0, 1000.0])
    with pytest.raises(ValueError, match="cones"):
        overlap_counts(camera, T[None, None], np.array([cone]), observed)


def test_observed_mask_size_mismatch_names_the_camera():
    camera, transforms, _ = small_scene()
    with pytest.raises(ValueError, match="'side'"):
        overlap_counts(camera, transforms, BODY_CONES, ObservedMask.from_mask(np.ones((64, 48), dtype=bool)))


@pytest.mark.parametrize("ring_points", [3, 0, -4, 4.5])
def test_bad_ring_points_raise_value_error(ring_points):
    camera, transforms, observed = small_scene()
    with pytest.raises(ValueError, match="ring_points"):
        overlap_counts(camera, transforms, BODY_CONES, observed, ring_points=ring_points)
    with pytest.raises(ValueError, match="ring_points"):
        render_masks(camera, transforms, BODY_CONES, ring_points=ring_points)


def test_minimum_ring_points_still_render():
    camera, transforms, observed = small_scene()
    assert (overlap_counts(camera, transforms, BODY_CONES, observed, ring_points=4)[1] > 0).all()
    assert DEFAULT_RING_POINTS >= 4


def test_float32_input_gives_the_float64_result():
    camera, transforms, observed = small_scene()
    t32 = transforms.astype(np.float32)
    for a, b in zip(overlap_counts(camera, t32, BODY_CONES.astype(np.float32), observed),
                    overlap_counts(camera, t32.astype(np.float64), BODY_CONES, observed)):
        np.testing.assert_array_equal(a, b)


# --- ObservedMask ------------------------------------------------------------------------------


def test_observed_mask_prefix_sums_and_area():
    rng = np.random.default_rng(4)
    mask = rng.random((13, 29)) < 0.4
    observed = ObservedMask.from_mask(mask)
    assert observed.shape == (13, 29)
    assert observed.prefix.shape == (13, 30) and np.issubdtype(observed.prefix.dtype, np.integer)
    assert observed.area == mask.sum() and isinstance(observed.area, int)
    for c in range(30):
        np.testing.assert_array_equal(observed.prefix[:, c], mask[:, :c].sum(axis=1))
    # Any row span [a, b] counts prefix[r, b + 1] - prefix[r, a].
    assert observed.prefix[5, 20] - observed.prefix[5, 3] == mask[5, 3:20].sum()


@pytest.mark.parametrize("width", [65535, 65536, 70001])
def test_observed_mask_prefix_holds_wide_rows(width):
    # The prefix dtype may be narrow for cache's sake; it must still hold a full row's count.
    observed = ObservedMask.from_mask(np.ones((2, width), dtype=bool))
    assert observed.prefix[:, -1].tolist() == [width, width]
    assert observed.area == 2 * width


def test_observed_mask_accepts_uint8_nonzero_as_foreground():
    mask = np.zeros((4, 5), dtype=np.uint8)
    mask[1, 2], mask[3, 0], mask[3, 4] = 255, 1, 128
    observed = ObservedMask.from_mask(mask)
    assert observed.area == 3
    np.testing.assert_array_equal(observed.prefix, ObservedMask.from_mask(mask > 0).prefix)


@pytest.mark.parametrize("shape", [(5,), (2, 3, 4)])
def test_observed_mask_rejects_non_2d(shape):
    with pytest.raises(ValueError, match="shape"):
        ObservedMask.from_mask(np.zeros(shape, dtype=bool))


# --- determinism -------------------------------------------------------------------------------


def test_repeated_calls_give_identical_counts():
    rng = np.random.default_rng(5)
    camera = subject_camera(rng, (160, 120), "det")
    transforms = body_parts(random_body_poses(rng, 33))
    observed = ObservedMask.from_mask(rng.random((120, 160)) < 0.3)
    first = overlap_counts(camera, transforms, BODY_CONES, observed)
    for _ in range(3):
        again = overlap_counts(camera, transforms, BODY_CONES, observed)
        np.testing.assert_array_equal(first[0], again[0])
        np.testing.assert_array_equal(first[1], again[1])


def test_results_do_not_depend_on_the_number_of_threads():
    # The particles are split into chunks by thread count; each particle's counts must not depend
    # on the chunking. 37 particles: chunk boundaries differ between 1 and N threads.
    rng = np.random.default_rng(6)
    camera = subject_camera(rng, (160, 120), "threads")
    transforms = body_parts(random_body_poses(rng, 37))
    observed = ObservedMask.from_mask(rng.random((120, 160)) < 0.3)
    default = numba.get_num_threads()
    parallel = overlap_counts(camera, transforms, BODY_CONES, observed), render_masks(camera, transforms, BODY_CONES)
    try:
        numba.set_num_threads(1)
        serial = overlap_counts(camera, transforms, BODY_CONES, observed), render_masks(camera, transforms, BODY_CONES)
    finally:
        numba.set_num_threads(default)
    np.testing.assert_array_equal(parallel[0][0], serial[0][0])
    np.testing.assert_array_equal(parallel[0][1], serial[0][1])
    np.testing.assert_array_equal(parallel[1], serial[1])
    # A batch gives each particle what it gets alone.
    alone = [overlap_counts(camera, transforms[p : p + 1], BODY_CONES, observed)[1][0] for p in (0, 17, 36)]
    assert alone == [parallel[0][1][p] for p in (0, 17, 36)]
