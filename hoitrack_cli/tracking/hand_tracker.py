"""Monocular hand tracking by synthesis (ICPR 2004, Sections 3-4) on the annealed particle filter.

Initialisation (:func:`initialise_hand`, the paper's Section 3.1)
-----------------------------------------------------------------
The sequence starts from the stretched-out open hand, palm towards the camera. An ellipse fitted
to the silhouette (``cv2.fitEllipse`` on its largest outer contour) gives the hand's image
position, in-plane orientation and size. The model's open pose is placed facing the camera and
its own rendered silhouette is fitted the same way: the ratio of the major axes sets the depth
(the paper estimates no scale from one view: the model's dimensions are taken as known and the
size sets the distance), the axis angles the in-plane rotation and the centres the position;
three such rounds converge. The ellipse's 180 degree ambiguity (fingers up or down) is settled
by the region overlap of both candidates. Then the joint offsets are refined **along the
gradient of the distance map**: with ``s(x)`` the signed chamfer distance to the silhouette's
boundary (positive inside), points along every finger link's axis should lie on the finger's
medial axis, where ``s`` equals the link's projected radius; Gauss-Newton steps on
``sum (s(x_k) - r_k)^2`` over the image-plane position, the rotation about the viewing axis
and the first joints' in-plane angles, through
``grad s`` and the points' image Jacobian, with Levenberg damping, move the joints there. (The
paper also estimates link widths from the map; here the model's radii are kept.)

Tracking (:func:`track_hand`, Section 4)
----------------------------------------
Each frame is annealed in two stages (:func:`hoitrack_cli.tracking.apf.anneal` twice), as the paper's
Section 3.2 divides the motion: the global pose first (finger angles frozen), then the finger
angles (global pose frozen), each with ``layers`` layers. A particle's error is the negative log
of the paper's combined likelihood ``L = L_b x L_r`` (:mod:`hoitrack_cli.tracking.likelihood`): boundary
``sum_j d_j^2 / sigma^2`` of the rendered contour in the observed edge's chamfer map, region
``N_a log(1 / P_alpha)`` plus, by default, ``N_b log(1 / P_beta)`` (silhouette pixels left
uncovered; the one-sided paper terms let a finger hide behind the palm at no cost). The
filter's auto-beta rule makes the overall scale irrelevant; ``sigma`` and the probabilities set
the balance of the terms.

With ``constraints=True`` the proposal (the APF's ``propose`` hook) diffuses within the joint
limits (Table 1, by reflection), applies the DIP = 2/3 PIP coupling (the DIP angles get no noise
of their own: 16 free finger DOF) and rejects particles that break the inter-finger ordering
(:func:`hoitrack_cli.models.hand.hand_constraint_violation`): each is redrawn up to
``max_redraws`` times and otherwise keeps its parent. With ``constraints=False`` the same
filter, the same particles and the same noise search all 20 finger DOF without limits,
coupling or rejection -- the comparison of the experiment in ``benchmarks/hand_accuracy.py``.

Shapes: P particles, D = 26, F frames, H x W the image.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..core.camera import Camera
from ..core.geometry import axis_angle_to_matrix, euler_to_matrix, matrix_to_euler
from ..models.hand import (
    DIP_PIP_RATIO,
    FINGER_PARAMS,
    FINGERS,
    apply_coupling,
    coupled_indices,
    fingertip_positions,
    hand_constraint_violation,
    open_pose,
)
from ..models.kinematic import KinematicModel, clamp_to_limits, forward_kinematics
from ..render.spans import render_masks
from .apf import AnnealingSchedule, anneal, diffuse, particle_set_state, restore_particle_set
from .chamfer import bilinear_sample
from .likelihood import (
    chamfer_distance_map,
    edge_distance_map,
    hand_log_likelihood,
    hand_silhouette_scores,
    region_log_likelihood,
)


@dataclass(frozen=True)
class HandTrackSettings:
    """Settings of :func:`track_hand`.

    Attributes
    ----------
    particles, layers : int
        APF particles and annealing layers per frame.
    constraints : bool
        The paper's kinematic constraints on (limits, coupling, inter-finger rejection) or off.
    translation_std_mm, rotation_std_deg, flexion_std_deg, abduction_std_deg : float
        Temporal diffusion std of the wrist translation, the hand rotation, every flexion and
        every abduction angle.
    sigma_px : float
        Boundary likelihood disparity std (Eq. 4), pixels.
    p_alpha : float
        Segmentation false-negative probability (region likelihood).
    p_beta : float or None
        False-positive probability for uncovered silhouette pixels; None = the paper's one-sided
        region term only.
    coupling_ratio : float
        DIP / PIP of the coupling.
    margin_deg : float
        Convergence allowed between adjacent fingers.
    max_redraws : int
        Redraws of a rejected particle before it keeps its parent.
    survival_rate : float
        The APF's auto-beta target.
    ring_points : int
        Outline samples per cone end circle.
    """

    particles: int = 150
    layers: int = 6
    constraints: bool = True
    translation_std_mm: float = 4.0
    rotation_std_deg: float = 4.0
    flexion_std_deg: float = 10.0
    abduction_std_deg: float = 4.0
    sigma_px: float = 2.0
    p_alpha: float = 0.1
    p_beta: float | None = 0.1
    coupling_ratio: float = DIP_PIP_RATIO
    margin_deg: float = 0.0
    max_redraws: int = 10
    survival_rate: float = 0.5
    ring_points: int = 8

    def __post_init__(self) -> None:
        if int(self.particles) < 2 or int(self.layers) < 1:
            raise ValueError(f"particles must be >= 2 and layers >= 1, got {self.particles}, {self.layers}")
        for name in ("translation_std_mm", "rotation_std_deg", "flexion_std_deg", "abduction_std_deg"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.sigma_px > 0:
            raise ValueError(f"sigma_px must be positive, got {self.sigma_px!r}")


@dataclass(frozen=True)
class HandFrame:
    """One tracked frame.

    Attributes
    ----------
    index : int
    pose : ndarray of shape (D,)
        The weighted mean of the last layer.
    fingertips : ndarray of shape (5, 3)
        World mm, thumb first.
    error : float
        The estimate's error (negative log-likelihood) on this frame.
    ess : float
        Effective sample size of the last layer.
    rejected : int
        Particles redrawn by the constraint rejection in this frame.
    """

    index: int
    pose: np.ndarray
    fingertips: np.ndarray
    error: float
    ess: float
    rejected: int


# --------------------------------------------------------------------------------------------
# Likelihood


def hand_error_function(model: KinematicModel, camera: Camera, mask: np.ndarray,
                        settings: HandTrackSettings) -> Callable[[np.ndarray], np.ndarray]:
    """``error(poses (P, D)) -> (P,)``: ``-log(L_b x L_r)`` of each pose against one mask."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (camera.height, camera.width):
        raise ValueError(f"mask shape {mask.shape} does not match camera {camera.name!r} ({camera.height}, {camera.width})")
    distance = edge_distance_map(mask)
    if not np.isfinite(distance).all():  # an empty silhouette: no edge to match
        distance = np.full(mask.shape, float(max(mask.shape)))
    cones = model.cones[model.rendered]

    def error(poses: np.ndarray) -> np.ndarray:
        transforms = forward_kinematics(model, poses)[:, model.rendered]
        s = hand_silhouette_scores(camera, transforms, cones, mask, distance, settings.ring_points)
        log_b = -s["sum_d2"] / settings.sigma_px**2
        if settings.p_beta is None:
            log_r = region_log_likelihood(s["n_outside"], settings.p_alpha)
        else:
            log_r = region_log_likelihood(s["n_outside"], settings.p_alpha, s["n_uncovered"], settings.p_beta)
        return -hand_log_likelihood(log_b, log_r)

    return error


# --------------------------------------------------------------------------------------------
# Proposal with constraints


def diffusion_std(model: KinematicModel, settings: HandTrackSettings) -> np.ndarray:
    """Temporal std per parameter, shape (D,); coupled DIP angles get 0 with constraints on."""
    std = np.zeros(model.n_params)
    std[model.root_translation] = settings.translation_std_mm
    std[model.root_rotation] = np.deg2rad(settings.rotation_std_deg)
    for finger in FINGERS:
        abd, *flex = FINGER_PARAMS[finger]
        std[model.param_index(abd)] = np.deg2rad(settings.abduction_std_deg)
        for name in flex:
            std[model.param_index(name)] = np.deg2rad(settings.flexion_std_deg)
    if settings.constraints:
        std[coupled_indices(model)[1]] = 0.0
    return std


class ConstrainedProposal:
    """The APF ``propose`` hook of the constrained tracker (see the module docstring).

    ``rejected`` counts the redraws since the last :meth:`reset`.
    """

    def __init__(self, model: KinematicModel, settings: HandTrackSettings) -> None:
        self.model = model
        self.settings = settings
        self.rejected = 0

    def reset(self) -> None:
        self.rejected = 0

    def _draw(self, particles, std, rng):
        out = diffuse(particles, std, rng, self.model.limits)
        return apply_coupling(self.model, out, self.settings.coupling_ratio)

    def _bad(self, poses) -> np.ndarray:
        return hand_constraint_violation(poses, self.model, margin_deg=self.settings.margin_deg, limits=False) > 0

    def __call__(self, particles: np.ndarray, std: np.ndarray, rng: np.random.Generator, layer: int) -> np.ndarray:
        out = self._draw(particles, std, rng)
        bad = self._bad(out)
        for _ in range(self.settings.max_redraws):
            if not bad.any():
                break
            self.rejected += int(bad.sum())
            idx = np.flatnonzero(bad)
            out[idx] = self._draw(particles[idx], std, rng)
            bad[idx] = self._bad(out[idx])
        if bad.any():  # the parents satisfy the constraints (every earlier set went through here)
            out[bad] = apply_coupling(self.model, particles[bad], self.settings.coupling_ratio)
        return out


def constrain_pose(model: KinematicModel, pose: np.ndarray, settings: HandTrackSettings) -> np.ndarray:
    """A pose moved into the constraints: limits, coupling, and parallel fingers where the
    ordering is broken (the abductions that converge are set to the neighbour's direction)."""
    pose = apply_coupling(model, clamp_to_limits(model, pose), settings.coupling_ratio)
    for _ in range(4):
        if hand_constraint_violation(pose, model, margin_deg=settings.margin_deg, limits=False) == 0:
            break
        pose[[model.param_index(FINGER_PARAMS[f][0]) for f in FINGERS[1:]]] *= 0.5
    return clamp_to_limits(model, pose)


# --------------------------------------------------------------------------------------------
# Tracking


class HandFilter:
    """The hand APF stepped one frame at a time (what :func:`track_hand` loops over); its state
    is the weighted particle set, which :meth:`state` / :meth:`restore` save and reload."""

    def __init__(self, model: KinematicModel, camera: Camera, initial_pose: np.ndarray,
                 settings: HandTrackSettings | None = None) -> None:
        settings = settings or HandTrackSettings()
        initial_pose = np.asarray(initial_pose, dtype=np.float64)
        if initial_pose.shape != (model.n_params,):
            raise ValueError(f"initial_pose must have shape ({model.n_params},), got {initial_pose.shape}")
        if settings.constraints:
            initial_pose = constrain_pose(model, initial_pose, settings)
        self.model, self.camera, self.settings = model, camera, settings
        std = diffusion_std(model, settings)
        is_global = np.zeros(model.n_params, dtype=bool)
        is_global[np.concatenate([model.root_translation, model.root_rotation])] = True
        # Section 3.2: the global pose first, then the individual finger motion.
        self.stages = (np.where(is_global, std, 0.0), np.where(is_global, 0.0, std))
        self.schedule = AnnealingSchedule(layers=int(settings.layers), survival_rate=settings.survival_rate)
        self.proposal = ConstrainedProposal(model, settings) if settings.constraints else None
        self.limits = model.limits if settings.constraints else None
        self.particles = np.repeat(initial_pose[None], int(settings.particles), axis=0)
        self.weights: np.ndarray | None = None

    def step(self, mask: np.ndarray, rng: np.random.Generator, index: int = 0) -> HandFrame:
        """Anneal one frame (both stages) against the silhouette ``mask`` (H, W)."""
        error_fn = hand_error_function(self.model, self.camera, mask, self.settings)
        if self.proposal is not None:
            self.proposal.reset()
        for stage_std in self.stages:
            result = anneal(self.particles, stage_std, error_fn, self.schedule, rng, weights=self.weights,
                            limits=self.limits, propose=self.proposal)
            self.particles, self.weights = result.particles, result.weights
        pose = result.estimate
        return HandFrame(index, pose, fingertip_positions(self.model, pose), float(error_fn(pose[None])[0]),
                         float(result.ess[-1]), self.proposal.rejected if self.proposal is not None else 0)

    def state(self) -> dict[str, np.ndarray]:
        """The particle set, to restore a resumed run exactly (:meth:`restore`)."""
        return particle_set_state(self.particles, self.weights)

    def restore(self, state: dict[str, np.ndarray]) -> None:
        self.particles, self.weights = restore_particle_set(state, self.particles.shape)


def track_hand(
    model: KinematicModel,
    camera: Camera,
    masks: Sequence[np.ndarray] | np.ndarray,
    initial_pose: np.ndarray,
    rng: np.random.Generator,
    settings: HandTrackSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[HandFrame]:
    """Track a hand through a monocular sequence of silhouettes.

    Parameters
    ----------
    model : KinematicModel
        :func:`hoitrack_cli.models.hand.hand_model`.
    camera : Camera
    masks : sequence of F bool arrays of shape (H, W)
        The silhouettes, frame 0 first; frame 0 is tracked too (from ``initial_pose``).
    initial_pose : ndarray of shape (D,)
        E.g. from :func:`initialise_hand` on frame 0, or the ground truth.
    rng : numpy.random.Generator
    settings : HandTrackSettings, optional
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Returns
    -------
    list of HandFrame
    """
    tracker = HandFilter(model, camera, initial_pose, settings)
    frames = []
    for index, mask in enumerate(masks):
        frames.append(tracker.step(mask, rng, index))
        if progress is not None:
            progress(index + 1, len(masks))
    return frames


# --------------------------------------------------------------------------------------------
# Initialisation


def _largest_contour(mask: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(np.asarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ValueError("initialise_hand: the silhouette is empty")
    contour = max(contours, key=cv2.contourArea)
    if len(contour) < 5:
        raise ValueError("initialise_hand: the silhouette is too small for an ellipse fit")
    return contour


def fit_silhouette_ellipse(mask: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Ellipse of the largest blob: centre ``(u, v)`` (px), major axis length (px) and the
    major axis's image angle (radians, from +u towards +v, in [0, pi))."""
    (cx, cy), (w, h), angle = cv2.fitEllipse(_largest_contour(mask))
    # OpenCV's angle is that of the first axis ("width"); the major one is the longer.
    theta = np.deg2rad(angle) + (0.0 if w >= h else np.pi / 2)
    return np.array([cx, cy]), float(max(w, h)), float(theta % np.pi)


def _facing_rotation(camera: Camera) -> np.ndarray:
    """Hand rotation with the palm towards the camera and the fingers up in the image."""
    y = camera.viewing_direction  # the back of the hand looks away from the camera
    z = -camera.R[1]  # image up
    z = z - (z @ y) * y
    z /= np.linalg.norm(z)
    return np.stack([np.cross(y, z), y, z], axis=1)  # columns: root x, y, z in world axes


def _render_mask(model, camera, pose, ring_points=8):
    transforms = forward_kinematics(model, pose[None])[:, model.rendered]
    return render_masks(camera, transforms, model.cones[model.rendered], ring_points)[0]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def _place(model, camera, mask, flip: bool) -> np.ndarray:
    """The open pose aligned to the silhouette's ellipse (centre, size, angle)."""
    centre, major, theta = fit_silhouette_ellipse(mask)
    view = camera.viewing_direction
    rotation = _facing_rotation(camera)
    if flip:
        rotation = axis_angle_to_matrix(np.pi * view) @ rotation
    depth = float(camera.world_to_camera(camera.center + 1000.0 * view)[2])  # 1 m to start
    ray = np.linalg.solve(camera.K, [centre[0], centre[1], 1.0])
    pose = open_pose(model)
    for _ in range(3):
        pose[model.root_rotation] = matrix_to_euler(rotation, model.root_order)
        pose[model.root_translation] = camera.R.T @ (ray * depth - camera.t)
        rendered = _render_mask(model, camera, pose)
        if rendered.sum() < 5:
            depth *= 0.5
            continue
        m_centre, m_major, m_theta = fit_silhouette_ellipse(rendered)
        delta = (theta - m_theta + np.pi / 2) % np.pi - np.pi / 2  # axes are lines: mod pi
        # Image angles turn clockwise on screen (v down) = about +view in the world.
        rotation = axis_angle_to_matrix(delta * view) @ rotation
        depth *= m_major / major
        wrist_px = camera.project(pose[model.root_translation])[0]
        offset = (wrist_px - m_centre) * (major / m_major)
        c, s = math.cos(delta), math.sin(delta)
        offset = np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])
        ray = np.linalg.solve(camera.K, [centre[0] + offset[0], centre[1] + offset[1], 1.0])
    pose[model.root_rotation] = matrix_to_euler(rotation, model.root_order)
    pose[model.root_translation] = camera.R.T @ (ray * depth - camera.t)
    return pose


def _axis_points(model: KinematicModel, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points on the finger links' axes (P, K, 3) and their radii (K,), mm."""
    transforms = forward_kinematics(model, poses)
    segs, local, radii = [], [], []
    for finger in FINGERS:
        for j, name in enumerate(model.segment_names):
            if name.startswith(finger + "_"):
                z0, z1, r0, r1 = model.cones[j]
                for t in (0.3, 0.6, 0.9):
                    segs.append(j)
                    local.append([0.0, 0.0, z0 + t * (z1 - z0)])
                    radii.append(r0 + t * (r1 - r0))
    T = transforms[:, segs]
    points = np.einsum("pkij,kj->pki", T[..., :3, :3], np.array(local)) + T[..., :3, 3]
    return points, np.array(radii)


def refine_along_distance_map(model: KinematicModel, camera: Camera, mask: np.ndarray, pose: np.ndarray,
                              iterations: int = 15) -> np.ndarray:
    """Move the finger links onto the silhouette's medial axes (see the module docstring).

    Refines the hand's position in the image plane (the depth stays the ellipse's), its rotation
    about the viewing axis, the long fingers' abductions and the thumb's in-plane flexion: the
    stretched-out pose keeps its other angles, and out-of-plane rotation and depth are not
    observable this way.
    """
    mask = np.asarray(mask, dtype=bool)
    signed = chamfer_distance_map(~mask) - chamfer_distance_map(mask)  # > 0 inside, px
    signed = np.where(np.isfinite(signed), signed, 0.0)
    # In-plane joint offsets: the long fingers' abductions and the thumb's flexion (which moves
    # it in the palm plane; its palmar abduction points at the camera and is left alone).
    abd = np.array([model.param_index(FINGER_PARAMS[f][0]) for f in FINGERS[1:]] + [model.param_index("thumb_cmc_flex")])
    view = camera.viewing_direction
    base = clamp_to_limits(model, pose)
    base_rotation = euler_to_matrix(base[model.root_rotation], model.root_order)

    def pose_of(x):  # x = (shift along camera x, y in mm, in-plane rotation, 5 abductions)
        p = base.copy()
        p[model.root_translation] += camera.R[0] * x[0] + camera.R[1] * x[1]
        p[model.root_rotation] = matrix_to_euler(axis_angle_to_matrix(x[2] * view) @ base_rotation, model.root_order)
        p[abd] += x[3:]
        return clamp_to_limits(model, p)

    def residuals(x):
        points, radii = _axis_points(model, pose_of(x)[None])
        uv, _ = camera.project(points[0])
        depth = camera.world_to_camera(points[0])[:, 2]
        return bilinear_sample(signed, uv) - camera.K[0, 0] * radii / depth

    x = np.zeros(3 + abd.size)
    steps = np.array([0.5, 0.5] + [1e-3] * (1 + abd.size))
    cost = float(np.sum(residuals(x) ** 2))
    damping = 1.0
    for _ in range(iterations):
        r = residuals(x)
        jac = np.empty((r.size, x.size))
        for k, h in enumerate(steps):
            trial = x.copy()
            trial[k] += h
            jac[:, k] = (residuals(trial) - r) / h
        # Scale the columns so the damping treats mm and radians alike.
        scale = np.maximum(np.linalg.norm(jac, axis=0), 1e-9)
        js = jac / scale
        lhs = js.T @ js
        trial = x - np.linalg.solve(lhs + damping * np.diag(np.diag(lhs) + 1e-6), js.T @ r) / scale
        trial_cost = float(np.sum(residuals(trial) ** 2))
        if trial_cost < cost:
            x, cost, damping = trial, trial_cost, max(damping / 3.0, 1e-3)
        else:
            damping *= 4.0
    return pose_of(x)


def initialise_hand(camera: Camera, mask: np.ndarray, model: KinematicModel, *, refine: bool = True) -> np.ndarray:
    """The hand's pose in the first frame, from its stretched-out silhouette (Section 3.1).

    Parameters
    ----------
    camera : Camera
    mask : ndarray of bool, shape (H, W)
        Frame 0's silhouette: an open hand, palm (or back) towards the camera.
    model : KinematicModel
        The hand model with the subject's dimensions.
    refine : bool
        Refine along the distance map's gradient after the ellipse fit.

    Returns
    -------
    ndarray of shape (D,)
        Within the joint limits, coupling applied.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (camera.height, camera.width):
        raise ValueError(f"mask shape {mask.shape} does not match camera {camera.name!r}")
    candidates = [_place(model, camera, mask, flip) for flip in (False, True)]
    pose = max(candidates, key=lambda p: _iou(_render_mask(model, camera, p), mask))
    if refine:
        refined = refine_along_distance_map(model, camera, mask, pose)
        if _iou(_render_mask(model, camera, refined), mask) >= _iou(_render_mask(model, camera, pose), mask):
            pose = refined
    return apply_coupling(model, clamp_to_limits(model, pose))


def with_constraints(settings: HandTrackSettings, on: bool) -> HandTrackSettings:
    """The same settings with the constraints switched on or off."""
    return replace(settings, constraints=bool(on))


__all__ = [
    "ConstrainedProposal",
    "HandFrame",
    "HandTrackSettings",
    "constrain_pose",
    "diffusion_std",
    "fit_silhouette_ellipse",
    "hand_error_function",
    "initialise_hand",
    "refine_along_distance_map",
    "track_hand",
    "with_constraints",
]
