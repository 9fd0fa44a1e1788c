"""Hand-stick contact geometry: where a held stick's axis passes, and stick-body clearance.

The contact model of the CVPR paper (Section 4.2). A hand in contact holds the stick against its
palm: the palm centre (the body model's ``l_palm`` / ``r_palm`` sites, on the hand cone's
surface) touches the stick's surface, so the stick's *axis* passes one stick radius further
along the palm normal. That axis point is the hand's contact point ``T^glh t^lh`` of Eq. 6; on
the stick it is ``T^go [0, 0, z^o, 1]``, ``z^o`` being the contact coordinate lambda (left) or
rho (right) of Eq. 4, in mm along the stick's local z axis.

Interpenetration (the paper's second constraint) is measured as the *clearance* between the
stick cylinder and each body cone: the distance between their axis segments minus both radii
(the cone's radius taken at its closest axis point). Negative clearance is interpenetration.
This is exact for cylinders and a close bound for the slowly tapering body cones.

Pure array code; shapes: P particles (batch), R rendered body parts.
"""

from __future__ import annotations

import numpy as np

from .models.kinematic import KinematicModel, joint_positions

HANDS = ("l", "r")


def palm_geometry(model: KinematicModel, side: str) -> tuple[int, int, np.ndarray]:
    """Hand segment index, palm site row in :func:`joint_positions`, unit palm normal (hand frame).

    Parameters
    ----------
    side : {'l', 'r'}
    """
    if side not in HANDS:
        raise ValueError(f"Invalid side {side!r}: expected 'l' or 'r'.")
    site = model.site_names.index(f"{side}_palm")
    offset = model.site_positions[site] - np.array([0.0, 0.0, model.site_positions[site, 2]])
    norm = np.linalg.norm(offset)
    if norm == 0:
        raise ValueError(f"site {side}_palm of model {model.name!r} has no offset from the hand axis")
    return int(model.site_segments[site]), model.n_segments + site, offset / norm


def hand_contact_points(model: KinematicModel, transforms: np.ndarray, side: str, stick_radius: float):
    """Where each particle's hand would hold a stick's axis, and the hand's grip direction.

    Parameters
    ----------
    transforms : ndarray of shape (P, J, 4, 4)
        All segment transforms (forward kinematics).
    side : {'l', 'r'}
    stick_radius : float
        mm.

    Returns
    -------
    points : ndarray of shape (P, 3)
        The palm centre moved one stick radius along the palm normal (world mm).
    grip_axis : ndarray of shape (P, 3)
        The hand's local x axis in world coordinates (thumb direction at the zero pose), along
        which a held stick lies.
    """
    segment, row, normal = palm_geometry(model, side)
    rotation = transforms[:, segment, :3, :3]
    palm = joint_positions(model, transforms)[:, row]
    return palm + stick_radius * (rotation @ normal), rotation[:, :, 0].copy()


def stick_axis_points(stick_matrix: np.ndarray, coordinate: np.ndarray) -> np.ndarray:
    """World points ``T^go [0, 0, z, 1]`` on the stick axis.

    Parameters
    ----------
    stick_matrix : ndarray of shape (P, 4, 4)
    coordinate : ndarray of shape (P,)
        Position along the stick's local z, mm.

    Returns
    -------
    ndarray of shape (P, 3)
    """
    return stick_matrix[:, :3, 3] + stick_matrix[:, :3, 2] * np.asarray(coordinate, dtype=np.float64)[:, None]


def closest_axis_coordinate(stick_matrix: np.ndarray, points: np.ndarray, half_length: float) -> np.ndarray:
    """The stick-axis coordinate (mm, clipped to the stick) closest to each point, shape (P,)."""
    along = np.einsum("pi,pi->p", points - stick_matrix[:, :3, 3], stick_matrix[:, :3, 2])
    return np.clip(along, -half_length, half_length)


def segment_distances(p0, p1, q0, q1):
    """Closest distance between segments [p0, p1] and [q0, q1], with the closest parameters.

    All inputs broadcast to (..., 3). Returns ``(distance, s, t)`` of shape (...), with the
    closest points ``p0 + s (p1 - p0)`` and ``q0 + t (q1 - q0)``, s and t in [0, 1]. Parallel
    segments are handled (any closest pair is returned).
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    if np.any(a <= 0) or np.any(e <= 0):
        raise ValueError("segment_distances: segments must have non-zero length")
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    # Ericson, Real-Time Collision Detection, 5.1.9: the closest points of the infinite lines,
    # s clipped to [0, 1] (s = 0 for parallel lines), then t, then s again if t was clipped.
    denom = a * e - b * b
    parallel = denom <= 1e-12 * a * e
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / e
    s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.sqrt(np.einsum("...i,...i->...", gap, gap)), s, t


def stick_body_clearance(
    body_transforms: np.ndarray,
    body_cones: np.ndarray,
    stick_matrix: np.ndarray,
    stick_length: float,
    stick_radius: float,
) -> np.ndarray:
    """Clearance between the stick and each body cone, mm (negative = interpenetration).

    Parameters
    ----------
    body_transforms : ndarray of shape (P, R, 4, 4)
        Transforms of the rendered body parts.
    body_cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)`` per part.
    stick_matrix : ndarray of shape (P, 4, 4)
    stick_length, stick_radius : float

    Returns
    -------
    ndarray of shape (P, R)
    """
    z0, z1, r0, r1 = (body_cones[:, i] for i in range(4))
    axis = body_transforms[..., :3, 2]
    origin = body_transforms[..., :3, 3]
    q0 = origin + axis * z0[:, None]
    q1 = origin + axis * z1[:, None]
    half = stick_matrix[:, None, :3, 2] * (stick_length / 2.0)
    centre = stick_matrix[:, None, :3, 3]
    distance, _, t = segment_distances(centre - half, centre + half, q0, q1)
    return distance - stick_radius - (r0 + (r1 - r0) * t)
