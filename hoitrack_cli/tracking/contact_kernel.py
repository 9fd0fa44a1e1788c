"""The contact proposals' constraint tests (Eq. 4 capture, Eq. 6, interpenetration) in compiled code.

:class:`hoitrack_cli.tracking.contact.ConstrainedProposal` tests every draw of its rejection
sampler (some 40 calls a frame, ~100 particles each). In NumPy that test was a dozen batched
calls (the hands' contact points, the Eq. 4 capture, the Eq. 6 errors, the stick-body
clearance of every rendered part through :func:`~hoitrack_cli.tracking.contact.segment_distances`)
on arrays of a few hundred numbers, so Python and allocation, not arithmetic, set its cost.
:func:`constraint_tests` does the same per particle in one compiled loop.

Semantics: exactly those of the NumPy functions it replaces in the proposal, which stay the
reference (``tests/test_contact_kernel.py`` compares them on random and edge cases):

- the hand's contact point: :func:`~hoitrack_cli.tracking.contact.hand_contact_points` (the palm
  site moved one stick radius along the palm normal);
- capture (layer 0 only): :func:`~hoitrack_cli.tracking.contact.hand_stick_distances` and Eq. 4's
  ``if NaN`` branch, ``distance < T_E`` (strict) captures at the closest axis coordinate, clipped
  to ``[-L/2, L/2]``; a hand held in the previous frame keeps its transition ``held``;
- Eq. 6: the distance of each hand in contact from ``T^go [0, 0, z^o, 1]``; excess ``E - T_E``
  must be ``< 0``; a free hand (or a NaN error) counts as ``-inf``;
- clearance: :func:`~hoitrack_cli.tracking.contact.stick_body_clearance` of every rendered part
  (Ericson's closest points of the two axis segments, with the parallel case and the clipping of
  :func:`~hoitrack_cli.tracking.contact.segment_distances`), the hands in contact excluded; the
  deficit ``-tolerance - min clearance`` must be ``<= 0``; a NaN clearance propagates (as
  ``np.min`` does) and fails the test;
- the violation score: ``sum max(excess, 0) + max(deficit, 0)``.

The arithmetic follows the NumPy forms operation by operation: the same operations in the same
order, no fused multiply-add (fastmath is off), and each three-term dot product summed as NumPy
sums it (einsum on contiguous operands: ``(x + z) + y``, its two-lane SIMD order; einsum on a
strided operand and ``np.linalg.norm``: ``(x + y) + z``). So the results agree bit for bit with
this NumPy (the tests and the whole-run comparisons found no difference). Another NumPy build
may order its sums differently, and the palm normal's matrix product goes through BLAS, which
may fuse; that product is exact for an axis-aligned normal such as body40's. Hence the tests'
1e-9 mm. The helpers are inlined: called out of line, each array view passed costs a reference
count, which doubled the kernel's time.

Shapes: P particles, J segments, R rendered parts.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..models.kinematic import KinematicModel, _forward_kinematics_kernel, chain_mask, kernel_arrays


def constraint_tests(
    transforms: np.ndarray,
    stick_matrix: np.ndarray,
    previous: np.ndarray,
    held: np.ndarray,
    capture: bool,
    threshold_mm: float,
    half_length: float,
    stick_radius: float,
    tolerance_mm: float,
    palms: tuple[np.ndarray, np.ndarray, np.ndarray],
    parts: np.ndarray,
    cones: np.ndarray,
    hand_columns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contact states of the draws, their constraint tests and violation scores.

    Parameters
    ----------
    transforms : ndarray of shape (P, J, 4, 4)
        All segment transforms of the draws (forward kinematics).
    stick_matrix : ndarray of shape (4, 4)
        The frame's ``T^go``.
    previous : ndarray of shape (P, 2)
        lambda, rho of the previous frame (NaN = free): where NaN, layer 0 tests capture.
    held : ndarray of shape (P, 2)
        The held hands' transition (let go or slid) at layer 0; the carried states otherwise.
    capture : bool
        Layer 0: apply Eq. 4's capture to the hands free in ``previous``; else the states are ``held``.
    threshold_mm, half_length, stick_radius, tolerance_mm : float
        ``T_E``, ``L/2``, the stick's radius and the interpenetration tolerance, mm.
    palms : (ndarray of shape (2,), ndarray of shape (2, 3), ndarray of shape (2, 3))
        Per hand (left, right): the palm site's segment, its position in that segment's frame and
        the unit palm normal (:func:`hoitrack_cli.tracking.contact.palm_geometry`).
    parts : ndarray of shape (R,)
        Segment indices of the rendered parts.
    cones : ndarray of shape (R, 4)
        ``(z0, z1, r0, r1)`` per part.
    hand_columns : ndarray of shape (2,)
        Positions of the left and right hand in ``parts``.

    Returns
    -------
    contact : ndarray of shape (P, 2)
    ok_contact, ok_clear : ndarray of bool, shape (P,)
    score : ndarray of shape (P,)
        mm.
    """
    n = transforms.shape[0]
    contact = np.empty((n, 2))
    ok_contact = np.empty(n, dtype=np.bool_)
    ok_clear = np.empty(n, dtype=np.bool_)
    score = np.empty(n)
    segments, sites, normals = palms
    _constraint_tests_kernel(
        np.ascontiguousarray(transforms, dtype=np.float64), np.ascontiguousarray(stick_matrix, dtype=np.float64),
        np.ascontiguousarray(previous, dtype=np.float64), np.ascontiguousarray(held, dtype=np.float64), bool(capture),
        float(threshold_mm), float(half_length), float(stick_radius), float(tolerance_mm),
        np.ascontiguousarray(segments, dtype=np.int64), np.ascontiguousarray(sites, dtype=np.float64),
        np.ascontiguousarray(normals, dtype=np.float64), np.ascontiguousarray(parts, dtype=np.int64),
        np.ascontiguousarray(cones, dtype=np.float64), np.ascontiguousarray(hand_columns, dtype=np.int64),
        contact, ok_contact, ok_clear, score,
    )
    return contact, ok_contact, ok_clear, score


@njit(cache=True, nogil=True, inline="always")
def _clip(x, low, high):
    """``np.clip`` of a scalar (NaN stays NaN)."""
    if x < low:
        return low
    if x > high:
        return high
    return x


@njit(cache=True, nogil=True, inline="always")
def _positive_part(x):
    """``np.maximum(x, 0.0)`` of a scalar (NaN stays NaN)."""
    if x > 0.0 or np.isnan(x):
        return x
    return 0.0


@njit(cache=True, nogil=True, inline="always")
def _hand_point(frame, site, normal, stick_radius, point):
    """Fill ``point`` (3,) with the hand's contact point: the palm site in world coordinates
    (``_site_point``'s einsum, then the translation) plus ``stick_radius`` times the rotated
    palm normal."""
    for i in range(3):
        palm = (frame[i, 0] * site[0] + frame[i, 2] * site[2] + frame[i, 1] * site[1]) + frame[i, 3]
        grip = frame[i, 0] * normal[0] + frame[i, 1] * normal[1] + frame[i, 2] * normal[2]
        point[i] = palm + stick_radius * grip


@njit(cache=True, nogil=True, inline="always")
def _distance_to_axis_point(point, stick, coordinate):
    """``|point - T^go [0, 0, coordinate, 1]|``, mm."""
    g0 = point[0] - (stick[0, 3] + stick[0, 2] * coordinate)
    g1 = point[1] - (stick[1, 3] + stick[1, 2] * coordinate)
    g2 = point[2] - (stick[2, 3] + stick[2, 2] * coordinate)
    return np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)


@njit(cache=True, nogil=True, inline="always")
def _closest_coordinate(point, stick, half_length):
    """The stick-axis coordinate closest to ``point``, clipped to ``[-L/2, L/2]``."""
    along = ((point[0] - stick[0, 3]) * stick[0, 2] + (point[1] - stick[1, 3]) * stick[1, 2]
             + (point[2] - stick[2, 3]) * stick[2, 2])
    return _clip(along, -half_length, half_length)


@njit(cache=True, nogil=True, inline="always")
def _part_clearance(frame, cone, p0, p1, stick_radius):
    """Clearance between the stick's axis segment [p0, p1] (3,) and one cone in ``frame`` (4, 4):
    ``segment_distances`` (Ericson 5.1.9) minus the stick's radius and the cone's radius at the
    closest axis point, mm."""
    z0, z1, r0, r1 = cone[0], cone[1], cone[2], cone[3]
    q0x = frame[0, 3] + frame[0, 2] * z0
    q0y = frame[1, 3] + frame[1, 2] * z0
    q0z = frame[2, 3] + frame[2, 2] * z0
    q1x = frame[0, 3] + frame[0, 2] * z1
    q1y = frame[1, 3] + frame[1, 2] * z1
    q1z = frame[2, 3] + frame[2, 2] * z1
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1x - q0x, q1y - q0y, q1z - q0z
    rx, ry, rz = p0[0] - q0x, p0[1] - q0y, p0[2] - q0z
    a = d1x * d1x + d1z * d1z + d1y * d1y  # einsum's order: (x + z) + y
    e = d2x * d2x + d2z * d2z + d2y * d2y
    if a <= 0.0 or e <= 0.0:
        raise ValueError("segment_distances: segments must have non-zero length")
    b = d1x * d2x + d1z * d2z + d1y * d2y
    c = d1x * rx + d1z * rz + d1y * ry
    f = d2x * rx + d2z * rz + d2y * ry
    denom = a * e - b * b
    if denom <= 1e-12 * a * e:  # parallel: any closest pair, s = 0
        s = 0.0
    else:
        s = _clip((b * f - c * e) / denom, 0.0, 1.0)
    t = (b * s + f) / e
    if t < 0.0:
        s = _clip(-c / a, 0.0, 1.0)
    elif t > 1.0:
        s = _clip((b - c) / a, 0.0, 1.0)
    t = _clip(t, 0.0, 1.0)
    gx = (p0[0] + s * d1x) - (q0x + t * d2x)
    gy = (p0[1] + s * d1y) - (q0y + t * d2y)
    gz = (p0[2] + s * d1z) - (q0z + t * d2z)
    distance = np.sqrt(gx * gx + gz * gz + gy * gy)
    return distance - stick_radius - (r0 + (r1 - r0) * t)


@njit(cache=True, nogil=True)
def _constraint_tests_kernel(transforms, stick, previous, held, capture, threshold, half_length, stick_radius,
                             tolerance, palm_segments, palm_sites, palm_normals, parts, cones, hand_columns,
                             contact, ok_contact, ok_clear, score):
    """Fill ``contact`` (P, 2), ``ok_contact``, ``ok_clear`` and ``score`` (P,) (see :func:`constraint_tests`)."""
    p0 = np.empty(3)
    p1 = np.empty(3)
    for i in range(3):
        half = stick[i, 2] * half_length
        p0[i] = stick[i, 3] - half
        p1[i] = stick[i, 3] + half
    point = np.empty(3)
    excess = np.empty(2)
    for p in range(transforms.shape[0]):
        for k in range(2):
            _hand_point(transforms[p, palm_segments[k]], palm_sites[k], palm_normals[k], stick_radius, point)
            state = held[p, k]
            if capture and np.isnan(previous[p, k]):
                coordinate = _closest_coordinate(point, stick, half_length)
                if _distance_to_axis_point(point, stick, coordinate) < threshold:
                    state = coordinate
                else:
                    state = np.nan
            contact[p, k] = state
            excess[k] = -np.inf
            if not np.isnan(state):
                error = _distance_to_axis_point(point, stick, state)
                if not np.isnan(error):
                    excess[k] = error - threshold
        ok_contact[p] = excess[0] < 0.0 and excess[1] < 0.0
        lowest = np.inf
        for r in range(parts.shape[0]):
            if (r == hand_columns[0] and not np.isnan(contact[p, 0])) or (
                    r == hand_columns[1] and not np.isnan(contact[p, 1])):
                continue  # a hand in contact touches the stick by definition
            clearance = _part_clearance(transforms[p, parts[r]], cones[r], p0, p1, stick_radius)
            if clearance < lowest or np.isnan(clearance):
                lowest = clearance
                if np.isnan(clearance):
                    break  # np.min propagates NaN
        deficit = -tolerance - lowest
        ok_clear[p] = deficit <= 0.0
        score[p] = (_positive_part(excess[0]) + _positive_part(excess[1])) + _positive_part(deficit)


# --------------------------------------------------------------------------------------------
# Eq. 5's K: the damped Gauss-Newton projection of the held arms (contact.project_onto_contacts)


def chain_arrays(model: KinematicModel, segments) -> tuple:
    """The forward-kinematics kernel's model arrays and the ``needed`` mask (J,) of ``segments``
    and their ancestors, as :func:`hoitrack_cli.models.kinematic.chain_kinematics` passes them."""
    return (*kernel_arrays(model), chain_mask(model, segments))


def reach_normal_equations(
    poses: np.ndarray,
    dofs: np.ndarray,
    held: np.ndarray,
    targets: np.ndarray,
    stick_radius: float,
    scale: np.ndarray,
    eps: float,
    damping: float,
    palms: tuple[np.ndarray, np.ndarray, np.ndarray],
    kinematics: tuple,
) -> tuple[np.ndarray, np.ndarray]:
    """One damped Gauss-Newton step's normal equations for the held hands to reach ``targets``.

    Per pose, as ``contact._reach`` built them in NumPy: the pose and one probe per DOF
    (``+ eps * scale``), the hands' chain kinematics of each (the forward-kinematics kernel of
    :func:`hoitrack_cli.models.kinematic.chain_kinematics`, on a small scratch array instead of a
    (N (k + 1), J, 4, 4) table), both contact points (a free hand's weighted by 0), the residual
    ``r`` (6,) and the forward-difference Jacobian ``J`` (6, k) in whitened units; returns
    ``J^T J + damping I`` and ``-J^T r``, their six-term sums in einsum's order (two lanes,
    even and odd terms, then their sum), so that they are bit-identical to the NumPy form.

    Parameters
    ----------
    poses : ndarray of shape (N, D)
    dofs : ndarray of int, shape (k,)
    held : ndarray of bool, shape (N, 2)
    targets : ndarray of shape (N, 2, 3)
        World points the held hands' contact points should reach, mm.
    stick_radius : float
    scale : ndarray of shape (k,)
        The DOFs' motion std (the whitening).
    eps : float
        The probes' step, in units of ``scale``.
    damping : float
    palms : tuple
        As for :func:`constraint_tests`.
    kinematics : tuple
        :func:`chain_arrays` of the hand segments.

    Returns
    -------
    normal : ndarray of shape (N, k, k)
    rhs : ndarray of shape (N, k)
    """
    n, k = poses.shape[0], dofs.shape[0]
    normal = np.empty((n, k, k))
    rhs = np.empty((n, k))
    segments, sites, normals = palms
    _normal_equations_kernel(
        np.ascontiguousarray(poses, dtype=np.float64), np.ascontiguousarray(dofs, dtype=np.int64),
        np.ascontiguousarray(held, dtype=np.bool_), np.ascontiguousarray(targets, dtype=np.float64),
        float(stick_radius), np.ascontiguousarray(scale, dtype=np.float64), float(eps), float(damping),
        np.ascontiguousarray(segments, dtype=np.int64), np.ascontiguousarray(sites, dtype=np.float64),
        np.ascontiguousarray(normals, dtype=np.float64), *kinematics, normal, rhs,
    )
    return normal, rhs


@njit(cache=True, nogil=True, inline="always")
def _six_term_sum(x, i0, y, j0):
    """``sum_i x[i, i0] * y[i, j0]`` over i < 6 in einsum's order: (t0 + t2 + t4) + (t1 + t3 + t5)."""
    even = 0.0
    odd = 0.0
    for i in range(0, 6, 2):
        even += x[i, i0] * y[i, j0]
        odd += x[i + 1, i0] * y[i + 1, j0]
    return even + odd


@njit(cache=True, nogil=True)
def _normal_equations_kernel(poses, dofs, held, targets, stick_radius, scale, eps, damping, palm_segments, palm_sites,
                             palm_normals, parents, rest, offsets, dof_segments, dof_axes, dof_signs,
                             root_translation, root_rotation, root_axes, needed, normal, rhs):
    """Fill ``normal`` (N, k, k) and ``rhs`` (N, k) (see :func:`reach_normal_equations`)."""
    k = dofs.shape[0]
    probes = np.empty((k + 1, poses.shape[1]))
    frames = np.zeros((k + 1, parents.shape[0], 4, 4))  # rows 3 stay (0, 0, 0, 1): the kernel writes the rest
    points = np.empty((k + 1, 2, 3))
    point = np.empty(3)
    residual = np.empty((6, 1))
    jacobian = np.empty((6, k))
    for p in range(poses.shape[0]):
        for m in range(k + 1):
            probes[m] = poses[p]
        for j in range(k):
            probes[j + 1, dofs[j]] += eps * scale[j]
        _forward_kinematics_kernel(probes, parents, rest, offsets, dof_segments, dof_axes, dof_signs,
                                   root_translation, root_rotation, root_axes, needed, frames)
        for h in range(2):
            weight = 1.0 if held[p, h] else 0.0  # a free hand's residual does not count
            for m in range(k + 1):
                _hand_point(frames[m, palm_segments[h]], palm_sites[h], palm_normals[h], stick_radius, point)
                for i in range(3):
                    points[m, h, i] = point[i] * weight
            for i in range(3):
                residual[3 * h + i, 0] = points[0, h, i] - targets[p, h, i] * weight
                for j in range(k):
                    jacobian[3 * h + i, j] = (points[j + 1, h, i] - points[0, h, i]) / eps
        for a in range(k):
            for b in range(k):
                normal[p, a, b] = _six_term_sum(jacobian, a, jacobian, b) + (damping if a == b else 0.0)
            rhs[p, a] = -_six_term_sum(jacobian, a, residual, 0)
