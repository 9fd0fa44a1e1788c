"""A dense per-pixel reference rasteriser of truncated cones: the oracle for ``hoitrack_cli.render``.

It shares nothing with the fast renderer but the camera conventions (``hoitrack_cli.camera``):
every pixel centre ``(u, v)`` (pixel (0, 0) is the centre of the top-left pixel) is undistorted
with OpenCV (``cv2.undistortPointsIter``, in OpenCV 5
``cv2.undistortPoints`` with termination criteria) to normalised coordinates ``(x, y)``, giving the viewing
ray ``C + s d`` with ``C = -R^T t`` the camera centre and ``d = R^T [x, y, 1]`` (so ``s`` is the
depth ``Z`` of the point in the camera frame, and ``s > 0`` is in front of the camera). The ray is
intersected analytically with each truncated-cone *solid*; a pixel is covered when its ray hits
any of them.

Where the fast path projects an outline polygon and scan-converts it, the oracle casts one ray per
pixel; where the fast path drops a part that reaches behind the camera, the oracle renders the
part of it that lies in front.

Undistortion is iterative and only well posed where the distortion polynomial is monotonic over
the image: keep test distortions moderate (``|k1| <= 0.15``, ``|k2| <= 0.05``, ``|p| <= 0.005``,
``|k3| <= 0.02`` for a field of view of ~50 degrees). :func:`pixel_rays` re-distorts every ray and
raises when a pixel did not round-trip, so a distortion that is too strong fails loudly instead of
producing a wrong oracle.
"""

from __future__ import annotations

import cv2
import numpy as np

from hoitrack_cli.camera import Camera, distort_normalized

UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
# A pixel whose undistorted ray re-projects farther than this from its centre is an oracle failure.
MAX_ROUND_TRIP_PX = 1e-6
# |A| below this (A is dimensionless: a difference of squared direction components, |d| ~ 1)
# makes the lateral condition linear in s.
_LINEAR_EPS = 1e-12
_PARALLEL_EPS = 1e-12


def pixel_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The viewing ray of every pixel centre, row-major.

    Returns
    -------
    origin : ndarray of shape (3,)
        Camera centre, world mm.
    directions : ndarray of shape (H * W, 3)
        ``R^T [x, y, 1]``: unit camera-frame depth per unit of the ray parameter.

    Raises
    ------
    AssertionError
        When a pixel does not round-trip through the camera's distortion model (see the module).
    """
    if camera.K[0, 1] != 0:
        raise ValueError("the oracle supports zero skew only (as cv2.undistortPoints)")
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    pixels = np.stack([u.ravel(), v.ravel()], axis=-1)
    normalised = _undistort(pixels, camera.K, camera.dist)
    x, y = normalised[:, 0], normalised[:, 1]
    xd, yd = distort_normalized(x, y, camera.dist)
    back = np.stack([camera.K[0, 0] * xd + camera.K[0, 2], camera.K[1, 1] * yd + camera.K[1, 2]], axis=-1)
    worst = np.abs(back - pixels).max()
    assert worst <= MAX_ROUND_TRIP_PX, f"undistortion did not converge ({worst:.3g} px): distortion too strong"
    directions = np.stack([x, y, np.ones_like(x)], axis=-1) @ camera.R  # rows: R^T [x, y, 1]
    return camera.center, directions


def _undistort(pixels: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Normalised coordinates of distorted pixels (N, 2), iterated to convergence by OpenCV.

    OpenCV 4 spells the iterating variant ``undistortPointsIter``; OpenCV 5 folded it into
    ``undistortPoints(..., criteria=...)``.
    """
    src = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if hasattr(cv2, "undistortPointsIter"):
        out = cv2.undistortPointsIter(src, K, dist, None, None, UNDISTORT_CRITERIA)
    else:
        out = cv2.undistortPoints(src, K, dist, R=None, P=None, criteria=UNDISTORT_CRITERIA)
    return out.reshape(-1, 2)


def ray_hits_cone(origin: np.ndarray, directions: np.ndarray, cone) -> np.ndarray:
    """Whether rays ``origin + s d`` (``s > 0``) meet a truncated-cone solid, in the cone's frame.

    The solid is ``z0 <= z <= z1`` and ``x^2 + y^2 <= r(z)^2`` with ``r`` linear from ``r0`` at
    ``z0`` to ``r1`` at ``z1``.

    Parameters
    ----------
    origin : ndarray of shape (3,)
        Ray origin in the cone frame.
    directions : ndarray of shape (N, 3)
        Ray directions in the cone frame.
    cone : sequence of 4 floats
        ``(z0, z1, r0, r1)``, ``z0 < z1``, radii non-negative.

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    z0, z1, r0, r1 = (float(c) for c in cone)
    ox, oy, oz = (float(c) for c in origin)
    ex, ey, ez = directions[:, 0], directions[:, 1], directions[:, 2]
    n = len(directions)

    # 1. The z slab, intersected with s > 0: one interval [lo, hi] per ray (lo > hi = empty).
    parallel = np.abs(ez) < _PARALLEL_EPS
    safe_ez = np.where(parallel, 1.0, ez)
    sa, sb = (z0 - oz) / safe_ez, (z1 - oz) / safe_ez
    inside_slab = z0 <= oz <= z1
    lo = np.where(parallel, -np.inf if inside_slab else np.inf, np.minimum(sa, sb))
    hi = np.where(parallel, np.inf if inside_slab else -np.inf, np.maximum(sa, sb))
    lo = np.maximum(lo, 0.0)

    # 2. The lateral condition. Along the ray r(z) = a + b s; inside the slab r >= 0, so
    # x^2 + y^2 <= r^2 is equivalent to x^2 + y^2 <= r(z)^2 without a sign ambiguity:
    # A s^2 + B s + C <= 0. Its solution set is at most two intervals [l1, h1] u [l2, h2].
    k = (r1 - r0) / (z1 - z0)
    a = r0 + k * (oz - z0)
    b = k * ez
    A = ex * ex + ey * ey - b * b
    B = 2.0 * (ox * ex + oy * ey - a * b)
    C = ox * ox + oy * oy - a * a
    l1 = np.full(n, np.inf)  # both intervals empty unless set below
    h1 = np.full(n, -np.inf)
    l2 = np.full(n, np.inf)
    h2 = np.full(n, -np.inf)

    linear = np.abs(A) < _LINEAR_EPS
    disc = B * B - 4.0 * A * C
    real = ~linear & (disc >= 0.0)
    # Numerically stable roots: q = -(B + sign(B) sqrt(disc)) / 2, roots q / A and C / q.
    sq = np.sqrt(np.where(real, disc, 0.0))
    q = -0.5 * (B + np.where(B >= 0.0, sq, -sq))
    safe_q = np.where(q == 0.0, 1.0, q)
    safe_A = np.where(linear, 1.0, A)
    root_a = q / safe_A
    root_b = np.where(q == 0.0, 0.0, C / safe_q)  # q = 0 only when B = 0 and disc = 0: double root 0
    s1, s2 = np.minimum(root_a, root_b), np.maximum(root_a, root_b)

    # A > 0 (convex): q <= 0 between the roots; no real root = never.
    convex = real & (A > 0.0)
    l1 = np.where(convex, s1, l1)
    h1 = np.where(convex, s2, h1)
    # A < 0 (concave): q <= 0 outside the roots; no real root = everywhere.
    concave = ~linear & (A < 0.0)
    everywhere = concave & ~real
    l1 = np.where(concave & real, -np.inf, np.where(everywhere, -np.inf, l1))
    h1 = np.where(concave & real, s1, np.where(everywhere, np.inf, h1))
    l2 = np.where(concave & real, s2, l2)
    h2 = np.where(concave & real, np.inf, h2)
    # A ~ 0: B s + C <= 0, a half line (or everything / nothing when B ~ 0 too).
    flat = linear & (np.abs(B) < _LINEAR_EPS)
    rising = linear & ~flat & (B > 0.0)
    falling = linear & ~flat & (B < 0.0)
    safe_B = np.where(linear & ~flat, B, 1.0)
    s_lin = -C / safe_B
    l1 = np.where(rising, -np.inf, np.where(falling, s_lin, np.where(flat & (C <= 0.0), -np.inf, l1)))
    h1 = np.where(rising, s_lin, np.where(falling, np.inf, np.where(flat & (C <= 0.0), np.inf, h1)))

    hit1 = np.maximum(l1, lo) <= np.minimum(h1, hi)
    hit2 = np.maximum(l2, lo) <= np.minimum(h2, hi)
    return hit1 | hit2


def dense_masks(camera: Camera, transforms: np.ndarray, cones: np.ndarray) -> np.ndarray:
    """Silhouette masks of truncated cones by casting one ray through every pixel centre.

    Parameters
    ----------
    camera : Camera
    transforms : ndarray of shape (P, R, 4, 4)
        Part-to-world transforms.
    cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)`` of each part (mm, local z).

    Returns
    -------
    ndarray of bool, shape (P, H, W)
    """
    transforms = np.asarray(transforms, dtype=np.float64)
    cones = np.asarray(cones, dtype=np.float64)
    if transforms.ndim != 4 or transforms.shape[2:] != (4, 4) or cones.shape != (transforms.shape[1], 4):
        raise ValueError(f"transforms {transforms.shape} and cones {cones.shape} must be (P, R, 4, 4) and (R, 4)")
    centre, directions = pixel_rays(camera)
    masks = np.zeros((transforms.shape[0], camera.height * camera.width), dtype=bool)
    for p in range(transforms.shape[0]):
        for part in range(cones.shape[0]):
            rot, trans = transforms[p, part, :3, :3], transforms[p, part, :3, 3]
            # World to part frame: x_local = R_part^T (x - t_part); rows of ``directions @ rot`` are
            # R_part^T d.
            hit = ray_hits_cone(rot.T @ (centre - trans), directions @ rot, cones[part])
            masks[p] |= hit
    return masks.reshape(transforms.shape[0], camera.height, camera.width)
