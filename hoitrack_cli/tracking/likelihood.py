"""Silhouette likelihoods: Eq. 3 of Kjellstrom, Kragic & Black (CVPR 2010), in log space.

Eq. 3 weighs a particle by ``w = exp(-beta * (1 - |D & D^| / |D | D^|))``: one minus the
intersection-over-union of the observed silhouette D and the rendered one D^. With several views
(the object tracker uses all eight) the per-view errors are **averaged** before scaling by beta::

    log w = -beta * mean_v (1 - IoU_v)

so beta keeps the same meaning whatever the number of views (a sum would make eight views an
eight times sharper likelihood at the same beta), and the error is the same quantity as the
held-out error of Eq. 7.

Conventions: when both silhouettes are empty their union is empty and the IoU is defined as 1
(perfect agreement, error 0); a rendered silhouette that misses a non-empty observation has IoU 0.
Log-weights are returned unnormalised; the filter normalises them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit, prange

from ..core.camera import Camera
from ..render.pyramid import MAX_LEVEL, MaskPyramid, level_camera
from ..render.spans import (
    DEFAULT_RING_POINTS,
    ObservedMask,
    overlap_counts_views,
    render_masks,
)


def iou_from_counts(intersection: np.ndarray, rendered: np.ndarray, observed_area: int | np.ndarray) -> np.ndarray:
    """``|D & D^| / |D | D^|`` from the three counts.

    Parameters
    ----------
    intersection, rendered : ndarray of shape (P,)
    observed_area : int or ndarray broadcastable to (P,)

    Returns
    -------
    ndarray of float64, shape (P,)
        1 where both silhouettes are empty.
    """
    intersection = np.asarray(intersection, dtype=np.float64)
    union = np.asarray(rendered, dtype=np.float64) + observed_area - intersection
    return np.where(union > 0, intersection / np.maximum(union, 1.0), 1.0)


def silhouette_errors(
    cameras: Sequence[Camera],
    observed: Sequence[ObservedMask | MaskPyramid],
    transforms: np.ndarray,
    cones: np.ndarray,
    ring_points: int = DEFAULT_RING_POINTS,
    level: int = 0,
) -> np.ndarray:
    """``1 - IoU`` of every particle in every view, all views in one compiled call.

    Parameters
    ----------
    cameras : sequence of C cameras
    observed : sequence of C observed masks (ObservedMask or MaskPyramid), matching the cameras' sizes
    transforms : ndarray of shape (P, R, 4, 4)
        Part-to-world transforms of the rendered parts.
    cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)`` of each part.
    level : int
        Mask pyramid level (:mod:`hoitrack_cli.render.pyramid`): 0 is full resolution; k > 0 scores
        on the grid reduced 2^k times (the level-k camera against the level-k mask, exact there),
        and needs every observation to be a :class:`MaskPyramid` holding that level.

    Returns
    -------
    ndarray of shape (P, C)
    """
    if len(cameras) != len(observed):
        raise ValueError(f"{len(cameras)} cameras but {len(observed)} observed masks")
    masks = [_pyramid_level(mask, level, camera) for camera, mask in zip(cameras, observed)]
    if level:
        cameras = [level_camera(camera, level) for camera in cameras]
    inter, area = overlap_counts_views(cameras, transforms, cones, masks, ring_points)
    return 1.0 - iou_from_counts(inter, area, np.array([mask.area for mask in masks]))


def _pyramid_level(mask: ObservedMask | MaskPyramid, level: int, camera: Camera) -> ObservedMask:
    if isinstance(mask, MaskPyramid):
        return mask.level(level)
    if level:
        raise ValueError(f"pyramid level {level} needs a MaskPyramid for camera {camera.name!r}, got an ObservedMask")
    return mask


def pyramid_schedule(n_layers: int, level: int, fine_layers: int = 1) -> tuple[int, ...]:
    """Pyramid level of each annealing layer, coarse to fine.

    Layers are numbered as the annealed particle filter runs them (layer 0 first, the broadest):
    the last ``fine_layers`` run at full resolution (level 0), the ones before at ``level``. With
    ``level = 0`` every layer is at full resolution (the paper's behaviour).

    Returns
    -------
    tuple of int, length n_layers
    """
    for name, value in (("n_layers", n_layers), ("level", level), ("fine_layers", fine_layers)):
        if isinstance(value, bool) or int(value) != value or value < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    if n_layers < 1:
        raise ValueError(f"n_layers must be at least 1, got {n_layers!r}")
    if level > MAX_LEVEL:
        raise ValueError(f"level must be at most {MAX_LEVEL}, got {level!r}")
    coarse = max(0, int(n_layers) - int(fine_layers))
    return (int(level),) * coarse + (0,) * (int(n_layers) - coarse)


def log_likelihood(errors: np.ndarray, beta: float) -> np.ndarray:
    """Eq. 3 in log space: ``-beta * mean over views of (1 - IoU)``.

    Parameters
    ----------
    errors : ndarray of shape (P,) or (P, C)
        Per-view silhouette errors ``1 - IoU``.
    beta : float
        The annealing layer's smoothing parameter (larger = sharper).

    Returns
    -------
    ndarray of shape (P,)
    """
    errors = np.asarray(errors, dtype=np.float64)
    if errors.ndim == 2:
        errors = errors.mean(axis=1)
    elif errors.ndim != 1:
        raise ValueError(f"Invalid errors shape {errors.shape}: expected (P,) or (P, C).")
    if not beta >= 0:
        raise ValueError(f"beta must be non-negative, got {beta!r}")
    return -beta * errors


# --------------------------------------------------------------------------------------------
# Hand likelihoods (ICPR 2004, Sections 3.1 and 4.1): chamfer distance map, boundary and region
# --------------------------------------------------------------------------------------------
#
# The hand model of the second paper is matched to a silhouette by two features:
#
# - the **boundary likelihood** (Eq. 3-4), ``L_b = prod_j exp(-d_j^2 / sigma^2)``: each contour
#   point C_j of the projected model is scored by its distance d_j to the observed silhouette's
#   edge, read from the **chamfer distance map** of that edge (Borgefors' two-pass algorithm, the
#   paper's Section 3.1), so ``log L_b = -sum_j d_j^2 / sigma^2``;
# - the **region likelihood**, ``L_r = P_alpha^{N_a}``: N_a model pixels lying outside the
#   observed silhouette, each explained by a segmentation false negative of probability P_alpha.
#   Optionally (not in the paper) also ``P_beta^{N_b}`` for the N_b silhouette pixels the model
#   leaves uncovered: the paper's one-sided terms cost nothing for a model that shrinks inside the
#   silhouette (a finger bent behind the palm while the observed one is extended), see
#   :func:`region_log_likelihood`;
# - combined, ``L = L_b x L_r``: in log space a sum (:func:`hand_log_likelihood`).
#
# Contours are 4-connected inner boundaries: a foreground pixel with a background 4-neighbour.
# Pixels beyond the image border count as neither (a silhouette cut by the border, e.g. at the
# wrist, has no edge there).
#
# Chamfer weights and OpenCV
# --------------------------
# :func:`chamfer_distance_map` runs the two raster passes of Borgefors (1986) with a 3x3 mask of
# weight ``a`` for the 4 edge neighbours and ``b`` for the 4 diagonal ones, and divides by ``a``
# (``normalise=True``) so the result is in pixels. The default ``(3, 4)`` is Borgefors' integer
# 3-4 chamfer; divided by 3 it is within [-5.7 %, +5.4 %] of the Euclidean distance (along a
# direction (dx, dy), dx >= dy, it measures dx + dy / 3; the ratio to sqrt(dx^2 + dy^2) ranges
# from 2 sqrt(2) / 3 at 45 degrees to sqrt(10) / 3 at dy / dx = 1 / 3).
# ``cv2.distanceTransform(src, type, cv2.DIST_MASK_3)`` is the same two-pass 3x3 algorithm with
# fixed weights (distances to the nearest *zero* pixel of ``src``, so pass ``~features``):
# ``DIST_L1`` uses (1, 2), ``DIST_C`` (1, 1) -- both reproduced exactly by passing those weights
# -- and ``DIST_L2`` (0.955, 1.3693), which OpenCV evaluates in 16.16 fixed point (equal here to
# float32 round-off). OpenCV's C++/Python API accepts no user weights for the 3x3 mask, hence
# this implementation. ``DIST_L2`` with ``DIST_MASK_PRECISE`` is the exact Euclidean transform,
# which the 3-4 chamfer approximates within the bound above.

CHAMFER_34 = (3.0, 4.0)
"""Borgefors' integer 3-4 chamfer weights (edge, diagonal)."""


@njit(cache=True, nogil=True)
def _chamfer_passes(dist, a, b):  # pragma: no cover - compiled
    height, width = dist.shape
    for r in range(height):  # forward pass: neighbours above and to the left
        for c in range(width):
            d = dist[r, c]
            if r > 0:
                if c > 0:
                    d = min(d, dist[r - 1, c - 1] + b)
                d = min(d, dist[r - 1, c] + a)
                if c < width - 1:
                    d = min(d, dist[r - 1, c + 1] + b)
            if c > 0:
                d = min(d, dist[r, c - 1] + a)
            dist[r, c] = d
    for r in range(height - 1, -1, -1):  # backward pass: below and to the right
        for c in range(width - 1, -1, -1):
            d = dist[r, c]
            if r < height - 1:
                if c < width - 1:
                    d = min(d, dist[r + 1, c + 1] + b)
                d = min(d, dist[r + 1, c] + a)
                if c > 0:
                    d = min(d, dist[r + 1, c - 1] + b)
            if c < width - 1:
                d = min(d, dist[r, c + 1] + a)
            dist[r, c] = d


def chamfer_distance_map(features: np.ndarray, weights=CHAMFER_34, *, normalise: bool = True) -> np.ndarray:
    """Borgefors' two-pass chamfer distance from every pixel to the nearest feature pixel.

    Parameters
    ----------
    features : ndarray of bool, shape (H, W)
        The feature pixels (e.g. a silhouette's edge, :func:`silhouette_edges`).
    weights : (float, float)
        ``(a, b)``: cost of a step to an edge neighbour and to a diagonal neighbour, ``0 < a <= b``.
    normalise : bool
        Divide by ``a`` (distances in pixels for the 3-4 chamfer).

    Returns
    -------
    ndarray of float64, shape (H, W)
        0 on features; ``inf`` everywhere when there is no feature pixel.
    """
    features = np.asarray(features)
    if features.ndim != 2 or features.size == 0:
        raise ValueError(f"Invalid features shape {features.shape}: expected (H, W) with H, W > 0.")
    a, b = (float(w) for w in weights)
    if not (0.0 < a <= b and np.isfinite(b)):
        raise ValueError(f"weights must be finite with 0 < a <= b, got {weights!r}")
    dist = np.where(features.astype(bool), 0.0, np.inf)
    _chamfer_passes(dist, a, b)
    return dist / a if normalise else dist


def silhouette_edges(mask: np.ndarray) -> np.ndarray:
    """The 4-connected inner boundary of a mask: foreground pixels with a background 4-neighbour.

    Parameters
    ----------
    mask : ndarray of shape (H, W)
        Nonzero = foreground.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"Invalid mask shape {mask.shape}: expected (H, W).")
    m = mask.astype(bool)
    padded = np.pad(m, 1, mode="edge")  # beyond the border: like the border pixel, never an edge
    interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    return m & ~interior


def edge_distance_map(mask: np.ndarray, weights=CHAMFER_34) -> np.ndarray:
    """The chamfer distance map ``d(x, y)`` of a silhouette's edge (pixels), shape (H, W)."""
    return chamfer_distance_map(silhouette_edges(mask), weights)


def contour_pixels(mask: np.ndarray) -> np.ndarray:
    """``(u, v)`` pixel coordinates of a mask's edge (:func:`silhouette_edges`), shape (N, 2)."""
    v, u = np.nonzero(silhouette_edges(mask))
    return np.stack([u, v], axis=-1).astype(np.float64)


def _lookup(distance_map: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance-map values at the nearest pixels of ``points`` (..., 2) in (u, v); a point beyond
    the image gets the value at the nearest border pixel plus its distance to that pixel."""
    height, width = distance_map.shape
    u, v = np.round(points[..., 0]), np.round(points[..., 1])
    uc, vc = np.clip(u, 0, width - 1), np.clip(v, 0, height - 1)
    ok = np.isfinite(uc) & np.isfinite(vc)
    ui = np.where(ok, uc, 0).astype(np.int64)
    vi = np.where(ok, vc, 0).astype(np.int64)
    values = distance_map[vi, ui] + np.hypot(u - uc, v - vc)
    return np.where(ok, values, np.nan)


def boundary_log_likelihood(distance_map: np.ndarray, points: np.ndarray, sigma: float) -> np.ndarray:
    """Eq. 3-4 in log space: ``log L_b = -sum_j d(C_j)^2 / sigma^2`` for P contours.

    Parameters
    ----------
    distance_map : ndarray of shape (H, W)
        The observed edge's distance map (:func:`edge_distance_map`), pixels.
    points : ndarray of shape (P, N, 2) or (N, 2)
        Model contour points ``(u, v)``, pixels; NaN rows are padding and skipped.
    sigma : float
        Disparity standard deviation, pixels (``sigma^2`` is the paper's disparity variance).

    Returns
    -------
    ndarray of shape (P,) (or a float for (N, 2) points)
    """
    distance_map = np.asarray(distance_map, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    single = points.ndim == 2
    points = points[None] if single else points
    if distance_map.ndim != 2 or points.ndim != 3 or points.shape[2] != 2:
        raise ValueError(f"Invalid shapes: distance_map {distance_map.shape} (H, W), points {points.shape} (P, N, 2).")
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma!r}")
    d = _lookup(distance_map, points)
    out = -np.nansum(d * d, axis=1) / (sigma * sigma)
    return float(out[0]) if single else out


def region_log_likelihood(n_outside, p_alpha: float, n_uncovered=None, p_beta: float | None = None) -> np.ndarray:
    """``log L_r = N_a log P_alpha`` (the paper), optionally ``+ N_b log P_beta``.

    Parameters
    ----------
    n_outside : array_like of shape (P,)
        N_a: model pixels outside the observed silhouette.
    p_alpha : float
        Segmentation false-negative probability, in (0, 1).
    n_uncovered : array_like of shape (P,), optional
        N_b: observed silhouette pixels the model does not cover (an extension, see above).
    p_beta : float, optional
        Segmentation false-positive probability, in (0, 1); required with ``n_uncovered``.

    Returns
    -------
    ndarray of shape (P,)
    """
    if not 0.0 < p_alpha < 1.0:
        raise ValueError(f"p_alpha must be in (0, 1), got {p_alpha!r}")
    out = np.asarray(n_outside, dtype=np.float64) * np.log(p_alpha)
    if n_uncovered is not None:
        if p_beta is None or not 0.0 < p_beta < 1.0:
            raise ValueError(f"p_beta must be in (0, 1) when n_uncovered is given, got {p_beta!r}")
        out = out + np.asarray(n_uncovered, dtype=np.float64) * np.log(p_beta)
    return out


def hand_log_likelihood(log_boundary: np.ndarray, log_region: np.ndarray) -> np.ndarray:
    """``log L = log L_b + log L_r`` (``L = L_b x L_r``), shape (P,)."""
    return np.asarray(log_boundary, dtype=np.float64) + np.asarray(log_region, dtype=np.float64)


@njit(cache=True, nogil=True, parallel=True)
def _contour_scores(masks, distance_map, observed, sum_d2, n_contour, n_outside, n_uncovered):  # pragma: no cover
    n, height, width = masks.shape
    for p in prange(n):
        s = 0.0
        count = 0
        outside = 0
        covered = 0
        for r in range(height):
            for c in range(width):
                if not masks[p, r, c]:
                    continue
                if observed[r, c]:
                    covered += 1
                else:
                    outside += 1
                edge = ((r > 0 and not masks[p, r - 1, c]) or (r < height - 1 and not masks[p, r + 1, c])
                        or (c > 0 and not masks[p, r, c - 1]) or (c < width - 1 and not masks[p, r, c + 1]))
                if edge:
                    d = distance_map[r, c]
                    s += d * d
                    count += 1
        sum_d2[p] = s
        n_contour[p] = count
        n_outside[p] = outside
        n_uncovered[p] = covered  # converted below: |D| - covered


def hand_silhouette_scores(
    camera: Camera,
    transforms: np.ndarray,
    cones: np.ndarray,
    observed_mask: np.ndarray,
    distance_map: np.ndarray,
    ring_points: int = DEFAULT_RING_POINTS,
) -> dict[str, np.ndarray]:
    """The counts behind the boundary and region likelihoods, for P rendered particles.

    Each particle's silhouette is rendered (:func:`hoitrack_cli.render.spans.render_masks`), its contour
    pixels are looked up in the observed edge's distance map, and its pixels are counted against
    the observed silhouette.

    Parameters
    ----------
    camera : Camera
    transforms : ndarray of shape (P, R, 4, 4)
    cones : ndarray of shape (R, 4)
    observed_mask : ndarray of bool, shape (H, W)
    distance_map : ndarray of shape (H, W)
        :func:`edge_distance_map` of ``observed_mask``.

    Returns
    -------
    dict of ndarray, each shape (P,)
        ``sum_d2`` (sum of squared contour distances, px^2), ``n_contour``, ``n_outside`` (N_a),
        ``n_uncovered`` (N_b).
    """
    observed_mask = np.ascontiguousarray(observed_mask, dtype=bool)
    distance_map = np.ascontiguousarray(distance_map, dtype=np.float64)
    shape = (camera.height, camera.width)
    if observed_mask.shape != shape or distance_map.shape != shape:
        raise ValueError(f"observed_mask {observed_mask.shape} and distance_map {distance_map.shape} must be {shape}")
    masks = render_masks(camera, transforms, cones, ring_points)
    n = masks.shape[0]
    sum_d2, n_contour = np.zeros(n), np.zeros(n, dtype=np.int64)
    n_outside, covered = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    _contour_scores(masks, distance_map, observed_mask, sum_d2, n_contour, n_outside, covered)
    return {"sum_d2": sum_d2, "n_contour": n_contour, "n_outside": n_outside,
            "n_uncovered": int(observed_mask.sum()) - covered}
