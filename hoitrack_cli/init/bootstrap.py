"""The first frame's body pose without ground truth: a search on a list of views (``init: bootstrap``).

Two steps, both on one frame's silhouettes in the views given. The run passes its tracking
views by default (``init.bootstrap.views: tracking``), so the held-out views of Eq. 7 see
nothing of the search; ``all`` passes every view (the search before issue 19). On one view
the hull is the silhouette's cone through the working box and says little about depth: the
search then relies on the one view as the tracker does.

1. **Where** (:func:`hoitrack_cli.render.hull.visual_hull`): a voxel grid is carved by the silhouettes -- a voxel centre is
   kept when it projects inside the silhouette of all views but at most ``tolerance`` (one by
   default: a noisy mask, or a stick pixel subtracted in front of the body, must not carve a hole
   through the subject). The grid is carved coarse to fine: a first pass at four times the voxel
   size over the whole working box, then the voxel size over the coarse hull's bounding box grown
   by two coarse voxels. The working box, unless given, is the bounding box of the camera
   centres in x, y (a ring of cameras looks inwards) and ``0 .. HULL_TOP_MM`` in z. The standing
   pose is placed at the hull's centroid on the floor (x, y of the centroid; the root height of
   the standing pose). The box is geometry only (the calibration, no masks): the run gives the
   box of the whole rig, so that a search on one view still carves a bounded cone.

2. **How** (:func:`bootstrap_pose`): the annealed particle filter (:mod:`hoitrack_cli.tracking.apf`) with
   the error of the human tracker on a list of views -- the mean over views of ``1 - IoU`` of
   the body's silhouette (:func:`hoitrack_cli.tracking.tracker.human_error_function`) -- in stages:

   - **lying**: a hull lower than :data:`LYING_TOP_FRACTION` of the standing body is a subject on
     the floor; four lying starts (:func:`lying_starts`: along the hull, head either way, face up
     or down) replace the standing headings below, and all four go through the full search;
   - **heading**: the hull's upper body (the voxels between :data:`CHEST_BAND` of its height)
     gives the shoulder line as its principal horizontal axis, up to 180 degrees; the two facing
     directions perpendicular to it, plus ``n_headings`` evenly around the circle, are each
     scored by a short root-and-trunk search (``particles // 4`` particles, ``layers // 2``
     layers), and the best ``keep_headings`` go on, **each with its 180-degree partner**: the
     trunk alone barely tells front from back (only the feet, the knees and the elbows do);
   - then, for every such start, the :data:`STAGES`, partitioned: root and trunk (limbs held at
     the standing pose: arms hanging, legs straight), root and legs, torso and the left arm,
     torso and the right arm; the legs and arms again at half the std; everything at a quarter
     and a tenth of it. Every stage anneals ``layers`` layers with ``particles`` particles from
     the previous stage's weighted set (Deutscher-Reid survival-rate schedule), within the joint
     limits (reflection);

   and the start whose final pose (the weighted mean, or the best particle when that is better)
   has the lowest error wins.

Search std (:data:`SEARCH_STD`, per parameter group, radians or mm): the motion model's std is a
per-frame increment -- far too small to find a pose from a standing start -- so the bootstrap
uses std of the order of the parameters' plausible range: root x, y 100 mm and z 40 mm (the hull
centre is within a few cm of the pelvis; the height only varies with bent knees), root yaw 0.3
(the heading hypotheses are 30-45 degrees apart), pitch and roll 0.1; torso 0.2 and head 0.3;
clavicles 0.15; shoulders 0.7 (a held or raised arm is tens of degrees from hanging); elbow
flexion 0.7, forearm twist 0.6, wrists 0.4; hips 0.4, knees 0.5, ankles 0.3. The annealing
shrinks them layer by layer (the survival rule) and the limits reflect them.

The stick is foreground in the silhouettes. When the object masks are given they are subtracted
from the silhouettes for the hull; the body's error is then taken against the silhouettes with
the stick rendered with the body when its pose is known (``stick=``, as the human tracker does),
or else against the silhouettes minus the object masks.

Conventions: world millimetres, Z up, the ground plane z = 0 (``/work/shared/DESIGN.md``); masks
are bool arrays of shape (H, W) of their camera; poses are the model's parameter vectors (D,).
Shapes: C views, N voxels, P particles, D parameters. Pure array code: no file I/O.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.camera import Camera
from ..models.body import lowest_points, standing_pose
from ..models.kinematic import KinematicModel, forward_kinematics, joint_positions
from ..render.hull import VisualHull, visual_hull
from ..render.spans import DEFAULT_RING_POINTS, ObservedMask
from ..tracking.apf import AnnealingSchedule, anneal
from ..tracking.tracker import human_error_function

CHEST_BAND = (0.55, 0.8)
"""Fractions of the hull's height whose voxels give the shoulder line (the chest, above the
hands hanging at the sides and below the head)."""

# Search std per parameter group (see the module docstring); matched on parameter-name prefixes.
SEARCH_STD = {
    "root_x": 100.0, "root_y": 100.0, "root_z": 40.0,
    "root_yaw": 0.3, "root_pitch": 0.1, "root_roll": 0.1,
    "torso": 0.2, "head": 0.3,
    "clavicle": 0.15, "shoulder": 0.7, "elbow": 0.7, "forearm": 0.6, "wrist": 0.4,
    "hip": 0.4, "knee": 0.5, "ankle": 0.3,
}
POLISH_FACTOR = 0.25
"""The polish stage's std, as a fraction of :data:`SEARCH_STD`."""

_ROOT_GROUPS = ("root_x", "root_y", "root_z", "root_yaw", "root_pitch", "root_roll")
_TRUNK_GROUPS = _ROOT_GROUPS + ("torso", "head")
_LEG_GROUPS = _ROOT_GROUPS + ("hip", "knee", "ankle")
_ARM = ("clavicle", "shoulder", "elbow", "forearm", "wrist")
_LEFT_ARM_GROUPS = ("torso",) + tuple("l_" + g for g in _ARM)
_RIGHT_ARM_GROUPS = ("torso",) + tuple("r_" + g for g in _ARM)

STAGES: tuple[tuple[tuple[str, ...] | None, float], ...] = (
    (_TRUNK_GROUPS, 1.0),
    (_LEG_GROUPS, 1.0),
    (_LEFT_ARM_GROUPS, 1.0),
    (_RIGHT_ARM_GROUPS, 1.0),
    (_LEG_GROUPS, 0.5),
    (_LEFT_ARM_GROUPS, 0.5),
    (_RIGHT_ARM_GROUPS, 0.5),
    (None, POLISH_FACTOR),
    (None, 0.1),
)
"""The search stages after the heading stage: (parameter groups searched, None = all; factor on
:data:`SEARCH_STD`). Each anneals ``layers`` layers from the previous stage's weighted set.
Partitioned (one limb group at a time, as in partitioned sampling): a good proposal for one arm
is not drowned by a bad one for the other. The second pass at half the std and the two polish
passes over everything refine what one survival-rate annealing stops short of (on grasp's pose
turned 180 degrees, clean silhouettes, the first pass alone left the right heading at 0.225 and
its flip at 0.209; with the second pass 0.167 against 0.201)."""


LYING_TOP_FRACTION = 0.4
"""A hull whose top is below this fraction of the standing body's height is a subject on the floor
(lying: getup_faceup's first frame carves a hull 0.5 m high, a standing one 1.7 m, a squat 1.0 m):
the search then also starts from lying poses (:func:`lying_starts`)."""


def lying_starts(model: KinematicModel, hull: VisualHull) -> list[tuple[float, np.ndarray]]:
    """Four lying start poses on a low hull: along its principal horizontal axis, head either way,
    face up and face down, the root at the hull's centre and the lowest point on the floor.

    Returns
    -------
    list of (heading, pose (D,))
    """
    xy = hull.points[:, :2] - hull.points[:, :2].mean(axis=0)
    _, vectors = np.linalg.eigh(xy.T @ xy)
    along = float(np.arctan2(vectors[1, -1], vectors[0, -1]))
    pitch, root_z = model.root_rotation[1], model.root_translation[2]
    starts = []
    for heading in (along, along + np.pi):
        for face in (-np.pi / 2, np.pi / 2):  # pitch -90: the body's z to -x of the heading, front up
            pose = standing_pose(model, hull.centre[:2], heading)
            pose[pitch], pose[root_z] = face, 0.0
            transforms = forward_kinematics(model, pose[None])[:, model.rendered]
            pose[root_z] = -lowest_points(transforms, model.cones[model.rendered])[0]  # on the floor
            starts.append((float((heading + np.pi) % (2 * np.pi) - np.pi), pose))
    return starts


def is_lying(model: KinematicModel, hull: VisualHull) -> bool:
    """Whether the hull's top is below :data:`LYING_TOP_FRACTION` of the standing body's height."""
    stand = standing_pose(model)
    top = joint_positions(model, forward_kinematics(model, stand[None]))[0, :, 2].max()
    return bool(hull.upper[2] < LYING_TOP_FRACTION * top)


def shoulder_axis_heading(hull: VisualHull) -> float:
    """A facing direction (rad from +x) perpendicular to the hull's chest line, up to 180 degrees.

    The principal horizontal axis of the voxels in :data:`CHEST_BAND` of the hull's height is the
    shoulder line of an upright subject; the subject faces one of its two normals (this returns
    one, in ``(-pi/2, pi/2]``; the search tries both). NaN for an empty hull.
    """
    if not len(hull.points):
        return float("nan")
    z = hull.points[:, 2]
    top = z.max()
    band = hull.points[(z >= CHEST_BAND[0] * top) & (z <= CHEST_BAND[1] * top)]
    band = band if len(band) >= 3 else hull.points
    xy = band[:, :2] - band[:, :2].mean(axis=0)
    _, vectors = np.linalg.eigh(xy.T @ xy)
    shoulder = vectors[:, -1]
    heading = float(np.arctan2(shoulder[1], shoulder[0]) - np.pi / 2)
    return float((heading + np.pi / 2) % np.pi - np.pi / 2)


def search_std(model: KinematicModel, groups: Sequence[str] | None = None) -> np.ndarray:
    """The bootstrap's search std per parameter, shape (D,); 0 outside ``groups`` (None: all).

    A parameter belongs to the :data:`SEARCH_STD` group of its own name (the root parameters),
    else to the first group its name starts with once the side prefix (``l_``, ``r_``) is removed
    (``l_shoulder_flex`` -> ``shoulder``). ``groups`` may name a group (both sides) or a group
    with its side prefix (``l_shoulder``: the left one only).
    """
    std = np.zeros(model.n_params)
    for d, name in enumerate(model.param_names):
        bare = name[2:] if name[:2] in ("l_", "r_") else name
        joints = (g for g in SEARCH_STD if not g.startswith("root_") and bare.startswith(g + "_"))
        group = name if name in SEARCH_STD else next(joints, None)
        if group is None:
            raise ValueError(f"model {model.name!r}: parameter {name!r} has no bootstrap search std")
        side = name[:2] if name[:2] in ("l_", "r_") and group != name else ""
        if groups is None or group in groups or side + group in groups:
            std[d] = SEARCH_STD[group]
    return std


@dataclass(frozen=True)
class BootstrapReport:
    """What the first-frame search found and how.

    Attributes
    ----------
    error : float
        Mean over views of ``1 - IoU`` of the chosen pose.
    hull_centre : ndarray of shape (3,)
    hull_voxels : int
    heading : float
        The chosen candidate's starting heading (rad).
    headings : tuple of float
        The headings tried.
    heading_errors : tuple of float
        Each heading's error after the heading stage.
    candidate_errors : tuple of float
        The final error of each kept heading's search.
    evaluations : int
        Particle evaluations (each on the C views searched).
    seconds : float
        Wall time of the search, hull included.
    settings : dict
        The search settings used (particles, layers, headings, voxel size, the views searched),
        for logs.
    """

    error: float
    hull_centre: np.ndarray
    hull_voxels: int
    heading: float
    headings: tuple[float, ...]
    heading_errors: tuple[float, ...]
    candidate_errors: tuple[float, ...]
    evaluations: int
    seconds: float
    settings: dict = field(default_factory=dict)


def anneal_stages(model: KinematicModel, error_fn, particles: np.ndarray, weights: np.ndarray | None,
                  stages: Sequence[tuple[Sequence[str] | None, float]], layers: int, rng: np.random.Generator,
                  std_factor: float = 1.0):
    """Anneal a weighted set through ``stages`` (groups searched, factor on :data:`SEARCH_STD`).

    Parameters
    ----------
    model : KinematicModel
    error_fn : callable
        Poses (P, D) -> errors (P,).
    particles : ndarray of shape (P, D)
    weights : ndarray of shape (P,), or None (unweighted)
    stages : sequence of (groups or None, factor)
    layers : int
        Annealing layers of every stage.
    rng : numpy.random.Generator
    std_factor : float
        A further factor on every stage's std (1: the bootstrap's; the local re-initialisation
        of :mod:`hoitrack_cli.init.recovery` searches nearer its start).

    Returns
    -------
    result : AnnealResult
        The last stage's (its ``particles``, ``weights``, ``estimate``, ``errors``).
    evaluations : int
        Error-function evaluations over all stages.
    """
    evaluations = 0
    result = None
    for groups, factor in stages:
        result = anneal(particles, search_std(model, groups) * factor * std_factor, error_fn,
                        AnnealingSchedule(layers=layers), rng, weights=weights, limits=model.limits)
        evaluations += result.n_evaluations
        particles, weights = result.particles, result.weights
    if result is None:
        raise ValueError("stages: needs at least one stage")
    return result, evaluations


def best_of_set(result, error_fn, limits: np.ndarray) -> tuple[np.ndarray, float]:
    """The weighted mean of an annealed set (clipped to the limits (D, 2)), or its best particle
    when that is better: the mean of a multi-modal set can be worse than its best member.
    Returns the pose (D,) and its error."""
    pose = np.clip(result.estimate, limits[:, 0], limits[:, 1])
    best = result.particles[np.argmin(result.errors)]
    pose_error, best_error = error_fn(np.stack([pose, best]))
    if best_error < pose_error:
        return best, float(best_error)
    return pose, float(pose_error)


def bootstrap_pose(
    model: KinematicModel,
    cameras: Sequence[Camera],
    silhouettes: Sequence[np.ndarray],
    rng: np.random.Generator,
    particles: int = 500,
    layers: int = 10,
    *,
    object_masks: Sequence[np.ndarray] | None = None,
    stick: tuple[np.ndarray, np.ndarray] | None = None,
    n_headings: int = 8,
    keep_headings: int = 1,
    heading_particles: int | None = None,
    voxel_mm: float = 30.0,
    ring_points: int = DEFAULT_RING_POINTS,
    stages: Sequence[tuple[Sequence[str] | None, float]] = STAGES,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    restarts: int = 1,
) -> tuple[np.ndarray, BootstrapReport]:
    """Search the first frame's body pose on the given views from a standing pose at the hull centre.

    Parameters
    ----------
    model : KinematicModel
        The body (body40 with the capture's subject dimensions).
    cameras : sequence of C cameras
    silhouettes : sequence of C bool arrays of shape (H, W)
        The frame's foreground masks (the stick included).
    rng : numpy.random.Generator
    particles, layers : int
        Particles and annealing layers of each of the trunk, full and polish stages (the run
        config's ``init.bootstrap``).
    object_masks : sequence of C bool arrays of shape (H, W), optional
        The stick's masks: subtracted from the silhouettes for the hull (and for the error when
        ``stick`` is not given).
    stick : (matrix (4, 4), cones (1, 4)), optional
        The stick's pose and cone, rendered with the body (as the human tracker does).
    n_headings : int
        Headings evenly around the circle tried besides the two from the hull's chest line.
    keep_headings : int
        Headings carried through the full search (the best after the heading stage), each with
        its 180-degree partner: ``2 * keep_headings`` searches.
    heading_particles : int, optional
        Particles of each heading's short search (default ``particles // 4``, at least 20).
    voxel_mm : float
        The hull's voxel size.
    bounds : (lower (3,), upper (3,)), optional
        The hull's carving box, mm; default :func:`default_hull_bounds` of ``cameras`` (which
        is degenerate for one camera: give the rig's box then).
    restarts : int
        Independent full searches of each kept heading (>= 1), the best kept. The right heading
        and its 180-degree partner end a few hundredths of ``1 - IoU`` apart, about as far as
        one search's luck: with 1 the partner wins now and then (walk, 8 views, 1 run in 3 of
        the motion suite: 406 mm at frame 0).

    Returns
    -------
    pose : ndarray of shape (D,)
        Within the model's joint limits.
    report : BootstrapReport

    Raises
    ------
    ValueError
        Bad arguments, or an empty visual hull (no voxel seen in the silhouettes of all views
        but one: nobody to place).
    """
    start = time.perf_counter()
    cameras = list(cameras)
    silhouettes = [np.asarray(s, dtype=bool) for s in silhouettes]
    if len(silhouettes) != len(cameras):
        raise ValueError(f"silhouettes: expected {len(cameras)} (one per camera), got {len(silhouettes)}")
    for name, value, low in (("particles", particles, 2), ("layers", layers, 1), ("keep_headings", keep_headings, 1),
                             ("n_headings", n_headings, 0), ("restarts", restarts, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    body_masks = silhouettes
    if object_masks is not None:
        object_masks = [np.asarray(m, dtype=bool) for m in object_masks]
        if len(object_masks) != len(cameras):
            raise ValueError(f"object_masks: expected {len(cameras)} (one per camera), got {len(object_masks)}")
        body_masks = [s & ~o for s, o in zip(silhouettes, object_masks)]
    tolerance = 1 if len(cameras) > 2 else 0
    hull = visual_hull(cameras, body_masks, voxel_mm, tolerance=tolerance, bounds=bounds)
    if not len(hull.points):
        within = "all views but one" if tolerance else "every view"
        raise ValueError(f"the visual hull is empty: no voxel projects into the silhouettes of {within}")

    targets = silhouettes if stick is not None else body_masks
    observed = [ObservedMask.from_mask(m) for m in targets]
    error_fn = human_error_function(model, cameras, observed, ring_points, stick)
    limits = model.limits
    evaluations = 0

    def run(set_, weights, std, n_layers):
        nonlocal evaluations
        result = anneal(set_, std, error_fn, AnnealingSchedule(layers=n_layers), rng, weights=weights, limits=limits)
        evaluations += result.n_evaluations
        return result

    # Heading hypotheses: the two normals of the chest line, then evenly around the circle.
    axis = shoulder_axis_heading(hull)
    headings = [axis, axis + np.pi] + [2 * np.pi * k / n_headings for k in range(n_headings)]
    headings = [float((h + np.pi) % (2 * np.pi) - np.pi) for h in headings]
    n_heading = max(20, particles // 4) if heading_particles is None else int(heading_particles)
    trunk_std = search_std(model, _TRUNK_GROUPS)
    lying = is_lying(model, hull)
    if lying:  # a subject on the floor: the lying starts instead of the standing headings
        hypotheses = lying_starts(model, hull)
        headings = [h for h, _ in hypotheses]
    else:
        hypotheses = [(h, standing_pose(model, hull.centre[:2], h)) for h in headings]
    heading_results = []
    for heading, hypothesis in hypotheses:
        start_pose = np.clip(hypothesis, limits[:, 0], limits[:, 1])
        result = run(np.repeat(start_pose[None], n_heading, axis=0), None, trunk_std, max(3, layers // 2))
        heading_results.append((float(result.errors.min()), heading, start_pose))
    heading_errors = tuple(e for e, _, _ in heading_results)
    if lying:  # face up against face down is as hard for the trunk stage as front against back
        starts = [(heading, start_pose) for _, heading, start_pose in heading_results]
    else:
        # The best headings, each with its 180-degree partner: a silhouette tells front from back
        # only by the feet and the bending of knees and elbows, which the trunk-only heading stage
        # cannot see, so both go through the full search and the final error decides.
        starts = []
        for i in np.argsort(heading_errors, kind="stable")[:keep_headings]:
            _, heading, start_pose = heading_results[i]
            flipped = start_pose.copy()
            flipped[model.root_rotation[0]] = heading + np.pi
            starts += [(heading, start_pose), (float(heading + np.pi), flipped)]

    candidates = []
    for heading, start_pose in starts:
        tries = []
        for _ in range(restarts):  # independent searches from the same start: the best is kept
            result, n = anneal_stages(model, error_fn, np.repeat(start_pose[None], particles, axis=0), None,
                                      stages, layers, rng)
            evaluations += n
            tries.append(best_of_set(result, error_fn, limits))
        pose, pose_error = min(tries, key=lambda t: t[1])
        candidates.append((pose_error, heading, pose))
    error, heading, pose = min(candidates, key=lambda c: c[0])
    yaw = model.root_rotation[0]
    pose = pose.copy()
    pose[yaw] = (pose[yaw] + np.pi) % (2 * np.pi) - np.pi  # the heading in [-pi, pi)
    report = BootstrapReport(
        error=error,
        hull_centre=hull.centre,
        hull_voxels=len(hull.points),
        heading=heading,
        headings=tuple(headings),
        heading_errors=heading_errors,
        candidate_errors=tuple(c[0] for c in candidates),
        evaluations=evaluations,
        seconds=time.perf_counter() - start,
        settings={"particles": particles, "layers": layers, "n_headings": n_headings,
                  "keep_headings": keep_headings, "heading_particles": n_heading, "voxel_mm": voxel_mm,
                  "restarts": restarts,
                  "views": [c.name for c in cameras]},
    )
    return pose, report


__all__ = ["BootstrapReport", "SEARCH_STD", "anneal_stages", "best_of_set", "bootstrap_pose", "is_lying", "lying_starts",
           "search_std", "shoulder_axis_heading"]
