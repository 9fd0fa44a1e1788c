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

from .camera import Camera
from .render import DEFAULT_RING_POINTS, ObservedMask, overlap_counts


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
    observed: Sequence[ObservedMask],
    transforms: np.ndarray,
    cones: np.ndarray,
    ring_points: int = DEFAULT_RING_POINTS,
) -> np.ndarray:
    """``1 - IoU`` of every particle in every view.

    Parameters
    ----------
    cameras : sequence of C cameras
    observed : sequence of C observed masks, matching the cameras' sizes
    transforms : ndarray of shape (P, R, 4, 4)
        Part-to-world transforms of the rendered parts.
    cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)`` of each part.

    Returns
    -------
    ndarray of shape (P, C)
    """
    if len(cameras) != len(observed):
        raise ValueError(f"{len(cameras)} cameras but {len(observed)} observed masks")
    errors = np.empty((transforms.shape[0], len(cameras)))
    for v, (camera, mask) in enumerate(zip(cameras, observed)):
        inter, area = overlap_counts(camera, transforms, cones, mask, ring_points)
        errors[:, v] = 1.0 - iou_from_counts(inter, area, mask.area)
    return errors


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
