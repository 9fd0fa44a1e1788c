"""A silhouette-boundary chamfer term for the body: a likelihood with a slope.

Eq. 3's ``1 - IoU`` stops changing once a limb has left its silhouette: a forearm 5 px beside the
observed one and one 50 px beside it cost the same. The term here still sees how far off it is.
It is the bidirectional chamfer distance between the rendered and the observed silhouettes, in
the spirit of the second paper's boundary likelihood (ICPR 2004, Eq. 3-4,
:mod:`hoitrack_cli.tracking.likelihood`'s chamfer distance map, reused here):

- **model -> observed**: points on the outline of every rendered part are looked up (bilinearly)
  in the chamfer distance map *of the observed silhouette* (Borgefors 3-4, pixels, 0 on the
  silhouette, less :data:`HALF_PIXEL`): a point inside the silhouette costs nothing, one outside
  costs its distance to it.
  The outline of each part, not of the union, is sampled, so outline points hidden inside other
  parts (the torso's sides under the arms) cost nothing either: they lie inside the silhouette
  when the pose is right;
- **observed -> model**: points on the observed silhouette's edge (:func:`likelihood.contour_pixels`,
  evenly thinned to at most ``boundary_points``) cost their distance to the nearest rendered
  part (0 inside one), cut off at :data:`OBSERVED_TRUNCATION_PX` (a robust chamfer: shadows and
  noise blobs in the observed silhouette cost a constant, not a pull): a limb the model leaves out
  is seen within that distance.

Each direction is the mean over its points; the view's term is their **sum**, so a long part shifted
sideways by ``d`` pixels costs about ``d`` (half its outline is ``d`` outside, half the observed edge
``d`` from the model), and it is divided by the view's scale ``sqrt(|D|)`` (pixels, ``|D|`` the
observed area) to be independent of the resolution. The term is the mean over views (views with an
empty silhouette have no edge and contribute 0), dimensionless like ``1 - IoU``.

How a part is outlined
----------------------
A part (a truncated cone, axis ``z0..z1``, radii ``r0, r1``) is drawn in the image as a tapered
capsule: its axis points projected through the full camera model, each with the image radius
``fx r / depth``. The outline samples are the points ``samples`` evenly along the axis, offset by that
radius on both sides, perpendicular to the projected axis; the distance from an image point to the
part is its distance to the projected axis segment minus the interpolated radius. This is exact for
the sides of a cone seen sideways under a pinhole and an approximation elsewhere: the capsule's round
end caps stick out up to one radius beyond a cap seen edge-on (only free ends -- head, hands, feet --
show it, and only in the observed -> model direction, where it makes the term smaller by at most
that). No particle's mask is rendered: the cost is ``P x (parts x samples + boundary points x
parts)`` per view, a small fraction of the span renderer's. The per-view work (projection,
outlines, look-ups, the residuals' assembly) runs in a few compiled calls
(:mod:`hoitrack_cli.tracking.chamfer_kernel`), bit for bit the NumPy forms that
``tests/test_chamfer_kernel.py`` keeps as the reference; the parts' axes in the camera frame stay
NumPy matrix products.

Shapes: P particles, R parts, C views, H x W an image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from ..core.camera import Camera
from ..render.spans import ObservedMask, check_parts
from .chamfer_kernel import (
    bilinear_at,
    outline_distances,
    outline_kernel,
    project_axes,
    truncate,
    write_residuals,
)
from .likelihood import chamfer_distance_map, contour_pixels

DEFAULT_SAMPLES = 5
"""Outline samples along each part's axis, per side (the ends included)."""
DEFAULT_BOUNDARY_POINTS = 128
"""Observed edge points kept per view (evenly thinned)."""
OBSERVED_TRUNCATION_PX = 3.0
"""The observed -> model distances are cut off here (pixels): real silhouettes carry shadows under
the feet and specks of segmentation noise (the shipped captures do: a flat shadow ellipse around
the feet), whose edge points would otherwise pull the nearest limb towards them. Measured on
walk_stick (4 views, seed 0): with no cut the legs were dragged into the floor shadow in 30
frames (leg error 43 -> 200 mm); refining the annealed estimate of frames 5, 15, 25 with a 10 px
cut raised their joint error (49 -> 62 mm on average), with 3 px lowered it (49 -> 36 mm). The
model -> observed direction is not cut: a model outline outside the observed silhouette is
evidence of a wrong pose however far out it is, and noise can only shorten it."""
HALF_PIXEL = 0.5
"""The distance map runs between pixel centres; the continuous silhouette reaches half a pixel
beyond its outermost pixel centres, so a model point's distance to it is the map's value less
this (at least 0): an outline point exactly on the observed outline then costs nothing."""


@njit(cache=True, nogil=True)
def _bilinear_kernel(image, u_in, v_in, out):  # pragma: no cover - compiled
    for k in range(u_in.shape[0]):
        out[k] = bilinear_at(image, u_in[k], v_in[k])


def bilinear_sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``image`` sampled bilinearly at ``uv`` (..., 2) = (column, row) pixels, clipped into the
    image (to ``size - 1.001``); NaN where a coordinate is not finite.

    Parameters
    ----------
    image : ndarray of shape (H, W)
    uv : ndarray of shape (..., 2)

    Returns
    -------
    ndarray of shape (...)
    """
    image = np.ascontiguousarray(image, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64)
    flat = uv.reshape(-1, 2)
    out = np.empty(flat.shape[0])
    _bilinear_kernel(image, np.ascontiguousarray(flat[:, 0]), np.ascontiguousarray(flat[:, 1]), out)
    return out.reshape(uv.shape[:-1])


def mask_from_observed(observed: ObservedMask) -> np.ndarray:
    """The boolean silhouette (H, W) behind an :class:`ObservedMask` (from its row prefix sums)."""
    return np.diff(observed.prefix.astype(np.int64), axis=1) > 0


@dataclass(frozen=True)
class ChamferView:
    """One view's observed silhouette, prepared for the chamfer term.

    Attributes
    ----------
    distance : ndarray of shape (H, W)
        Pixels to the nearest silhouette pixel (0 on it); None for an empty silhouette.
    boundary : ndarray of shape (Q, 2)
        Edge points ``(u, v)`` of the silhouette, at most ``boundary_points``.
    scale : float
        ``sqrt(|D|)``, pixels (1 for an empty silhouette).
    """

    distance: np.ndarray | None
    boundary: np.ndarray
    scale: float

    @classmethod
    def from_mask(cls, mask: np.ndarray, boundary_points: int = DEFAULT_BOUNDARY_POINTS) -> ChamferView:
        mask = np.asarray(mask, dtype=bool)
        if mask.ndim != 2:
            raise ValueError(f"Invalid mask shape {mask.shape}: expected (H, W).")
        if int(boundary_points) < 1:
            raise ValueError(f"boundary_points must be >= 1, got {boundary_points!r}")
        area = int(mask.sum())
        if area == 0:
            return cls(None, np.zeros((0, 2)), 1.0)
        edge = contour_pixels(mask)
        if len(edge) > boundary_points:
            edge = edge[np.round(np.linspace(0, len(edge) - 1, int(boundary_points))).astype(np.int64)]
        return cls(chamfer_distance_map(mask), edge, float(np.sqrt(area)))


def project_parts(camera: Camera, transforms: np.ndarray, cones: np.ndarray,
                  samples: int = DEFAULT_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Axis points of every part in the image and their image radii.

    Each part's axis points ``z0 + t (z1 - z0)`` (``t`` evenly from 0 to 1) in the camera frame,
    projected through the full camera model (:meth:`hoitrack_cli.core.camera.Camera.project`'s
    arithmetic, compiled: :mod:`hoitrack_cli.tracking.chamfer_kernel`).

    Parameters
    ----------
    camera : Camera
    transforms : ndarray of shape (P, R, 4, 4)
        Part-to-world transforms.
    cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)``, mm.
    samples : int
        Points along each axis, >= 2 (the two ends included).

    Returns
    -------
    centres : ndarray of shape (P, R, S, 2)
        Pixels; NaN behind the camera.
    radii : ndarray of shape (P, R, S)
        ``fx r / depth``, pixels.
    """
    t = _axis_fractions(samples)
    transforms, cones = check_parts(transforms, cones)
    origins, axes = _camera_frame_axes(camera, transforms)
    n_particles, n_parts = origins.shape[:2]
    centres = np.empty((n_particles, n_parts, len(t), 2))
    radii = np.empty((n_particles, n_parts, len(t)))
    project_axes(origins, axes, cones, t, camera.K, camera.dist, centres, radii)
    return centres, radii


def outline_points(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Both sides of each part's capsule: its axis points offset by their radii along the image
    normal of the projected axis, shape (P, R, 2 S, 2). A part seen end-on (axis shorter than
    1e-6 px) is offset along the image u axis.

    Parameters
    ----------
    centres, radii : the output of :func:`project_parts`, (P, R, S, 2) and (P, R, S)
    """
    centres = np.ascontiguousarray(centres, dtype=np.float64)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    if centres.ndim != 4 or centres.shape[2] < 1 or centres.shape[3] != 2 or radii.shape != centres.shape[:3]:
        raise ValueError(f"Invalid shapes centres {centres.shape}, radii {radii.shape}: expected (P, R, S, 2) "
                         "and (P, R, S) with S >= 1")
    out = np.empty((*centres.shape[:2], 2 * centres.shape[2], 2))
    outline_kernel(centres, radii, out)
    return out


def _axis_fractions(samples: int) -> np.ndarray:
    """``np.linspace(0, 1, samples)`` (S,), read-only and shared; samples >= 2."""
    if int(samples) < 2:
        raise ValueError(f"samples must be >= 2, got {samples!r}")
    return _linspace01(int(samples))


@lru_cache(maxsize=16)
def _linspace01(samples: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, samples)
    t.setflags(write=False)
    return t


def _camera_frame_axes(camera: Camera, transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each part's origin and axis direction in the camera frame, (P, R, 3) each. The products
    stay NumPy's ``matmul`` (BLAS, which may fuse multiply-adds), so that the kernels' numbers
    are NumPy's on any build."""
    origins = transforms[..., :3, 3] @ camera.R.T + camera.t
    axes = transforms[..., :3, 2] @ camera.R.T
    return np.ascontiguousarray(origins), np.ascontiguousarray(axes)


@njit(cache=True, nogil=True, fastmath=True)
def _distances_to_capsules(points, a, b, ra, rb, out):  # pragma: no cover - compiled
    # Serial: on a loaded 2-core machine a prange version ran 4x slower than this (threads
    # waiting on each other); the span renderer already spreads the particles over the cores.
    n_particles, n_parts = a.shape[0], a.shape[1]
    for p in range(n_particles):
        # The particle's visible parts, with what every point needs of them.
        ax, ay = np.empty(n_parts), np.empty(n_parts)
        dx, dy = np.empty(n_parts), np.empty(n_parts)
        inv2, r0, dr = np.empty(n_parts), np.empty(n_parts), np.empty(n_parts)
        n = 0
        for j in range(n_parts):
            if not (np.isfinite(a[p, j, 0]) and np.isfinite(b[p, j, 0]) and np.isfinite(ra[p, j])
                    and np.isfinite(rb[p, j])):
                continue
            ax[n], ay[n] = a[p, j, 0], a[p, j, 1]
            dx[n], dy[n] = b[p, j, 0] - a[p, j, 0], b[p, j, 1] - a[p, j, 1]
            length2 = dx[n] * dx[n] + dy[n] * dy[n]
            if length2 < 1e-12:  # seen end-on: the larger end disc
                inv2[n], r0[n], dr[n] = 0.0, max(ra[p, j], rb[p, j]), 0.0
            else:
                inv2[n], r0[n], dr[n] = 1.0 / length2, ra[p, j], rb[p, j] - ra[p, j]
            n += 1
        for i in range(points.shape[0]):
            qx, qy = points[i, 0], points[i, 1]
            best = np.inf
            for j in range(n):
                t = min(max(((qx - ax[j]) * dx[j] + (qy - ay[j]) * dy[j]) * inv2[j], 0.0), 1.0)
                ex, ey = qx - ax[j] - t * dx[j], qy - ay[j] - t * dy[j]
                radius = r0[j] + t * dr[j]
                reach = best + radius
                e2 = ex * ex + ey * ey
                if reach > 0.0 and e2 >= reach * reach:  # no nearer than the best so far
                    continue
                best = min(best, np.sqrt(e2) - radius)
            out[p, i] = max(best, 0.0) if n > 0 else np.nan


def distances_to_parts(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Pixels from each image point to the nearest part's capsule (0 inside one), shape (P, Q).

    Parameters
    ----------
    points : ndarray of shape (Q, 2)
    centres, radii : the output of :func:`project_parts`, (P, R, S, 2) and (P, R, S)
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty((centres.shape[0], points.shape[0]))
    _distances_to_capsules(points, np.ascontiguousarray(centres[:, :, 0]), np.ascontiguousarray(centres[:, :, -1]),
                           np.ascontiguousarray(radii[:, :, 0]), np.ascontiguousarray(radii[:, :, -1]), out)
    return out


def view_distances(camera: Camera, view: ChamferView, transforms: np.ndarray, cones: np.ndarray,
                   samples: int = DEFAULT_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Both directions' point distances in one view, pixels.

    The outline points are those of :func:`outline_points` of :func:`project_parts`, part by part
    (each part's ``S`` points on one side, then the ``S`` on the other), computed and looked up in
    one compiled pass (:func:`hoitrack_cli.tracking.chamfer_kernel.outline_distances`).

    Returns
    -------
    model_to_observed : ndarray of shape (P, R x 2 S)
        Each outline point's distance to the observed silhouette (NaN behind the camera).
    observed_to_model : ndarray of shape (P, Q)
        Each observed edge point's distance to the nearest part, at most :data:`OBSERVED_TRUNCATION_PX`.
    """
    t = _axis_fractions(samples)
    transforms, cones = check_parts(transforms, cones)
    if view.distance is None:
        return np.zeros((transforms.shape[0], 0)), np.zeros((transforms.shape[0], 0))
    if view.distance.shape != (camera.height, camera.width):
        raise ValueError(f"view {camera.name!r}: silhouette {view.distance.shape} does not match the camera "
                         f"({camera.height}, {camera.width})")
    origins, axes = _camera_frame_axes(camera, transforms)
    n_particles, n_parts = origins.shape[:2]
    to_observed = np.empty((n_particles, n_parts * 2 * len(t)))
    ends_a, ends_b = np.empty((n_particles, n_parts, 2)), np.empty((n_particles, n_parts, 2))
    radii_a, radii_b = np.empty((n_particles, n_parts)), np.empty((n_particles, n_parts))
    outline_distances(origins, axes, cones, t, camera.K, camera.dist,
                      np.ascontiguousarray(view.distance, dtype=np.float64), HALF_PIXEL,
                      to_observed, ends_a, ends_b, radii_a, radii_b)
    boundary = np.ascontiguousarray(view.boundary, dtype=np.float64)
    to_model = np.empty((n_particles, boundary.shape[0]))
    _distances_to_capsules(boundary, ends_a, ends_b, radii_a, radii_b, to_model)
    truncate(to_model, OBSERVED_TRUNCATION_PX)
    return to_observed, to_model


def chamfer_terms(cameras: Sequence[Camera], views: Sequence[ChamferView], transforms: np.ndarray,
                  cones: np.ndarray, samples: int = DEFAULT_SAMPLES) -> np.ndarray:
    """The chamfer term of every particle in every view (module notes), shape (P, C).

    ``(mean model -> observed + mean observed -> model) / sqrt(|D|)``; 0 for a view with an empty
    silhouette.
    """
    if len(cameras) != len(views):
        raise ValueError(f"{len(cameras)} cameras but {len(views)} chamfer views")
    out = np.zeros((transforms.shape[0], len(cameras)))
    for v, (camera, view) in enumerate(zip(cameras, views)):
        if view.distance is None:
            continue
        to_observed, to_model = view_distances(camera, view, transforms, cones, samples)
        total = _nanmean(to_observed) + _nanmean(to_model)
        out[:, v] = np.where(np.isfinite(total), total, np.inf) / view.scale
    return out


def chamfer_residuals(cameras: Sequence[Camera], views: Sequence[ChamferView], transforms: np.ndarray,
                      cones: np.ndarray, samples: int = DEFAULT_SAMPLES) -> np.ndarray:
    """The point distances as one least-squares residual vector per particle, shape (P, N).

    Each view's distances are divided by its scale and by the square root of its point counts,
    so the sum of squares is the mean over views of ``mean d^2 (model -> observed) + mean d^2
    (observed -> model)`` over ``|D|``: the squared analogue of :func:`chamfer_terms`, smooth
    almost everywhere (for :mod:`hoitrack_cli.tracking.refine`). Points behind the camera give 0.
    """
    n_views = len(cameras)
    pairs = [(camera, view) for camera, view in zip(cameras, views) if view.distance is not None]
    if not pairs:
        return np.zeros((transforms.shape[0], 0))
    blocks = [view_distances(camera, view, transforms, cones, samples) for camera, view in pairs]
    out = np.empty((transforms.shape[0], sum(d.shape[1] for pair in blocks for d in pair)))
    column = 0
    for (_, view), pair in zip(pairs, blocks):
        for d in pair:
            write_residuals(d, view.scale * np.sqrt(d.shape[1] * n_views), out, column)
            column += d.shape[1]
    return out


def _nanmean(values: np.ndarray) -> np.ndarray:
    count = np.isfinite(values).sum(axis=1)
    total = np.where(np.isfinite(values), values, 0.0).sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def chamfer_views(observed: Sequence[ObservedMask],
                  boundary_points: int = DEFAULT_BOUNDARY_POINTS) -> list[ChamferView]:
    """:class:`ChamferView` of each observed mask."""
    return [ChamferView.from_mask(mask_from_observed(m), boundary_points) for m in observed]
