"""The chamfer term's per-view work (projection, outlines, distance-map look-ups) in compiled code.

:func:`hoitrack_cli.tracking.refine.refine_body_pose` evaluates
:func:`hoitrack_cli.tracking.chamfer.chamfer_residuals` some 11 times a frame, on 41 poses (the
forward-difference Jacobian) or one, x 8 views x 16 parts (body40's and the stick). In NumPy each
view was some thirty calls on arrays of a few thousand numbers (the projection with distortion,
the capsules' outlines, the bilinear look-ups, ``nan_to_num``, ``stack``, ``linspace``), so Python
and allocation, not arithmetic, set its cost. Here a view is two NumPy products and four compiled
calls: :func:`outline_distances` (projection, outline and look-up per particle and part), the
capsule-distance kernel of :mod:`~hoitrack_cli.tracking.chamfer` (unchanged), :func:`truncate`
and :func:`write_residuals`. :func:`project_axes` and :func:`outline_kernel` serve the public
:func:`~hoitrack_cli.tracking.chamfer.project_parts` and
:func:`~hoitrack_cli.tracking.chamfer.outline_points`.

Semantics: exactly those of the NumPy forms they replace (``tests/test_chamfer_kernel.py`` keeps
them as the reference and compares bit for bit):

- a part's axis in the camera frame, ``T[:3, 3] @ R^T + t`` and ``T[:3, 2] @ R^T``, stays in
  NumPy (the callers compute it, two calls a view): ``matmul`` goes through BLAS, whose kernel
  here gives ``fma(x2, R[i, 2], fma(x1, R[i, 1], x0 R[i, 0]))`` (checked against an exact
  ``fma``), not the plain sum, and another CPU or BLAS build may do either: no loop follows it
  everywhere;
- the axis points ``origin + axis z`` (``z = z0 + t (z1 - z0)``, ``t`` NumPy's ``linspace``, passed
  in), the pinhole division by the depth (1 behind the camera, where the point becomes NaN) and
  :func:`hoitrack_cli.core.camera.distort_normalized` term by term, left to right as Python
  evaluates it; pixels ``(fx xd + s yd) + cx``, ``fy yd + cy``; radii ``(fx r) / depth``;
- the outline (:func:`hoitrack_cli.tracking.chamfer.outline_points`): the axis ``c[-1] - c[0]``,
  its length ``sqrt(x^2 + y^2)`` (``np.linalg.norm``), ``[1, 0]`` when not longer than 1e-6 px or
  NaN, the normal ``(-y, x)``; the ``S`` points offset by ``+r n``, then the ``S`` offset by ``-r n``;
- the look-up: :func:`bilinear_at` (also behind :func:`~hoitrack_cli.tracking.chamfer.bilinear_sample`),
  then ``np.maximum(d - 1/2, 0)`` (NaN kept); ``np.minimum(d, cut)``; ``np.nan_to_num`` and the
  division by the view's denominator.

No fused multiply-add in the kernels (fastmath is off) and only element-wise arithmetic and one
two-term sum (the norm), so the results are NumPy's bit for bit (numpy 2.4 here); the tests add a
1e-12 relative comparison that another NumPy build would pass even if it summed differently.

Shapes: P particles, R parts, S samples along an axis, Q observed edge points, H x W an image.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..core.camera import MIN_DEPTH_MM

_HUGE = np.finfo(np.float64).max


@njit(cache=True, nogil=True, inline="always")
def bilinear_at(image, u, v):  # pragma: no cover - compiled
    """``image`` (H, W) at the point ``(u, v)`` (column, row), clipped into the image (to
    ``size - 1.001``); NaN where a coordinate is not finite."""
    if not (np.isfinite(u) and np.isfinite(v)):
        return np.nan
    h, w = image.shape
    u = min(max(u, 0.0), w - 1.001)
    v = min(max(v, 0.0), h - 1.001)
    u0, v0 = int(np.floor(u)), int(np.floor(v))
    fu, fv = u - u0, v - v0
    return ((1 - fu) * (1 - fv) * image[v0, u0] + fu * (1 - fv) * image[v0, u0 + 1]
            + (1 - fu) * fv * image[v0 + 1, u0] + fu * fv * image[v0 + 1, u0 + 1])


@njit(cache=True, nogil=True, inline="always")
def _project_part(origin, axis, cone, t, K, dist, u_out, v_out, r_out):  # pragma: no cover - compiled
    """One part's S axis points -> pixels (NaN behind the camera) and image radii, into the (S,)
    outputs; origin, axis (3,) in the camera frame."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    two_p1, two_p2 = 2.0 * p1, 2.0 * p2
    fx, skew, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    for s in range(t.shape[0]):
        z = cone[0] + t[s] * (cone[1] - cone[0])
        r = cone[2] + t[s] * (cone[3] - cone[2])
        depth = origin[2] + axis[2] * z
        if not depth > MIN_DEPTH_MM:
            u_out[s], v_out[s], r_out[s] = np.nan, np.nan, np.nan
            continue
        x = (origin[0] + axis[0] * z) / depth
        y = (origin[1] + axis[1] * z) / depth
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + two_p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + two_p2 * x * y
        u_out[s] = fx * xd + skew * yd + cx
        v_out[s] = fy * yd + cy
        r_out[s] = fx * r / depth


@njit(cache=True, nogil=True)
def project_axes(origins, axes, cones, t, K, dist, centres, radii):  # pragma: no cover - compiled
    """:func:`hoitrack_cli.tracking.chamfer.project_parts`: origins, axes (P, R, 3) in the camera
    frame, cones (R, 4), t (S,) -> centres (P, R, S, 2), radii (P, R, S), written in place."""
    n_samples = t.shape[0]
    u, v, r = np.empty(n_samples), np.empty(n_samples), np.empty(n_samples)
    for p in range(origins.shape[0]):
        for j in range(origins.shape[1]):
            _project_part(origins[p, j], axes[p, j], cones[j], t, K, dist, u, v, r)
            for s in range(n_samples):
                centres[p, j, s, 0], centres[p, j, s, 1], radii[p, j, s] = u[s], v[s], r[s]


@njit(cache=True, nogil=True, inline="always")
def _normal(u, v):  # pragma: no cover - compiled
    """The unit normal ``(-y, x)`` of the projected axis ``c[-1] - c[0]``; ``(-0, 1)`` for an axis
    not longer than 1e-6 px or NaN."""
    ax, ay = u[-1] - u[0], v[-1] - v[0]
    length = np.sqrt(ax * ax + ay * ay)
    if length > 1e-6:
        return -(ay / length), ax / length
    return -0.0, 1.0


@njit(cache=True, nogil=True)
def outline_kernel(centres, radii, out):  # pragma: no cover - compiled
    """:func:`hoitrack_cli.tracking.chamfer.outline_points`: centres (P, R, S, 2), radii (P, R, S)
    -> out (P, R, 2 S, 2)."""
    n_samples = centres.shape[2]
    for p in range(centres.shape[0]):
        for j in range(centres.shape[1]):
            nx, ny = _normal(centres[p, j, :, 0], centres[p, j, :, 1])
            for s in range(n_samples):
                ox, oy = radii[p, j, s] * nx, radii[p, j, s] * ny
                out[p, j, s, 0], out[p, j, s, 1] = centres[p, j, s, 0] + ox, centres[p, j, s, 1] + oy
                out[p, j, n_samples + s, 0] = centres[p, j, s, 0] - ox
                out[p, j, n_samples + s, 1] = centres[p, j, s, 1] - oy


@njit(cache=True, nogil=True)
def outline_distances(origins, axes, cones, t, K, dist, distance, half_pixel,
                      to_observed, ends_a, ends_b, radii_a, radii_b):  # pragma: no cover - compiled
    """One view's model -> observed distances and the capsules' ends, in place.

    origins, axes (P, R, 3) in the camera frame, cones (R, 4), t (S,), distance (H, W) ->
    to_observed (P, R x 2 S)
    (``max(bilinear - half_pixel, 0)``, NaN behind the camera), ends_a, ends_b (P, R, 2) and
    radii_a, radii_b (P, R): the first and last axis point and their radii.
    """
    n_samples = t.shape[0]
    u, v, r = np.empty(n_samples), np.empty(n_samples), np.empty(n_samples)
    for p in range(origins.shape[0]):
        for j in range(origins.shape[1]):
            _project_part(origins[p, j], axes[p, j], cones[j], t, K, dist, u, v, r)
            ends_a[p, j, 0], ends_a[p, j, 1], radii_a[p, j] = u[0], v[0], r[0]
            ends_b[p, j, 0], ends_b[p, j, 1], radii_b[p, j] = u[-1], v[-1], r[-1]
            nx, ny = _normal(u, v)
            column = j * 2 * n_samples
            for side in range(2):
                for s in range(n_samples):
                    ox, oy = r[s] * nx, r[s] * ny
                    if side == 0:
                        d = bilinear_at(distance, u[s] + ox, v[s] + oy) - half_pixel
                    else:
                        d = bilinear_at(distance, u[s] - ox, v[s] - oy) - half_pixel
                    to_observed[p, column + side * n_samples + s] = d if (d >= 0.0 or np.isnan(d)) else 0.0


@njit(cache=True, nogil=True)
def truncate(values, cut):  # pragma: no cover - compiled
    """``np.minimum(values, cut)`` in place (NaN kept), values (P, Q)."""
    for p in range(values.shape[0]):
        for i in range(values.shape[1]):
            d = values[p, i]
            if not (d <= cut or np.isnan(d)):
                values[p, i] = cut


@njit(cache=True, nogil=True)
def write_residuals(values, denominator, out, column):  # pragma: no cover - compiled
    """``np.nan_to_num(values, nan=0) / denominator`` into ``out[:, column:column + Q]``;
    values (P, Q), out (P, N)."""
    for p in range(values.shape[0]):
        for i in range(values.shape[1]):
            d = values[p, i]
            if np.isnan(d):
                d = 0.0
            elif d == np.inf:
                d = _HUGE
            elif d == -np.inf:
                d = -_HUGE
            out[p, column + i] = d / denominator
