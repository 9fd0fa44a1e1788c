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

Contact states, Eq. 6 errors and the constrained temporal update (Eq. 4-6)
----------------------------------------------------------------------------

The human state of the tracker is ``(P, D + 2)``: the D body parameters (40 for body40), then
lambda (left hand) and rho (right hand), mm along the stick's local z, NaN = no contact.

Choices where the paper is vague (Section 4.2)
----------------------------------------------
- **Hand-object distance** (the capture test of Eq. 4): the distance from the hand's contact
  point (:func:`hand_contact_points`: the palm centre moved one stick radius along the palm
  normal, where the stick's axis passes when the hand holds it) to the stick's axis *segment*
  ``z in [-L/2, L/2]``. It is zero exactly when the hand holds the stick, so it is the Eq. 6
  error of the best contact coordinate, and ``z^o`` is that coordinate: the axis point closest
  to the hand's contact point, clipped to the stick (:func:`hand_stick_distances`). Capture
  needs ``distance < T_E`` (strict, as Eq. 4 writes it).
- **Sliding** stays on the stick: ``lambda + nu`` is clipped to ``[-L/2, L/2]``: a hand that
  slides to an end stops there (it cannot hold the stick beyond its end). Clipping, not
  reflection: sliding off an end is a real event to stop at, and ``sigma`` (10 mm) is small
  next to L, so the point mass at the ends is rarely populated.
- **Timing.** Eq. 4 is part of the temporal update: it applies once per frame, at annealing
  layer 0 (the APF's ``propose`` hook receives the layer index). At layers >= 1 the contact
  columns are carried unchanged (resampling moves them with their particles); only the body
  is diffused, with the layer's shrunk std, and rejected against the same constraints.
- **What the rejection sampler redraws.** At layer 0 the *held* hands' transition (let go with
  probability p_letgo, else slide) is drawn once per particle per frame; each redraw of a
  rejected particle draws new body parameters (Eq. 2) and re-tests capture (a free hand) on the
  new pose. Redrawing the let-go coin with every try would let the sampler escape a hard
  constraint by letting go, raising the effective let-go rate to ``p / (p + (1 - p) a)`` at an
  acceptance rate a (3 % instead of 1 % at a = 0.3); drawing it once keeps it p_letgo exactly.
  A captured hand has ``E = distance < T_E`` by construction, so capture never causes a
  rejection; the same T_E serves both tests, as in the paper.
- **Interpenetration**: the stick-body clearance (:func:`stick_body_clearance`) of every
  rendered part except the hands in contact (which touch the stick by definition) must be
  ``>= -tolerance_mm``. The default tolerance, :data:`PENETRATION_TOLERANCE_MM` = 15 mm, is
  the model's uncertainty about the subject's girth: the tracker's body has the default radii
  (a capture gives a stature scale), a real subject's differ by up to ~12 % (4-17 mm on the
  limbs and torso), and flesh is not a rigid cone. At the ground truth of the sample captures
  the scale-only model reads down to -11 mm (a forearm next to the gripping hand in
  ``stick_trick``), which a zero tolerance would reject. A stick through a part reads about
  ``-(r_stick + r_part)`` at its axis: -45 to -55 mm for a forearm, -140 mm and more for the
  torso, far beyond the tolerance.
- **Depth flips** (not in the paper; :mod:`hoitrack_cli.tracking.depth_flip`). From one view an arm
  reaching towards the camera and the same arm swung away cast the same silhouette, and a
  tracker on the wrong branch never brings the hand within ``T_E`` of the stick, so the capture
  of Eq. 4 cannot fire (``grasp``: the left arm, tracked swung backwards, 400-800 mm from the
  truth). At layer 0, before the projection and the noise, every hand that was free in the
  previous frame is mirrored in depth (:mod:`hoitrack_cli.tracking.depth_flip`, seen from the view's
  camera centre); where the mirrored hand would be within ``flip_within_mm`` of the stick
  (default :data:`FLIP_WITHIN_MM` = 150 mm, 1.5 T_E; Eq. 4's hand-object distance of the
  fitted flip), the arm is flipped with probability ``flip_probability`` (default
  :data:`FLIP_PROBABILITY` = 0.5, so both branches stay in the set). Eq. 4's capture test then
  applies to the flipped pose as to any other. Only arms whose mirrored hand centre lands near
  the stick are fitted at all, so a run whose free hands are far from it pays nothing. The
  object is the reason for the jump (a mirrored hand that would hold it), so the baseline,
  which knows no object, has none; a hand whose mirror is nowhere near the stick
  (``walk_stick``'s free left hand) is never flipped, and no random number is drawn unless
  some hand qualifies, so such runs draw exactly the stream they drew without flips. Over
  grasp seeds 0-23 the flips raised the median left-hand contact accuracy from 0.24 to 0.87
  and cut the median joint error from 141 to 97 mm; on stick_trick seeds 0-11 the medians did
  not move (README, "How well it tracks").
- **The bound**: the paper redraws "until" the constraint holds; here at most ``max_tries``
  draws per particle and call (default :data:`DEFAULT_MAX_TRIES` = 50). A particle still failing
  keeps the **least-violating** of its draws (violation = ``sum over held hands of
  max(0, E - T_E)`` plus ``max(0, -tolerance - min clearance)``, mm): it is still a draw of the
  temporal model, never a silently frozen copy of its input, and the closest to the
  constraint manifold of those drawn. It is **flagged**: counted in the call's
  :class:`LayerRejections` (``at_bound``, summed per frame by :class:`RejectionStats`) and
  listed in :attr:`LayerRejections.failed`, so the tracker can write the frame's rejection count
  and a status for a frame where the bound was hit and, if it chooses, give those particles zero
  weight.

Pure array code; shapes: P particles (batch), R rendered body parts. The proposal's constraint
tests and the projection's normal equations run compiled (:mod:`hoitrack_cli.tracking.contact_kernel`),
with the same arithmetic as the NumPy forms they replaced (bit for bit with this NumPy); the NumPy
functions here (:func:`hand_stick_distances`, :func:`contact_errors`, :func:`stick_body_clearance`)
stay their reference in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..models.kinematic import KinematicModel, forward_kinematics
from .apf import diffuse
from .contact_kernel import chain_arrays, constraint_tests, reach_normal_equations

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


def palm_arrays(model: KinematicModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both palms' geometry as arrays for the compiled tests (:mod:`.contact_kernel`).

    Returns
    -------
    segments : ndarray of int, shape (2,)
        Left, right hand segment (the palm site's segment).
    sites : ndarray of shape (2, 3)
        The palm sites in their segments' frames, mm.
    normals : ndarray of shape (2, 3)
        The unit palm normals (hand frame), :func:`palm_geometry`'s.
    """
    geometry = [palm_geometry(model, side) for side in HANDS]
    segments = np.array([segment for segment, _, _ in geometry], dtype=np.int64)
    sites = np.array([model.site_positions[row - model.n_segments] for _, row, _ in geometry], dtype=np.float64)
    normals = np.array([normal for _, _, normal in geometry], dtype=np.float64)
    return segments, sites, normals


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
    palm = _site_point(model, transforms, row - model.n_segments)
    return palm + stick_radius * (rotation @ normal), rotation[:, :, 0].copy()


def _site_point(model: KinematicModel, transforms: np.ndarray, site: int) -> np.ndarray:
    """World position (P, 3) of one site: :func:`joint_positions`' row for it, with the same
    arithmetic (bit-identical) but without the other joints and sites (the contact tests ask for
    one palm of some 2000 poses ~50 times a frame)."""
    segment = transforms[:, model.site_segments[[site]]]  # (P, 1, 4, 4)
    point = np.einsum("psij,sj->psi", segment[..., :3, :3], model.site_positions[[site]]) + segment[..., :3, 3]
    return point[:, 0]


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


# --------------------------------------------------------------------------------------------
# Contact states (Eq. 4), kinematic errors (Eq. 6) and the constrained temporal update (Eq. 5)

PENETRATION_TOLERANCE_MM = 15.0
"""Default stick-body clearance allowed below zero before a particle is rejected, mm."""

DEFAULT_MAX_TRIES = 50
"""Default bound on the draws per particle in one call of :class:`ConstrainedProposal`."""

FLIP_PROBABILITY = 0.5
"""Default chance of a depth flip for a free arm whose mirror image lands at the stick (the
tracker's default; :func:`constrained_proposal` alone defaults to no flips)."""

FLIP_WITHIN_MM = 150.0
"""Default distance within which a mirrored hand qualifies for a flip, mm: Eq. 4's hand-object
distance of the flipped pose (1.5 T_E: the noise and the capture test then decide)."""

FLIP_SCREEN_MARGIN_MM = 100.0
"""Before fitting a flip, the mirrored hand's centre (midway between wrist and hand tip) must be
within ``flip_within_mm`` plus this of the stick's axis: it is that close to the contact point."""


def hand_stick_distances(
    model: KinematicModel,
    transforms: np.ndarray,
    stick_matrix: np.ndarray,
    stick_length: float,
    stick_radius: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Hand-object distance and closest contact coordinate of both hands (the capture test of Eq. 4).

    Parameters
    ----------
    model : KinematicModel
        A body with ``l_palm`` / ``r_palm`` sites.
    transforms : ndarray of shape (P, J, 4, 4)
        All segment transforms (forward kinematics).
    stick_matrix : ndarray of shape (4, 4) or (P, 4, 4)
        Object-to-world transform ``T^go``.
    stick_length, stick_radius : float
        mm.

    Returns
    -------
    distance : ndarray of shape (P, 2)
        Left, right: distance from the hand's contact point (:func:`hand_contact_points`) to the
        stick's axis segment, mm.
    coordinate : ndarray of shape (P, 2)
        ``z^o``: the axis coordinate of the closest segment point, in ``[-L/2, L/2]`` mm.
    """
    matrices = _stick_matrices(stick_matrix, transforms.shape[0])
    distance = np.empty((transforms.shape[0], 2))
    coordinate = np.empty((transforms.shape[0], 2))
    for k, side in enumerate(HANDS):
        points, _ = hand_contact_points(model, transforms, side, stick_radius)
        coordinate[:, k] = closest_axis_coordinate(matrices, points, stick_length / 2.0)
        distance[:, k] = np.linalg.norm(points - stick_axis_points(matrices, coordinate[:, k]), axis=1)
    return distance, coordinate


def propagate_contacts(
    contact: np.ndarray,
    hand_distance: np.ndarray,
    hand_coordinate: np.ndarray,
    rng: np.random.Generator,
    p_letgo: float,
    threshold_mm: float,
    slide_sigma_mm: float,
    half_length: float,
) -> np.ndarray:
    """Eq. 4: one frame's transition of the contact states lambda (left) and rho (right).

    For each particle and hand: if the previous value is NaN, it becomes ``z^o`` (the hand's
    closest axis coordinate, clipped to the stick) when the hand-object distance is
    ``< threshold_mm``, and stays NaN otherwise. If it is a number, it becomes NaN with
    probability ``p_letgo`` (let go), else ``value + N(0, slide_sigma_mm)`` clipped to
    ``[-half_length, half_length]`` (a hand sliding to an end stops there). A hand that lets go
    cannot be captured again in the same frame (Eq. 4's two branches are exclusive).

    Apply it once per frame (the temporal update), not in every annealing layer.

    Parameters
    ----------
    contact : ndarray of shape (P, 2)
        Previous lambda, rho in mm; NaN = no contact.
    hand_distance : ndarray of shape (P, 2)
        Hand-object distance of the *proposed* pose (:func:`hand_stick_distances`), mm.
    hand_coordinate : ndarray of shape (P, 2)
        ``z^o`` of the proposed pose, mm (clipped here to the stick as well).
    rng : numpy.random.Generator
        Draws a uniform (P, 2) array then a standard normal (P, 2) array, whatever the states,
        so the random stream does not depend on them.
    p_letgo : float
        In [0, 1]: 0 never lets go, 1 always.
    threshold_mm : float
        ``T_E`` > 0.
    slide_sigma_mm : float
        sigma >= 0.
    half_length : float
        ``L/2`` > 0, mm.

    Returns
    -------
    ndarray of shape (P, 2)
    """
    contact = _check_pairs(contact, "contact", allow_nan=True)
    n = contact.shape[0]
    hand_distance = _check_pairs(hand_distance, "hand_distance", n=n)
    hand_coordinate = _check_pairs(hand_coordinate, "hand_coordinate", n=n)
    _check_contact_parameters(p_letgo, threshold_mm, slide_sigma_mm, half_length)
    held = _transition_held(contact, rng, p_letgo, slide_sigma_mm, half_length)
    return _capture(contact, held, hand_distance, hand_coordinate, threshold_mm, half_length)


def _transition_held(contact, rng, p_letgo, slide_sigma_mm, half_length) -> np.ndarray:
    """The 'else' branch of Eq. 4 for every entry (NaN entries stay NaN)."""
    letgo = rng.random(contact.shape) < p_letgo  # p_letgo = 0: never; 1: always
    slide = rng.standard_normal(contact.shape) * slide_sigma_mm
    moved = np.clip(contact + slide, -half_length, half_length)  # NaN stays NaN
    return np.where(letgo, np.nan, moved)


def _capture(previous, held, distance, coordinate, threshold_mm, half_length) -> np.ndarray:
    """The 'if NaN' branch of Eq. 4 where ``previous`` is NaN, ``held`` elsewhere."""
    captured = np.where(distance < threshold_mm, np.clip(coordinate, -half_length, half_length), np.nan)
    return np.where(np.isnan(previous), captured, held)


def contact_errors(
    model: KinematicModel,
    body_poses: np.ndarray,
    contact: np.ndarray,
    stick_matrix: np.ndarray,
    stick_radius: float,
) -> np.ndarray:
    """Eq. 6: ``E = ||T^glh t^lh - T^go [0, 0, z^o, 1]||`` of each hand in contact.

    ``T^glh t^lh`` is the hand's contact point (:func:`hand_contact_points`: where the stick's
    axis passes when the palm holds it), ``z^o`` the contact state lambda or rho.

    Parameters
    ----------
    model : KinematicModel
    body_poses : ndarray of shape (P, D)
        Body parameters (D = ``model.n_params``, 40 for body40).
    contact : ndarray of shape (P, 2)
        lambda, rho in mm; NaN = no contact.
    stick_matrix : ndarray of shape (4, 4) or (P, 4, 4)
        Object-to-world transform ``T^go``.
    stick_radius : float
        mm.

    Returns
    -------
    ndarray of shape (P, 2)
        Left, right error in mm; NaN where that hand is not in contact.
    """
    body_poses = np.asarray(body_poses, dtype=np.float64)
    if body_poses.ndim != 2 or body_poses.shape[1] != model.n_params:
        raise ValueError(f"Invalid body_poses shape {body_poses.shape}: expected (P, {model.n_params}).")
    contact = _check_pairs(contact, "contact", n=body_poses.shape[0], allow_nan=True)
    transforms = forward_kinematics(model, body_poses)
    return _contact_errors(model, transforms, contact, _stick_matrices(stick_matrix, body_poses.shape[0]),
                           stick_radius)


def _contact_errors(model, transforms, contact, matrices, stick_radius) -> np.ndarray:
    errors = np.full(contact.shape, np.nan)
    for k, side in enumerate(HANDS):
        held = ~np.isnan(contact[:, k])
        if held.any():  # all rows' points, then the held ones: no copy of the (P, J, 4, 4) transforms
            points = hand_contact_points(model, transforms, side, stick_radius)[0][held]
            target = stick_axis_points(matrices[held], contact[held, k])
            errors[held, k] = np.linalg.norm(points - target, axis=1)
    return errors


def contact_probability(contact: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted fraction of particles in contact, per hand (the paper's Fig. 3f, 4f, 5f).

    Parameters
    ----------
    contact : ndarray of shape (P, 2)
        lambda, rho; NaN = no contact.
    weights : ndarray of shape (P,)
        Non-negative, finite, not all zero (normalised here).

    Returns
    -------
    ndarray of shape (2,)
        Left, right, in [0, 1].
    """
    contact = _check_pairs(contact, "contact", allow_nan=True)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (contact.shape[0],):
        raise ValueError(f"Invalid weights shape {weights.shape}: expected ({contact.shape[0]},).")
    if not np.isfinite(weights).all() or (weights < 0).any() or not weights.sum() > 0:
        raise ValueError("weights must be finite, non-negative and not all zero")
    return (weights[:, None] * ~np.isnan(contact)).sum(axis=0) / weights.sum()


# --------------------------------------------------------------------------------------------
# The constrained proposal: Eq. 2 + Eq. 4, rejection sampling of Eq. 5-6 and interpenetration


@dataclass(frozen=True)
class LayerRejections:
    """What one call of :class:`ConstrainedProposal` did (one annealing layer of one frame).

    Attributes
    ----------
    layer : int
        The annealing layer (0 = the temporal update, with Eq. 4).
    particles : int
        P.
    draws : int
        Body draws made, >= P (P when nothing was rejected).
    rejected : int
        Draws that failed a constraint, ``draws - (particles - at_bound)`` (the last draws of the
        particles that hit the bound included).
    rejected_contact, rejected_penetration : int
        Rejected draws failing the kinematic constraint (some ``E >= T_E``), and failing the
        interpenetration test; a draw failing both counts in both.
    at_bound : int
        Particles whose ``max_tries`` draws all failed (flagged; see the module notes).
    failed : ndarray of int
        Their indices in the returned particles.
    captured, let_go : int
        Layer 0 only (0 otherwise): hands that entered contact, and hands that let go, summed
        over both hands in the returned particles.
    flipped : int
        Layer 0 only: arms mirrored in depth before the draws (see the module notes).
    """

    layer: int
    particles: int
    draws: int
    rejected: int
    rejected_contact: int
    rejected_penetration: int
    at_bound: int
    failed: np.ndarray
    captured: int = 0
    let_go: int = 0
    flipped: int = 0


@dataclass
class RejectionStats:
    """Per-frame statistics of a :class:`ConstrainedProposal`: one entry per call (layer)."""

    layers: list[LayerRejections] = field(default_factory=list)

    @property
    def rejections(self) -> int:
        """Rejected draws over all layers of the frame (the results' "rejection count")."""
        return sum(entry.rejected for entry in self.layers)

    @property
    def at_bound(self) -> int:
        """Particles that hit the bound, summed over the frame's layers."""
        return sum(entry.at_bound for entry in self.layers)

    @property
    def flagged(self) -> bool:
        """Whether any particle in any layer of the frame hit the bound."""
        return self.at_bound > 0

    @property
    def rejections_per_layer(self) -> np.ndarray:
        """Rejected draws per call, shape (A,) in call order."""
        return np.array([entry.rejected for entry in self.layers], dtype=np.int64)


class ConstrainedProposal:
    """The human tracker's APF ``propose`` hook: Eq. 2 and Eq. 4 under the contact constraints.

    Build it with :func:`constrained_proposal`. Called by :func:`hoitrack_cli.tracking.apf.anneal` as
    ``propose(particles, std, rng, layer)`` with particles of shape (P, D + 2) (body parameters,
    then lambda and rho). Every call draws the body parameters from Eq. 2 (``apf.diffuse`` with
    the layer's std, reflected into the joint limits); at layer 0 it also applies Eq. 4 to the
    contact columns (the capture test on the proposed pose); then it rejects and redraws, for the
    rejected particles only, until every hand in contact has ``E < T_E`` (Eq. 6) and the stick
    clears every rendered part except the hands in contact by ``>= -tolerance_mm``, at most
    ``max_tries`` draws per particle. The std entries of the contact columns are ignored (sliding
    uses ``slide_sigma_mm``, at layer 0 only). See the module notes for each choice.

    Without object context (``object_context=False``, the paper's baseline) it is plain Eq. 2
    diffusion of the body with lambda = rho = NaN and no rejection; stats are still recorded.

    Attributes
    ----------
    stats : RejectionStats
        The current frame's calls; reset by :meth:`start_frame`.
    """

    def __init__(
        self,
        model: KinematicModel,
        stick_matrix: np.ndarray | None,
        stick_length: float | None,
        stick_radius: float | None,
        *,
        p_letgo: float,
        threshold_mm: float,
        slide_sigma_mm: float,
        tolerance_mm: float,
        max_tries: int,
        limits: np.ndarray | None,
        object_context: bool,
        project: bool = True,
        camera_centre: np.ndarray | None = None,
        flip_probability: float = 0.0,
        flip_within_mm: float = FLIP_WITHIN_MM,
    ) -> None:
        self.model = model
        self.project = bool(project)
        if not 0.0 <= flip_probability <= 1.0:
            raise ValueError(f"flip_probability must be in [0, 1], got {flip_probability!r}")
        if not (np.isfinite(flip_within_mm) and flip_within_mm > 0):
            raise ValueError(f"flip_within_mm must be positive, got {flip_within_mm!r}")
        self.flip_probability = float(flip_probability)
        self.flip_within_mm = float(flip_within_mm)
        self.camera_centre = None if camera_centre is None else np.asarray(camera_centre, dtype=np.float64)
        flips = self.flip_probability > 0 and object_context
        if flips and (self.camera_centre is None or self.camera_centre.shape != (3,)):
            raise ValueError("depth flips need the tracking view's camera_centre (3,)")
        self.dim = model.n_params
        self.object_context = bool(object_context)
        if isinstance(max_tries, bool) or not isinstance(max_tries, (int, np.integer)) or max_tries < 1:
            raise ValueError(f"max_tries must be an integer >= 1, got {max_tries!r}")
        self.max_tries = int(max_tries)
        self.p_letgo = float(p_letgo)
        self.threshold_mm = float(threshold_mm)
        self.slide_sigma_mm = float(slide_sigma_mm)
        self.tolerance_mm = float(tolerance_mm)
        if not (np.isfinite(self.tolerance_mm) and self.tolerance_mm >= 0):
            raise ValueError(f"tolerance_mm must be finite and >= 0, got {tolerance_mm!r}")
        if self.object_context:  # the baseline may have no object at all
            self.stick_length = float(stick_length)
            self.stick_radius = float(stick_radius)
            if not (self.stick_length > 0 and self.stick_radius > 0):
                raise ValueError(
                    f"stick_length and stick_radius must be positive, got {stick_length!r}, {stick_radius!r}"
                )
            _check_contact_parameters(self.p_letgo, self.threshold_mm, self.slide_sigma_mm, self.stick_length / 2.0)
        self.limits = np.array(model.limits if limits is None else limits, dtype=np.float64)
        if self.limits.shape != (self.dim, 2):
            raise ValueError(f"Invalid limits shape {self.limits.shape}: expected ({self.dim}, 2) (the body's).")
        rendered = model.rendered
        self._parts = rendered
        self._cones = model.cones[rendered]
        self._hand_columns = np.array([list(rendered).index(model.segment_index(f"{s}_hand")) for s in HANDS])
        self._palms = palm_arrays(model) if self.object_context else None
        self.stick_matrix = None
        self.stats = RejectionStats()
        self.start_frame(stick_matrix)

    def start_frame(self, stick_matrix: np.ndarray | None = None) -> None:
        """Begin a frame: reset :attr:`stats` and, if given, set the frame's stick pose ``T^go`` (4, 4)."""
        self.stats = RejectionStats()
        if stick_matrix is not None:
            matrix = np.asarray(stick_matrix, dtype=np.float64)
            if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
                raise ValueError(f"Invalid stick_matrix shape {matrix.shape} (or non-finite): expected (4, 4).")
            self.stick_matrix = matrix
        elif self.object_context and self.stick_matrix is None:
            raise ValueError("stick_matrix is required with object context")

    def __call__(self, particles: np.ndarray, std: np.ndarray, rng: np.random.Generator, layer: int) -> np.ndarray:
        """Propose the next layer's particles.

        Parameters
        ----------
        particles : ndarray of shape (P, D + 2)
            Body parameters, then lambda, rho (mm, NaN = no contact). Not modified.
        std : ndarray of shape (D + 2,)
            The layer's diffusion std; the last two entries are ignored.
        rng : numpy.random.Generator
        layer : int
            0-based annealing layer; Eq. 4 applies at layer 0 only.

        Returns
        -------
        ndarray of shape (P, D + 2)
        """
        particles = np.asarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != self.dim + 2 or particles.shape[0] == 0:
            raise ValueError(f"Invalid particles shape {particles.shape}: expected (P, {self.dim + 2}).")
        std = np.asarray(std, dtype=np.float64)
        if std.shape != (self.dim + 2,):
            raise ValueError(f"Invalid std shape {std.shape}: expected ({self.dim + 2},).")
        n = particles.shape[0]
        body_std = std[: self.dim]
        out = np.empty_like(particles)
        if not self.object_context:
            out[:, : self.dim] = diffuse(particles[:, : self.dim], body_std, rng, self.limits)
            out[:, self.dim:] = np.nan
            self.stats.layers.append(LayerRejections(int(layer), n, n, 0, 0, 0, 0, np.zeros(0, dtype=np.intp)))
            return out

        previous = particles[:, self.dim:]
        half = self.stick_length / 2.0
        held = _transition_held(previous, rng, self.p_letgo, self.slide_sigma_mm, half) if layer == 0 else previous
        centre = particles[:, : self.dim]
        flipped = 0
        if layer == 0 and self.flip_probability > 0:
            centre, flipped = self._depth_flips(centre, previous, rng)
        if layer == 0 and self.project:
            centre = project_onto_contacts(self.model, centre, held, self.stick_matrix, self.stick_radius, self.limits,
                                           body_std)
        best_score = np.full(n, np.inf)
        pending = np.arange(n)
        draws = rejected = rejected_contact = rejected_penetration = 0
        for _ in range(self.max_tries):
            body = diffuse(centre[pending], body_std, rng, self.limits)
            contact, ok_contact, ok_clear, score = self._test(body, previous[pending], held[pending], layer)
            accept = ok_contact & ok_clear
            better = accept | (score < best_score[pending])
            keep = pending[better]
            out[keep, : self.dim] = body[better]
            out[keep, self.dim:] = contact[better]
            best_score[keep] = score[better]
            draws += pending.size
            rejected += int((~accept).sum())
            rejected_contact += int((~ok_contact).sum())
            rejected_penetration += int((~ok_clear).sum())
            pending = pending[~accept]
            if pending.size == 0:
                break
        captured = let_go = 0
        if layer == 0:
            now = ~np.isnan(out[:, self.dim:])
            captured = int((np.isnan(previous) & now).sum())
            let_go = int((~np.isnan(previous) & ~now).sum())
        self.stats.layers.append(LayerRejections(
            int(layer), n, draws, rejected, rejected_contact, rejected_penetration, int(pending.size),
            pending.copy(), captured, let_go, flipped,
        ))
        return out

    def _depth_flips(self, poses: np.ndarray, previous: np.ndarray, rng: np.random.Generator):
        """Mirror in depth, with probability ``flip_probability``, the arms of hands free in the
        previous frame whose mirrored hand would be within ``flip_within_mm`` of the stick (the
        Eq. 4 distance of the fitted flip; module notes). Returns the poses (P, D) and the number
        of arms flipped. Draws one uniform per qualifying hand, none when no hand qualifies."""
        from .depth_flip import flip_arms, flip_dofs, mirrored_hand_centres

        free = np.isnan(previous)
        if not free.any():
            return poses, 0
        # Cheap first: where the mirrored hand's centre lands (no fit); only arms landing near
        # the stick are fitted and tested (the contact point is within ~10 cm of that centre).
        mirrored = mirrored_hand_centres(self.model, poses, self.camera_centre)  # (P, 2, 3)
        matrices = np.broadcast_to(self.stick_matrix, (poses.shape[0], 4, 4))
        near = np.zeros_like(free)
        for k in range(2):
            coordinate = closest_axis_coordinate(matrices, mirrored[:, k], self.stick_length / 2.0)
            gap = np.linalg.norm(mirrored[:, k] - stick_axis_points(matrices, coordinate), axis=-1)
            near[:, k] = free[:, k] & (gap < self.flip_within_mm + FLIP_SCREEN_MARGIN_MM)
        if not near.any():
            return poses, 0
        fitted = flip_arms(self.model, poses, near, self.camera_centre, self.limits)
        distance, _ = hand_stick_distances(self.model, forward_kinematics(self.model, fitted), matrices,
                                           self.stick_length, self.stick_radius)
        qualify = near & (distance < self.flip_within_mm)
        if not qualify.any():
            return poses, 0
        flip = np.zeros_like(qualify)
        flip[qualify] = rng.random(int(qualify.sum())) < self.flip_probability
        out = np.array(poses)
        for k, side in enumerate(HANDS):  # each arm's fit depends on the trunk only, not the other arm
            cells = np.ix_(np.flatnonzero(flip[:, k]), flip_dofs(self.model, side))
            out[cells] = fitted[cells]
        return out, int(flip.sum())

    def _test(self, body, previous, held, layer):
        """Contact states of the draws and their constraint tests, with the violation score (mm).

        One compiled pass per call (:func:`hoitrack_cli.tracking.contact_kernel.constraint_tests`):
        the capture of Eq. 4 at layer 0 (:func:`hand_stick_distances`), the Eq. 6 errors
        (:func:`contact_errors`) and the clearance of every rendered part but the hands in contact
        (:func:`stick_body_clearance`), with those functions' semantics; they are its reference.
        """
        transforms = forward_kinematics(self.model, body)
        return constraint_tests(transforms, self.stick_matrix, previous, held, layer == 0, self.threshold_mm,
                                self.stick_length / 2.0, self.stick_radius, self.tolerance_mm, self._palms,
                                self._parts, self._cones, self._hand_columns)


def constrained_proposal(
    model: KinematicModel,
    stick_matrix: np.ndarray | None,
    stick_length: float | None,
    stick_radius: float | None,
    *,
    p_letgo: float = 0.01,
    threshold_mm: float = 100.0,
    slide_sigma_mm: float = 10.0,
    tolerance_mm: float = PENETRATION_TOLERANCE_MM,
    max_tries: int = DEFAULT_MAX_TRIES,
    limits: np.ndarray | None = None,
    object_context: bool = True,
    project: bool = True,
    camera_centre: np.ndarray | None = None,
    flip_probability: float = 0.0,
    flip_within_mm: float = FLIP_WITHIN_MM,
) -> ConstrainedProposal:
    """The human APF's ``propose`` hook (Eq. 2 + Eq. 4, rejection sampling of Eq. 5-6).

    Parameters
    ----------
    model : KinematicModel
        The body (D = ``model.n_params`` parameters; particles are (P, D + 2)).
    stick_matrix : ndarray of shape (4, 4), or None
        The first frame's object-to-world transform; later frames set theirs with
        :meth:`ConstrainedProposal.start_frame`. May be None without object context.
    stick_length, stick_radius : float, or None
        mm. May be None without object context.
    p_letgo, threshold_mm, slide_sigma_mm : float
        Eq. 4 (the paper: 0.01, T_E = 100 mm; sigma is not given, 10 mm by default).
    tolerance_mm : float
        Interpenetration allowed before rejection, >= 0 (default 15 mm; module notes).
    max_tries : int
        Draws per particle and call before it is kept, flagged, as its least-violating draw.
    limits : ndarray of shape (D, 2), optional
        Body limits kept by reflection (default ``model.limits``).
    object_context : bool
        False: the baseline, plain diffusion with lambda = rho = NaN.
    project : bool
        At layer 0, move each held arm onto this frame's stick before Eq. 2's noise (Eq. 5's
        ``K``, :func:`project_onto_contacts`); False: the random walk around the previous pose,
        rejection sampling alone (the paper's implementation).
    camera_centre : ndarray of shape (3,), optional
        The tracking view's centre, world mm; needed for depth flips.
    flip_probability : float
        In [0, 1]: the chance that a free hand's arm whose mirror image in depth lands at the
        stick is flipped (module notes); 0 (the default here) turns flips off.
    flip_within_mm : float, optional
        How near the stick's axis the mirrored hand must land (default :data:`FLIP_WITHIN_MM`).

    Returns
    -------
    ConstrainedProposal
        Call it as ``propose(particles, std, rng, layer)``; read ``.stats`` after each frame and
        call ``.start_frame(stick_matrix)`` before the next.
    """
    return ConstrainedProposal(
        model, stick_matrix, stick_length, stick_radius, p_letgo=p_letgo, threshold_mm=threshold_mm,
        slide_sigma_mm=slide_sigma_mm, tolerance_mm=tolerance_mm, max_tries=max_tries, limits=limits,
        object_context=object_context, project=project, camera_centre=camera_centre,
        flip_probability=flip_probability, flip_within_mm=flip_within_mm,
    )


# --------------------------------------------------------------------------------------------
# Eq. 5's K: the held arms moved onto this frame's constraint manifold

ARM_DOFS = ("clavicle_elev", "clavicle_protract", "shoulder_flex", "shoulder_abd", "shoulder_twist",
            "elbow_flex", "forearm_twist", "wrist_flex")
"""The DOFs of one arm (with the side's prefix ``l_`` / ``r_``) that :func:`project_onto_contacts` moves."""

PROJECTION_ITERATIONS = 3
PROJECTION_DAMPING = 1.0  # Levenberg damping, mm^2 per (motion std)^2


def project_onto_contacts(
    model: KinematicModel,
    poses: np.ndarray,
    contact: np.ndarray,
    stick_matrix: np.ndarray,
    stick_radius: float,
    limits: np.ndarray,
    std: np.ndarray,
    iterations: int = PROJECTION_ITERATIONS,
) -> np.ndarray:
    """Eq. 5's ``K(alpha_{t-1})``: each held arm moved so its hand holds this frame's stick.

    Eq. 5 propagates the angles on the constraint manifold, ``alpha_t = K(alpha_{t-1}) + nu``;
    the paper implements it by rejection alone (redraw Eq. 2 until ``E < T_E``). When the stick
    moves more in a frame than the motion noise moves a hand, rejection alone can only fail: on
    ``stick_trick`` it hit its bound on 26-34 of 41 frames and the held arms were lost. ``K``
    here maps the previous pose onto the manifold first: for every held hand, a few damped
    Gauss-Newton steps on that arm's DOFs (:data:`ARM_DOFS`, within the limits) bring its
    contact point onto the stick's axis at its contact coordinate (``E = 0``), taking the least
    change in units of the motion std (the whitened parameters ``u = delta / std``). Eq. 2's
    noise is added afterwards and the Eq. 6 test (``E < T_E``) still decides.

    Only the arms move: the trunk stays where the likelihood put it. (Moving the trunk too, by
    the same least-change rule, carried the body along with a stick swung around it: on
    ``stick_trick`` the mean joint error rose from ~115 to 334 mm.)

    Parameters
    ----------
    poses : ndarray of shape (P, D)
    contact : ndarray of shape (P, 2)
        lambda, rho after Eq. 4's transition (NaN = free hand: that arm is not moved).
    stick_matrix : ndarray of shape (4, 4)
        This frame's ``T^go``.
    stick_radius : float
    limits : ndarray of shape (D, 2)
    std : ndarray of shape (D,)
        Eq. 2's per-frame std: the metric of "least change".

    Returns
    -------
    ndarray of shape (P, D)
    """
    out = np.array(poses, dtype=np.float64)
    held = ~np.isnan(contact)
    rows = np.flatnonzero(held.any(axis=1))
    if rows.size == 0:
        return out
    dofs = np.array([model.param_names.index(f"{side}_{name}") for side in HANDS for name in ARM_DOFS])
    dofs = dofs[np.asarray(std)[dofs] > 0]
    matrices = np.broadcast_to(stick_matrix, (rows.size, 4, 4))
    coordinate = np.where(held[rows], contact[rows], 0.0)
    targets = np.stack([stick_axis_points(matrices, coordinate[:, k]) for k in range(2)], axis=1)  # (N, 2, 3)
    out[rows] = _reach(model, out[rows], dofs, held[rows], targets, stick_radius, limits, np.asarray(std)[dofs],
                       iterations)
    return out


def _reach(model, poses, dofs, held, targets, stick_radius, limits, scale, iterations) -> np.ndarray:
    """Damped Gauss-Newton in whitened ``dofs`` so the held hands' contact points reach (N, 2, 3).

    Each iteration's normal equations (probes, chain kinematics, Jacobian) are compiled
    (:func:`hoitrack_cli.tracking.contact_kernel.reach_normal_equations`); the solve stays
    ``np.linalg.solve``, so the steps are those of the NumPy form bit for bit.
    """
    eps = 1e-4
    hands = [palm_geometry(model, side)[0] for side in HANDS]
    palms, kinematics = palm_arrays(model), chain_arrays(model, hands)
    low, high = limits[dofs, 0], limits[dofs, 1]
    for _ in range(iterations):
        normal, rhs = reach_normal_equations(poses, dofs, held, targets, stick_radius, scale, eps, PROJECTION_DAMPING,
                                             palms, kinematics)
        step = np.linalg.solve(normal, rhs[..., None])[..., 0]
        poses = poses.copy()
        poses[:, dofs] = np.clip(poses[:, dofs] + step * scale, low, high)
    return poses


# --------------------------------------------------------------------------------------------
# Validation


def _stick_matrices(stick_matrix: np.ndarray, n: int) -> np.ndarray:
    matrices = np.asarray(stick_matrix, dtype=np.float64)
    if matrices.shape == (4, 4):
        return np.broadcast_to(matrices, (n, 4, 4))
    if matrices.shape != (n, 4, 4):
        raise ValueError(f"Invalid stick_matrix shape {matrices.shape}: expected (4, 4) or ({n}, 4, 4).")
    return matrices


def _check_pairs(values, name: str, n: int | None = None, allow_nan: bool = False) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != 2 or (n is not None and values.shape[0] != n):
        expected = "P" if n is None else n
        raise ValueError(f"Invalid {name} shape {values.shape}: expected ({expected}, 2).")
    if np.isinf(values).any() or (not allow_nan and np.isnan(values).any()):
        raise ValueError(f"{name} must be finite{' or NaN' if allow_nan else ''}")
    return values


def _check_contact_parameters(p_letgo, threshold_mm, slide_sigma_mm, half_length) -> None:
    if not 0.0 <= p_letgo <= 1.0:
        raise ValueError(f"p_letgo must be in [0, 1], got {p_letgo!r}")
    if not (np.isfinite(threshold_mm) and threshold_mm > 0):
        raise ValueError(f"threshold_mm must be positive, got {threshold_mm!r}")
    if not (np.isfinite(slide_sigma_mm) and slide_sigma_mm >= 0):
        raise ValueError(f"slide_sigma_mm must be >= 0, got {slide_sigma_mm!r}")
    if not (np.isfinite(half_length) and half_length > 0):
        raise ValueError(f"half_length must be positive, got {half_length!r}")
