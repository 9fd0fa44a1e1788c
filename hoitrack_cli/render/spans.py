"""Batched silhouette rendering of truncated cones, and overlap counts against an observed mask.

This is the hot path of tracking: P particles x V views x A layers per frame. For each particle the
silhouette of a set of truncated cones is built as per-row pixel spans and scored against the
observed mask through per-row prefix sums, so the cost grows with rows x parts, not with pixels,
and no particle's mask is ever materialised.

How a cone becomes spans
------------------------
A solid truncated cone is the convex hull of its two end discs, so its silhouette is bounded by
the two *contour rulings* (the lines of the cone surface grazed by the viewing rays) and one arc
of each end circle. Both are found exactly in the part's frame: with the camera centre at
``c`` (local coordinates) and the radius slope ``k = (r1 - r0) / (z1 - z0)``, the rulings at angle
``phi`` with ``cx cos(phi) + cy sin(phi) = r0 - k (z0 - cz)`` are the contour; the arc of an end
circle that belongs to the outline is the one where exactly one of the side surface and the end
cap faces the camera. The outline polygon (the two tangent points of each end, plus arc samples
spaced at most ``2 pi / ring_points`` apart) is projected through the full camera model,
distortion included, and scan-converted. Under distortion the image of a ruling bows, so it is
sampled too, about every ``RULING_STEP_PX`` pixels. When the camera looks down the axis (no
contour ruling exists) one projected end disc contains the other and both rings are scanned.
Outline points beyond the radius where the lens model folds back (:func:`distortion_fold_r2`)
are pulled back onto it, so a part reaching far outside the field of view still renders its
in-image portion in the right place.

Arc samples between the exact tangent points sit at ``r * sqrt(t / sin t)`` (``t`` the sample
spacing), which makes each polygon segment's area equal to its circular sector's. For a camera
without distortion the outline is exact up to this sampling; with distortion the polygon joins
exactly distorted boundary points by straight lines, and the dense ray-cast oracle in the tests
bounds the effect.

Pixel ``(row, col)`` is covered when its centre lies inside the polygon (pixel (0, 0) is the
centre of the top-left pixel). The spans of all parts in a row are merged, so overlapping parts
are counted once (the union).

A part with any sampled point closer than :data:`hoitrack_cli.core.camera.MIN_DEPTH_MM` to the camera
plane is dropped: it contributes nothing. (Tracking cameras stand metres from the subject; a part
straddling the camera plane does not occur there.)

The numba kernels are compiled once and cached on disk (``cache=True``). One call scores every
(view, particle) pair of a layer (:func:`overlap_counts_views`): the pairs are spread over the
cores with ``prange`` in one parallel region, and a parallel region costs far more to open than a
particle to score on some threading layers. The mask pyramid of :mod:`hoitrack_cli.render.pyramid`
runs the same kernels on coarser cameras and masks.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from ..core.camera import MIN_DEPTH_MM, Camera
from ..models.kinematic import check_cones

DEFAULT_RING_POINTS = 12
# Under lens distortion the image of a contour ruling bows. It is sampled every
# max(RULING_STEP_PX, 4 x the part's image diameter) pixels, at most MAX_RULING_POINTS interior
# samples: a chord's error grows with the square of its length and matters relative to the
# part's width. For the stick (8 px wide, 300 px long, bowing ~1 px at k1 = 0.15) that gives
# 32 px chords (IoU error < 1 %); short, fat body parts at 640x480 need no samples at all and
# keep the single-polygon fast path.
RULING_STEP_PX = 32.0
MAX_RULING_POINTS = 48


@dataclass(frozen=True)
class ObservedMask:
    """An observed silhouette prepared for overlap counting.

    Attributes
    ----------
    prefix : ndarray of uint16 (int32 for images 65536 pixels wide or more), shape (H, W + 1)
        ``prefix[r, c]`` = number of foreground pixels in row ``r`` left of column ``c``.
    area : int
        Number of foreground pixels, ``|D|``.
    """

    prefix: np.ndarray
    area: int

    @property
    def shape(self) -> tuple[int, int]:
        return self.prefix.shape[0], self.prefix.shape[1] - 1

    @classmethod
    def from_mask(cls, mask: np.ndarray) -> ObservedMask:
        """Parameters: mask : ndarray of bool, shape (H, W)."""
        mask = np.asarray(mask)
        if mask.ndim != 2:
            raise ValueError(f"Invalid mask shape {mask.shape}: expected (H, W).")
        # uint16 holds any row count of an image narrower than 65536 pixels and halves the
        # table's size, which keeps more of it in cache during the random row look-ups.
        dtype = np.uint16 if mask.shape[1] < 65536 else np.int32
        prefix = np.empty((mask.shape[0], mask.shape[1] + 1), dtype=dtype)
        # np.cumsum(axis=1, dtype=uint16) took 0.47 ms for a 406x306 mask (16 masks a frame
        # on walk_stick: 7.5 ms); the compiled loop writes the same integers.
        _row_prefix_counts(np.ascontiguousarray(mask, dtype=np.bool_), prefix)
        return cls(prefix, int(prefix[:, -1].sum(dtype=np.int64)))


@njit(cache=True, nogil=True)
def _row_prefix_counts(mask: np.ndarray, prefix: np.ndarray) -> None:
    """``prefix[r, c]`` = foreground pixels of row ``r`` left of column ``c``; mask (H, W) bool,
    prefix (H, W + 1) integer, written whole."""
    for r in range(mask.shape[0]):
        total = 0
        prefix[r, 0] = 0
        for c in range(mask.shape[1]):
            total += mask[r, c]
            prefix[r, c + 1] = total


def camera_vector(camera: Camera) -> np.ndarray:
    """Pack a camera for the kernels, shape (27,).

    ``[fx, s, cx, fy, cy, k1, k2, p1, p2, k3, R (9, row-major), t (3), centre (3), fold_r2,
    distorted]``: ``fold_r2`` is :func:`distortion_fold_r2`, ``distorted`` 1.0 when any
    distortion coefficient is non-zero.
    """
    # Cached by value (a camera's arrays can be written in place): packing costs ~20 us, the key ~2.
    return _camera_vector(camera.K.tobytes(), camera.dist.tobytes(), camera.R.tobytes(), camera.t.tobytes())


@functools.lru_cache(maxsize=1024)
def _camera_vector(K: bytes, dist: bytes, R: bytes, t: bytes) -> np.ndarray:
    K, dist = np.frombuffer(K).reshape(3, 3), np.frombuffer(dist)
    R, t = np.frombuffer(R).reshape(3, 3), np.frombuffer(t)
    extra = [distortion_fold_r2(tuple(dist)), float(np.any(dist != 0.0))]
    packed = np.concatenate([[K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]], dist, R.ravel(), t, -R.T @ t, extra])
    packed.flags.writeable = False
    return packed


@functools.lru_cache(maxsize=256)  # a rig has a few lenses; np.roots costs ~20 us a call
def distortion_fold_r2(dist: tuple[float, ...]) -> float:
    """Squared normalised radius where the radial distortion folds back, or inf.

    The distorted radius ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` stops increasing where its derivative
    ``1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3`` (``s = r^2``) first reaches zero; beyond it the model maps
    rays back towards the image centre, so a point there lands somewhere meaningless. The kernels
    pull such points back onto this radius, along their own direction (tangential terms, small
    at the fold of any usable lens, are left out of the bound).
    """
    k1, k2, _, _, k3 = (float(v) for v in dist)
    coefficients = [7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]
    while coefficients and coefficients[0] == 0.0:
        coefficients.pop(0)
    if len(coefficients) < 2:
        return np.inf
    roots = np.roots(coefficients)
    positive = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0.0]
    return min(positive) if positive else np.inf


def ring_constants(ring_points: int) -> np.ndarray:
    """``[K, 1 / step, cos(step), sin(step), sqrt(step / sin(step))]`` for ``step = 2 pi / K``.

    The last is the radius factor that gives a polygon segment its circular sector's area.
    """
    if int(ring_points) != ring_points or ring_points < 4:
        raise ValueError(f"ring_points must be an integer of at least 4, got {ring_points!r}")
    return _ring_constants(int(ring_points))


@functools.lru_cache(maxsize=64)
def _ring_constants(ring_points: int) -> np.ndarray:
    step = 2.0 * np.pi / ring_points
    constants = np.array([ring_points, 1.0 / step, np.cos(step), np.sin(step), np.sqrt(step / np.sin(step))])
    constants.flags.writeable = False
    return constants


def check_parts(transforms: np.ndarray, cones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rendered parts as the kernels take them: transforms (P, R, 4, 4) and cones (R, 4), both
    contiguous float64, shapes checked and the cones valid (checked once per distinct set)."""
    transforms = np.ascontiguousarray(transforms, dtype=np.float64)
    cones = np.ascontiguousarray(cones, dtype=np.float64)
    if transforms.ndim != 4 or transforms.shape[2:] != (4, 4):
        raise ValueError(f"Invalid transforms shape {transforms.shape}: expected (P, R, 4, 4).")
    if cones.ndim != 2 or cones.shape[1] != 4 or cones.shape[0] != transforms.shape[1]:
        raise ValueError(f"Invalid cones shape {cones.shape}: expected ({transforms.shape[1]}, 4).")
    _check_cones_once(cones.tobytes(), cones.shape[0])
    return transforms, cones


@functools.lru_cache(maxsize=256)  # a model's cones are checked on every call: ~20 us, the key ~1
def _check_cones_once(cones: bytes, n_parts: int) -> None:
    check_cones(np.frombuffer(cones).reshape(n_parts, 4))


def overlap_counts(
    camera: Camera,
    transforms: np.ndarray,
    cones: np.ndarray,
    observed: ObservedMask,
    ring_points: int = DEFAULT_RING_POINTS,
) -> tuple[np.ndarray, np.ndarray]:
    """``|D & D^|`` and ``|D^|`` for P particles, without materialising their masks.

    Parameters
    ----------
    camera : Camera
        Its size must equal the observed mask's.
    transforms : ndarray of shape (P, R, 4, 4)
        Part-to-world transforms of the rendered parts.
    cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)`` of each part (mm, local z).
    observed : ObservedMask
    ring_points : int
        Samples per end circle.

    Returns
    -------
    intersection : ndarray of int64, shape (P,)
    rendered : ndarray of int64, shape (P,)
    """
    inter, area = overlap_counts_views([camera], transforms, cones, [observed], ring_points)
    return inter[:, 0], area[:, 0]


def overlap_counts_views(
    cameras: Sequence[Camera],
    transforms: np.ndarray,
    cones: np.ndarray,
    observed: Sequence[ObservedMask],
    ring_points: int = DEFAULT_RING_POINTS,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`overlap_counts` of P particles in C views, in one compiled call.

    Parameters
    ----------
    cameras : sequence of C cameras
    transforms : ndarray of shape (P, R, 4, 4)
    cones : ndarray of shape (R, 4)
    observed : sequence of C observed masks, each the size of its camera

    Returns
    -------
    intersection, rendered : ndarray of int64, shape (P, C)
    """
    transforms, cones = check_parts(transforms, cones)
    if len(cameras) != len(observed):
        raise ValueError(f"{len(cameras)} cameras but {len(observed)} observed masks")
    for camera, mask in zip(cameras, observed):
        if mask.shape != (camera.height, camera.width):
            raise ValueError(
                f"observed mask {mask.shape[1]}x{mask.shape[0]} does not match camera "
                f"{camera.name!r} size {camera.width}x{camera.height}"
            )
    ring = ring_constants(ring_points)
    n_particles, n_views = transforms.shape[0], len(cameras)
    inter = np.zeros((n_particles, n_views), dtype=np.int64)
    area = np.zeros((n_particles, n_views), dtype=np.int64)
    if n_particles == 0 or n_views == 0:
        return inter, area
    cams = np.stack([camera_vector(camera) for camera in cameras])
    sizes = np.array([[camera.width, camera.height] for camera in cameras], dtype=np.int64)
    # One call for all views when their tables share a dtype (a homogeneous tuple for numba).
    groups = {}
    for v, mask in enumerate(observed):
        groups.setdefault(mask.prefix.dtype, []).append(v)
    for views in groups.values():
        prefixes = tuple(observed[v].prefix for v in views)
        if len(views) == n_views:
            _overlap_kernel(cams, sizes, transforms, cones, ring, prefixes, inter, area, _n_chunks(inter.size))
            continue
        sub_inter = np.zeros((n_particles, len(views)), dtype=np.int64)
        sub_area = np.zeros((n_particles, len(views)), dtype=np.int64)
        _overlap_kernel(cams[views], sizes[views], transforms, cones, ring, prefixes, sub_inter, sub_area,
                        _n_chunks(sub_inter.size))
        inter[:, views], area[:, views] = sub_inter, sub_area
    return inter, area


def render_masks(
    camera: Camera,
    transforms: np.ndarray,
    cones: np.ndarray,
    ring_points: int = DEFAULT_RING_POINTS,
) -> np.ndarray:
    """Silhouette masks (for overlays and tests), from the same spans as :func:`overlap_counts`.

    Returns
    -------
    ndarray of bool, shape (P, H, W)
    """
    transforms, cones = check_parts(transforms, cones)
    ring = ring_constants(ring_points)
    masks = np.zeros((transforms.shape[0], camera.height, camera.width), dtype=np.bool_)
    if transforms.shape[0] == 0:
        return masks
    _mask_kernel(camera_vector(camera), camera.width, camera.height, transforms, cones, ring, masks,
                 _n_chunks(transforms.shape[0]))
    return masks


def _n_chunks(n_items: int) -> int:
    # A few chunks per thread balance the load; each chunk allocates its scratch buffers once.
    return max(1, min(n_items, 4 * numba.get_num_threads()))


# --------------------------------------------------------------------------------------------
# Kernels. Scalar code on purpose: numba compiles it to tight loops without temporaries.
#
# Scratch buffers per chunk of particles: ``lx, ly, lz`` an outline in the part's frame,
# ``pu, pv`` its pixels, ``count, spans`` the per-row buckets of all parts' spans.


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _camera_row(cam, T, i):
    """Row i of [Rc @ R_part | Rc @ t_part + tc] for the packed camera and a part transform."""
    a, b, c = cam[10 + 3 * i], cam[11 + 3 * i], cam[12 + 3 * i]
    return (
        a * T[0, 0] + b * T[1, 0] + c * T[2, 0],
        a * T[0, 1] + b * T[1, 1] + c * T[2, 1],
        a * T[0, 2] + b * T[1, 2] + c * T[2, 2],
        a * T[0, 3] + b * T[1, 3] + c * T[2, 3] + cam[19 + i],
    )


@njit(cache=True, fastmath=True, nogil=True)
def _project_outline(cam, T, lx, ly, lz, n, pu, pv):
    """Project part-local points ``(lx, ly, lz)[:n]`` to pixels; False if any is behind the camera."""
    # Part-to-camera transform [M | b] = [Rc @ R_part | Rc @ t_part + tc], as scalars (a scratch
    # array here would be a heap allocation per part).
    m00, m01, m02, b0 = _camera_row(cam, T, 0)
    m10, m11, m12, b1 = _camera_row(cam, T, 1)
    m20, m21, m22, b2 = _camera_row(cam, T, 2)
    fx, sk, cx, fy, cy = cam[0], cam[1], cam[2], cam[3], cam[4]
    k1, k2, p1, p2, k3 = cam[5], cam[6], cam[7], cam[8], cam[9]
    fold_r2 = cam[25]
    for i in range(n):
        X = m00 * lx[i] + m01 * ly[i] + m02 * lz[i] + b0
        Y = m10 * lx[i] + m11 * ly[i] + m12 * lz[i] + b1
        Z = m20 * lx[i] + m21 * ly[i] + m22 * lz[i] + b2
        if Z <= MIN_DEPTH_MM:
            return False
        inv_z = 1.0 / Z
        x = X * inv_z
        y = Y * inv_z
        r2 = x * x + y * y
        if r2 > fold_r2:  # beyond the distortion's fold: pull back onto it (distortion_fold_r2)
            shrink = np.sqrt(fold_r2 / r2)
            x *= shrink
            y *= shrink
            r2 = fold_r2
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        pu[i] = fx * xd + sk * yd + cx
        pv[i] = fy * yd + cy
    return True


@njit(cache=True, fastmath=True, nogil=True)
def _arc(z, r, c0, s0, c1, s1, sweep, ring, lx, ly, lz, n):
    """Append an arc of the circle (radius r, height z) from angle (c0, s0) to (c1, s1).

    The arc turns by ``sweep`` radians (its sign is the direction); interior samples are one
    step apart at the area-preserving radius, the two ends are exact. Returns the new count.
    """
    inv_step, step_c, step_s, area_scale = ring[1], ring[2], ring[3], ring[4]
    if sweep < 0.0:
        step_s = -step_s
    lx[n], ly[n], lz[n] = r * c0, r * s0, z
    n += 1
    c, s = c0, s0
    ri = r * area_scale
    for _ in range(int(np.abs(sweep) * inv_step)):
        c, s = c * step_c - s * step_s, s * step_c + c * step_s
        lx[n], ly[n], lz[n] = ri * c, ri * s, z
        n += 1
    lx[n], ly[n], lz[n] = r * c1, r * s1, z
    return n + 1


@njit(cache=True, fastmath=True, nogil=True)
def _ring(z, r, ring, lx, ly, lz, n):
    """Append a closed ring of ``ring[0]`` samples at the area-preserving radius."""
    step_c, step_s = ring[2], ring[3]
    ri = r * ring[4]
    c, s = 1.0, 0.0
    for _ in range(int(ring[0])):
        lx[n], ly[n], lz[n] = ri * c, ri * s, z
        n += 1
        c, s = c * step_c - s * step_s, s * step_c + c * step_s
    return n


@njit(cache=True, fastmath=True, nogil=True)
def _outline_local(cam, T, z0, z1, r0, r1, ring, lx, ly, lz):
    """The silhouette outline of one cone in its own frame (see the module docstring).

    Returns ``(n_a, n_b, inner)`` describing the points written:

    - ``inner < 0``: no contour ruling; ``[0, n_a)`` and ``[n_a, n_a + n_b)`` are the two end rings.
    - otherwise ``[0, n_a)`` is the outline arc of end A (from phi- to phi+), ``[n_a, n_a + n_b)``
      the arc of end B (from phi+ to phi-), so that ``[0, n_a + n_b)`` is the closed outline;
      then ``inner`` interior samples of the phi+ ruling (A to B) and ``inner`` of the phi- ruling
      (A to B). With ``inner > 0`` the outline may bow (distortion) and is scanned in convex pieces.
    """
    # Camera centre in the part frame: c = R_part^T (C - t_part).
    dx, dy, dz = cam[22] - T[0, 3], cam[23] - T[1, 3], cam[24] - T[2, 3]
    cx = T[0, 0] * dx + T[1, 0] * dy + T[2, 0] * dz
    cy = T[0, 1] * dx + T[1, 1] * dy + T[2, 1] * dz
    cz = T[0, 2] * dx + T[1, 2] * dy + T[2, 2] * dz
    q = r0 - (r1 - r0) / (z1 - z0) * (z0 - cz)
    rho = np.sqrt(cx * cx + cy * cy)
    if rho <= np.abs(q):
        # No contour ruling: the camera looks down the axis and one end disc hides the other.
        n_a = _ring(z0, r0, ring, lx, ly, lz, 0)
        return n_a, _ring(z1, r1, ring, lx, ly, lz, n_a) - n_a, -1
    inv_rho = 1.0 / rho
    ca, sa = cx * inv_rho, cy * inv_rho  # direction alpha of the camera around the axis
    cd = q * inv_rho
    sd = np.sqrt(1.0 - cd * cd)
    delta = _fast_arccos(cd)  # only sets how many arc samples fit; the arc ends are exact
    cm, sm = ca * cd + sa * sd, sa * cd - ca * sd  # phi- = alpha - delta
    cp, sp = ca * cd - sa * sd, sa * cd + ca * sd  # phi+ = alpha + delta
    # End A (z0, cap normal -z): the outline arc runs where exactly one of cap and side faces the
    # camera; the side faces it for phi in (phi-, phi+). Cap A faces the camera when cz < z0.
    sweep_a = -(2.0 * np.pi - 2.0 * delta) if cz < z0 else 2.0 * delta
    n_a = _arc(z0, r0, cm, sm, cp, sp, sweep_a, ring, lx, ly, lz, 0)
    # End B (z1, cap normal +z), from phi+ back to phi-; cap B faces the camera when cz > z1.
    sweep_b = (2.0 * np.pi - 2.0 * delta) if cz > z1 else -2.0 * delta
    n = _arc(z1, r1, cp, sp, cm, sm, sweep_b, ring, lx, ly, lz, n_a)
    inner = _ruling_points(cam, cx, cy, cz, z0, z1, max(r0, r1))
    n = _ruling(z0, r0, z1, r1, cp, sp, inner, lx, ly, lz, n)
    _ruling(z0, r0, z1, r1, cm, sm, inner, lx, ly, lz, n)
    return n_a, n - inner - n_a, inner


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _fast_arccos(x):
    """arccos to within 7e-5 rad (Abramowitz & Stegun 4.4.45), for x in [-1, 1]."""
    a = np.abs(x)
    r = np.sqrt(1.0 - a) * (1.5707288 + a * (-0.2121144 + a * (0.0742610 - 0.0187293 * a)))
    return r if x >= 0.0 else np.pi - r


@njit(cache=True, fastmath=True, nogil=True)
def _ruling_points(cam, cx, cy, cz, z0, z1, r_max):
    """Interior samples for each contour ruling: none without distortion (a ruling is then a
    straight image line); with distortion enough to follow its bowed image (see RULING_STEP_PX),
    from the part's length and width seen from its nearest possible point (upper bounds)."""
    if cam[26] == 0.0:
        return 0
    # No point of the part is nearer than its centre's distance less half its length.
    half = 0.5 * (z1 - z0)
    dz = cz - (z0 + half)
    near = max(1.0, np.sqrt(cx * cx + cy * cy + dz * dz) - half)
    focal = max(cam[0], cam[3])
    step = max(RULING_STEP_PX, 4.0 * focal * 2.0 * r_max / near)
    pieces = int(focal * (z1 - z0) / near / step)  # chords of at least one step each
    return min(MAX_RULING_POINTS, max(0, pieces - 1))


@njit(cache=True, fastmath=True, nogil=True)
def _ruling(za, ra, zb, rb, c, s, inner, lx, ly, lz, n):
    """Append ``inner`` evenly spaced interior points of the ruling at angle (c, s) from end a to b."""
    for i in range(1, inner + 1):
        f = i / (inner + 1.0)
        r = ra + (rb - ra) * f
        lx[n], ly[n], lz[n] = r * c, r * s, za + (zb - za) * f
        n += 1
    return n


@njit(cache=True, fastmath=True, nogil=True)
def _scan_convex(pu, pv, start, stop, width, height, count, spans):
    """Bucket the pixel spans of the convex polygon pu/pv[start:stop] by row.

    The polygon is split at its top and bottom vertices into two chains, walked down row by row
    (the classic scan conversion of a convex polygon); between two vertices of either chain the
    rows run in a plain loop. A span that overlaps or touches the row's last span, or its first,
    extends that span instead of taking a slot: the row's union, all that is counted, is the
    same, and its spans stay few (a part's pieces arrive in order along it, and neighbouring
    parts overlap). Returns the range of rows written.
    """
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
    # Neighbours with explicit wrap-around: an integer modulo costs more than the rest of a step.
    # The chains' state lives in scalars (the x on each chain steps by its slope per row): numba
    # cannot prove the span stores leave pu/pv alone, so array reads here would be redone per row.
    fa = top  # forward chain edge fa -> fb
    fb = fa + 1 if fa + 1 < stop else start
    ba = top  # backward chain edge ba -> bb
    bb = ba - 1 if ba > start else stop - 1
    f_next, b_next = pv[fb], pv[bb]
    f_slope = _edge_slope(pu, pv, fa, fb)
    b_slope = _edge_slope(pu, pv, ba, bb)
    f_x = pu[fa] + (row0 - pv[fa]) * f_slope
    b_x = pu[ba] + (row0 - pv[ba]) * b_slope
    slots = spans.shape[1]
    # The last row before each chain's next vertex: row q is before a vertex at height v iff
    # not v <= q, i.e. q <= ceil(v) - 1. Rows up to the nearer one run without the chains.
    f_end = _last_row_before(f_next, fb == bottom, row1)
    b_end = _last_row_before(b_next, bb == bottom, row1)
    r = row0
    while r <= row1:
        # At row r, step each chain past the vertices at or above it (``pv <= r``)...
        if f_next <= r and fb != bottom:
            while f_next <= r and fb != bottom:
                fa = fb
                fb = fa + 1 if fa + 1 < stop else start
                f_next = pv[fb]
            f_slope = _edge_slope(pu, pv, fa, fb)
            f_x = pu[fa] + (r - pv[fa]) * f_slope
            f_end = _last_row_before(f_next, fb == bottom, row1)
        if b_next <= r and bb != bottom:
            while b_next <= r and bb != bottom:
                ba = bb
                bb = ba - 1 if ba > start else stop - 1
                b_next = pv[bb]
            b_slope = _edge_slope(pu, pv, ba, bb)
            b_x = pu[ba] + (r - pv[ba]) * b_slope
            b_end = _last_row_before(b_next, bb == bottom, row1)
        # ...then run the rows before the next vertex of either chain without looking at them.
        last = max(min(f_end, b_end), r)  # always progress (a NaN vertex: then row by row)
        for q in range(r, last + 1):
            xf = f_x
            xb = b_x
            f_x += f_slope
            b_x += b_slope
            if xf > xb:
                xf, xb = xb, xf
            c0 = max(0, int(np.ceil(xf)))
            c1 = min(width - 1, int(np.floor(xb)))
            if c0 > c1:
                continue
            # Add span [c0, c1] to row q: merged into the last or the first span when it
            # overlaps or touches it (their union is one span), else in a new slot. (Written
            # inline: a numba call taking the arrays costs more than the rest of the row.)
            u = np.uintp(q)  # unsigned indices: no negative-index wrap-around per access
            k = count[u]
            j = np.uintp(k - 1)  # the row's last span, read only when there is one
            if k > 0 and c0 <= spans[u, j, 1] + 1 and c1 >= spans[u, j, 0] - 1:
                spans[u, j, 0] = min(c0, spans[u, j, 0])
                spans[u, j, 1] = max(c1, spans[u, j, 1])
            elif k > 1 and c0 <= spans[u, 0, 1] + 1 and c1 >= spans[u, 0, 0] - 1:
                spans[u, 0, 0] = min(c0, spans[u, 0, 0])
                spans[u, 0, 1] = max(c1, spans[u, 0, 1])
            elif k < slots:
                j = np.uintp(k)
                spans[u, j, 0] = c0
                spans[u, j, 1] = c1
                count[u] = k + 1
            else:  # out of slots (pathological overlap): widen the last span, never lose coverage
                spans[u, j, 0] = min(c0, spans[u, j, 0])
                spans[u, j, 1] = max(c1, spans[u, j, 1])
        r = last + 1
    return row0, row1


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _last_row_before(v, at_bottom, row1):
    """The last row q <= row1 with ``not v <= q`` (row1 once the chain is at the bottom vertex);
    ``v`` is bounded by row1 + 1 first, so its conversion to an integer cannot overflow."""
    if at_bottom:
        return row1
    return min(row1, int(np.ceil(min(v, row1 + 1.0))) - 1)


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _edge_slope(pu, pv, a, b):
    dv = pv[b] - pv[a]
    return (pu[b] - pu[a]) / dv if dv > 0.0 else 0.0


@njit(cache=True, fastmath=True, nogil=True)
def _particle_spans(cam, width, height, T, cones, ring, lx, ly, lz, pu, pv, count, spans):
    """Bucket the pixel spans of every part of one particle by row; returns the touched row range."""
    lo = height
    hi = -1
    quad = pu.shape[0] - 4  # four scratch slots at the end hold one convex piece at a time
    for part in range(cones.shape[0]):
        n_a, n_b, inner = _outline_local(cam, T[part], cones[part, 0], cones[part, 1], cones[part, 2],
                                         cones[part, 3], ring, lx, ly, lz)
        n = n_a + n_b + 2 * max(inner, 0)
        if not _project_outline(cam, T[part], lx, ly, lz, n, pu, pv):
            continue  # a part reaching behind the camera is dropped
        if inner == 0:  # one convex outline
            row0, row1 = _scan_convex(pu, pv, 0, n_a + n_b, width, height, count, spans)
            lo, hi = min(lo, row0), max(hi, row1)
            continue
        # Two nested end rings (inner < 0), or a bowed outline: its two end arcs, each closed by
        # its chord, then the strips between successive ruling samples, in order along the part.
        for first, last in ((0, n_a), (n_a, n_a + n_b)):
            row0, row1 = _scan_convex(pu, pv, first, last, width, height, count, spans)
            lo, hi = min(lo, row0), max(hi, row1)
        for i in range(max(inner, -1) + 1):
            _copy_point(pu, pv, _ruling_index(i, 1, n_a, n_b, inner), quad)
            _copy_point(pu, pv, _ruling_index(i + 1, 1, n_a, n_b, inner), quad + 1)
            _copy_point(pu, pv, _ruling_index(i + 1, -1, n_a, n_b, inner), quad + 2)
            _copy_point(pu, pv, _ruling_index(i, -1, n_a, n_b, inner), quad + 3)
            row0, row1 = _scan_convex(pu, pv, quad, quad + 4, width, height, count, spans)
            lo, hi = min(lo, row0), max(hi, row1)
    return lo, hi


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _ruling_index(i, side, n_a, n_b, inner):
    """Point index of sample i (0 = end A .. inner + 1 = end B) of the phi+ (side 1) or phi- ruling."""
    if side > 0:
        if i == 0:
            return n_a - 1
        return n_a if i == inner + 1 else n_a + n_b + i - 1
    if i == 0:
        return 0
    return n_a + n_b - 1 if i == inner + 1 else n_a + n_b + inner + i - 1


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _copy_point(pu, pv, source, target):
    pu[target] = pu[source]
    pv[target] = pv[source]


@njit(cache=True, fastmath=True, nogil=True)
def _sort_row(spans, r, n):
    for i in range(1, n):  # insertion sort by start: a row holds a few spans per part
        a = spans[r, i, 0]
        b = spans[r, i, 1]
        j = i - 1
        while j >= 0 and spans[r, j, 0] > a:
            spans[r, j + 1, 0] = spans[r, j, 0]
            spans[r, j + 1, 1] = spans[r, j, 1]
            j -= 1
        spans[r, j + 1, 0] = a
        spans[r, j + 1, 1] = b


@njit(cache=True, nogil=True)
def _scratch(ring, height, n_parts):
    # Two arcs of at most ring_points + 1 samples and two rulings (or two rings), 4 scratch slots.
    n_points = 2 * int(ring[0]) + 8 + 2 * MAX_RULING_POINTS + 4
    lx = np.empty(n_points)
    ly = np.empty(n_points)
    lz = np.empty(n_points)
    pu = np.empty(n_points)
    pv = np.empty(n_points)
    count = np.zeros(height, dtype=np.int32)
    # A part gives one span a row, two for nested rings or a bowed outline crossed twice; slack.
    spans = np.empty((height, 4 * n_parts, 2), dtype=np.int32)
    return lx, ly, lz, pu, pv, count, spans


@njit(cache=True, parallel=True, fastmath=True, nogil=True)
def _overlap_kernel(cams, sizes, transforms, cones, ring, prefixes, inter_out, area_out, n_chunks):
    """Counts of every (view, particle) pair: item ``v * P + p``, chunks of consecutive items."""
    n_particles = transforms.shape[0]
    n_items = n_particles * cams.shape[0]
    for chunk in prange(n_chunks):
        lx, ly, lz, pu, pv, count, spans = _scratch(ring, sizes[:, 1].max(), cones.shape[0])
        for item in range(chunk * n_items // n_chunks, (chunk + 1) * n_items // n_chunks):
            v = item // n_particles
            p = item - v * n_particles
            lo, hi = _particle_spans(cams[v], sizes[v, 0], sizes[v, 1], transforms[p], cones, ring,
                                     lx, ly, lz, pu, pv, count, spans)
            inter, area = _row_counts(prefixes[v], count, spans, lo, hi)
            inter_out[p, v] = inter
            area_out[p, v] = area


@njit(cache=True, fastmath=True, nogil=True)
def _row_counts(prefix, count, spans, lo, hi):
    """``(|D & D^|, |D^|)`` of the union of the bucketed spans in rows lo..hi; clears their counts."""
    inter = 0
    area = 0
    for r in range(lo, hi + 1):
        # Unsigned indices (all are >= 0) spare numba's negative-index wrap-around per access.
        u = np.uintp(r)
        n = count[u]
        if n == 0:
            continue
        count[u] = 0
        a = spans[u, 0, 0]
        b = spans[u, 0, 1]
        if n == 1:  # the common case: one span in the row
            area += b - a + 1
            inter += np.int64(prefix[u, np.uintp(b + 1)]) - np.int64(prefix[u, np.uintp(a)])
            continue
        if n == 2:  # the next most common (two legs, an arm beside the trunk): no sort
            a2 = spans[u, 1, 0]
            b2 = spans[u, 1, 1]
            if a2 < a:
                a, b, a2, b2 = a2, b2, a, b
            if a2 <= b + 1:  # overlapping or adjacent: one span
                b = max(b, b2)
            else:
                area += b2 - a2 + 1
                inter += np.int64(prefix[u, np.uintp(b2 + 1)]) - np.int64(prefix[u, np.uintp(a2)])
            area += b - a + 1
            inter += np.int64(prefix[u, np.uintp(b + 1)]) - np.int64(prefix[u, np.uintp(a)])
            continue
        _sort_row(spans, r, n)
        a = spans[r, 0, 0]
        b = spans[r, 0, 1]
        for i in range(1, n + 1):
            if i < n and spans[r, i, 0] <= b + 1:  # overlapping or adjacent: extend
                b = max(b, spans[r, i, 1])
                continue
            area += b - a + 1
            inter += np.int64(prefix[r, b + 1]) - np.int64(prefix[r, a])
            if i < n:
                a = spans[r, i, 0]
                b = spans[r, i, 1]
    return inter, area


@njit(cache=True, parallel=True, fastmath=True, nogil=True)
def _mask_kernel(cam, width, height, transforms, cones, ring, masks, n_chunks):
    n_particles = transforms.shape[0]
    for chunk in prange(n_chunks):
        lx, ly, lz, pu, pv, count, spans = _scratch(ring, height, cones.shape[0])
        for p in range(chunk * n_particles // n_chunks, (chunk + 1) * n_particles // n_chunks):
            lo, hi = _particle_spans(cam, width, height, transforms[p], cones, ring,
                                     lx, ly, lz, pu, pv, count, spans)
            for r in range(lo, hi + 1):
                for i in range(count[r]):
                    for c in range(spans[r, i, 0], spans[r, i, 1] + 1):
                        masks[p, r, c] = True
                count[r] = 0
