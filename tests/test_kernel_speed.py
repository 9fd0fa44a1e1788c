"""Tests of the span kernel's fast paths (hoitrack_cli.render.spans): they must decide every pixel as
the plain forms they replaced.

- The scan conversion runs the rows between two chain vertices in a plain loop instead of testing
  the chains on every row. Its oracle is the row-by-row walk it replaced, compiled here with the
  same numba flags (so the same floating-point operations decide each pixel), on random convex
  polygons whose vertices often sit exactly on pixel rows and columns (the ties).
- A span that overlaps or touches its row's last or first span is merged into it. Its oracle is
  the union of the parts rendered one at a time, each into a mask of its own.
"""

import numpy as np
import pytest
from helpers import make_camera
from numba import njit

from hoitrack_cli.models.body import body_model, standing_pose
from hoitrack_cli.models.kinematic import clamp_to_limits, forward_kinematics
from hoitrack_cli.render import spans as S


@njit(cache=False, fastmath=True, nogil=True)
def _row_by_row_scan(pu, pv, start, stop, width, height, mask):
    """The scan conversion before the fast paths: both chains tested on every row, every span
    painted into ``mask`` (H, W) bool. Returns the row range, as ``_scan_convex``."""
    m = stop - start
    top = start
    bottom = start
    for i in range(start + 1, stop):
        if pv[i] < pv[top]:
            top = i
        if pv[i] > pv[bottom]:
            bottom = i
    row0 = max(0, int(np.ceil(pv[top])))
    row1 = min(height - 1, int(np.floor(pv[bottom])))
    if row0 > row1 or m < 3:
        return height, -1
    fa = top
    fb = fa + 1 if fa + 1 < stop else start
    ba = top
    bb = ba - 1 if ba > start else stop - 1
    f_next, b_next = pv[fb], pv[bb]
    f_slope = S._edge_slope(pu, pv, fa, fb)
    b_slope = S._edge_slope(pu, pv, ba, bb)
    f_x = pu[fa] + (row0 - pv[fa]) * f_slope
    b_x = pu[ba] + (row0 - pv[ba]) * b_slope
    for r in range(row0, row1 + 1):
        if f_next <= r and fb != bottom:
            while f_next <= r and fb != bottom:
                fa = fb
                fb = fa + 1 if fa + 1 < stop else start
                f_next = pv[fb]
            f_slope = S._edge_slope(pu, pv, fa, fb)
            f_x = pu[fa] + (r - pv[fa]) * f_slope
        if b_next <= r and bb != bottom:
            while b_next <= r and bb != bottom:
                ba = bb
                bb = ba - 1 if ba > start else stop - 1
                b_next = pv[bb]
            b_slope = S._edge_slope(pu, pv, ba, bb)
            b_x = pu[ba] + (r - pv[ba]) * b_slope
        xf = f_x
        xb = b_x
        f_x += f_slope
        b_x += b_slope
        if xf > xb:
            xf, xb = xb, xf
        c0 = max(0, int(np.ceil(xf)))
        c1 = min(width - 1, int(np.floor(xb)))
        for c in range(c0, c1 + 1):
            mask[r, c] = True
    return row0, row1


def _spans_mask(count, spans, height, width):
    """The pixels of the bucketed spans, (H, W) bool; clears nothing."""
    mask = np.zeros((height, width), dtype=bool)
    for r in range(height):
        for k in range(count[r]):
            mask[r, spans[r, k, 0]:spans[r, k, 1] + 1] = True
    return mask


def _convex_polygon(rng, width, height, snap):
    """A random convex polygon (counter-clockwise in the image, as the outlines), 3-16 vertices,
    some of them outside the image; with ``snap`` the coordinates are whole or half pixels."""
    n = int(rng.integers(3, 17))
    centre = rng.uniform(-0.2, 1.2, 2) * (width, height)
    radii = rng.uniform(0.5, 0.6 * height, 2)
    angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
    u = centre[0] + radii[0] * np.cos(angles)
    v = centre[1] + radii[1] * np.sin(angles)
    if snap:
        u, v = np.round(2.0 * u) / 2.0, np.round(2.0 * v) / 2.0
    if rng.random() < 0.5:
        u, v = u[::-1].copy(), v[::-1].copy()
    return u, v


@pytest.mark.parametrize("snap", [False, True])
def test_scan_between_vertices_decides_every_pixel_as_the_row_by_row_walk(snap):
    rng = np.random.default_rng(17 + snap)
    width, height = 57, 43
    count = np.zeros(height, dtype=np.int32)
    spans = np.empty((height, 8, 2), dtype=np.int32)
    checked_rows = 0
    for _ in range(400):
        u, v = _convex_polygon(rng, width, height, snap)
        pu = np.concatenate([[1e9], u])  # the polygon from index 1, as pieces in the scratch arrays
        pv = np.concatenate([[-1e9], v])
        expected = np.zeros((height, width), dtype=bool)
        rows = _row_by_row_scan(pu, pv, 1, pu.size, width, height, expected)
        count[:] = 0
        got_rows = S._scan_convex(pu, pv, 1, pu.size, width, height, count, spans)
        assert got_rows == rows
        assert np.all(count <= 1)  # one convex polygon: at most one span a row
        np.testing.assert_array_equal(_spans_mask(count, spans, height, width), expected)
        checked_rows += int(expected.any(axis=1).sum())
    assert checked_rows > 2000  # most polygons reach into the image


def _union_of_parts(camera, transforms, cones):
    """Each part rendered alone into its own masks, OR-ed: (P, H, W) bool."""
    union = np.zeros((transforms.shape[0], camera.height, camera.width), dtype=bool)
    for part in range(cones.shape[0]):
        union |= S.render_masks(camera, transforms[:, part:part + 1], cones[part:part + 1])
    return union


@pytest.mark.parametrize("dist", [(0.0, 0.0, 0.0, 0.0, 0.0), (-0.12, 0.03, 0.002, -0.001, 0.0)])
def test_merged_spans_count_the_union_of_the_parts_rendered_alone(dist):
    # Limbs beside the trunk and crossed legs overlap and touch in many rows: the merges into a
    # row's last and first spans are exercised, and a wrong merge changes the union.
    model = body_model()
    rng = np.random.default_rng(5)
    params = np.tile(standing_pose(model), (24, 1))
    params[:, 3:] += rng.normal(0.0, 0.5, (24, model.n_params - 3))
    transforms = np.ascontiguousarray(forward_kinematics(model, clamp_to_limits(model, params))[:, model.rendered])
    cones = model.cones[model.rendered]
    camera = make_camera((160, 120), 130.0, np.array([3500.0, 900.0, 1200.0]), np.array([0.0, 0.0, 900.0]),
                         np.array(dist), "cam")
    union = _union_of_parts(camera, transforms, cones)
    np.testing.assert_array_equal(S.render_masks(camera, transforms, cones), union)
    observed = union[0] | (rng.random(union[0].shape) < 0.3)
    inter, area = S.overlap_counts(camera, transforms, cones, S.ObservedMask.from_mask(observed))
    np.testing.assert_array_equal(area, union.sum(axis=(1, 2)))
    np.testing.assert_array_equal(inter, (union & observed).sum(axis=(1, 2)))


def test_many_parts_in_one_row_count_their_union():
    # Thirty thin upright cylinders side by side in one view, some overlapping, some touching,
    # some apart, in a shuffled order: rows with many spans (the sorted union) and with merges.
    rng = np.random.default_rng(3)
    n_parts = 30
    xs = np.cumsum(rng.choice([6.0, 10.0, 14.0, 30.0], n_parts))  # mm apart along world y
    order = rng.permutation(n_parts)
    transforms = np.tile(np.eye(4), (2, n_parts, 1, 1))
    transforms[:, :, 1, 3] = xs[order] - xs.mean()
    transforms[1, :, 2, 3] += rng.normal(0.0, 40.0, n_parts)  # second particle: staggered heights
    cones = np.tile([0.0, 400.0, 6.0, 6.0], (n_parts, 1))
    camera = make_camera((200, 120), 300.0, np.array([1500.0, 0.0, 200.0]), np.array([0.0, 0.0, 200.0]),
                         np.zeros(5), "cam")
    union = _union_of_parts(camera, transforms, cones)
    assert union.any(axis=2).sum() > 50
    observed = rng.random(union[0].shape) < 0.5
    inter, area = S.overlap_counts(camera, transforms, cones, S.ObservedMask.from_mask(observed))
    np.testing.assert_array_equal(area, union.sum(axis=(1, 2)))
    np.testing.assert_array_equal(inter, (union & observed).sum(axis=(1, 2)))
