"""Local refinement of the annealed body estimate: a few Levenberg-Marquardt steps on the chamfer.

The annealed particle filter ends a frame at the weighted mean of its last layer: a sample
estimate, as good as the particles that happened to land near the optimum (Gall et al., IJCV
2010, follow the annealing with a local optimisation for that reason). Here the mean is refined by
a few damped Gauss-Newton steps (:func:`hoitrack_cli.tracking.optimise.levenberg_marquardt`) on
a smooth silhouette objective: the point distances of the chamfer term
(:func:`hoitrack_cli.tracking.chamfer.chamfer_residuals`) over all tracking views, every body
parameter free within the joint limits, the tracked stick (when rendered) held where the object
stage put it. ``1 - IoU`` is no use here: it is a step function of the pose at the pixel level.

Forward differences need a step large enough to see the distance map's slope rather than its
pixel steps: :data:`TRANSLATION_STEP_MM` for the root position, :data:`ANGLE_STEP_RAD` for every
angle (about 0.2 px at 3 m with a 500 px focal length, for a 0.5 m limb).

Acceptance is the tracker's business (:class:`hoitrack_cli.tracking.tracker.HumanFilter`): the refined
pose must not raise the filter's own error and must keep a held hand at the stick (Eq. 6).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core.camera import Camera
from ..models.kinematic import forward_kinematics
from .chamfer import DEFAULT_SAMPLES, ChamferView, chamfer_residuals
from .optimise import LMResult, levenberg_marquardt

TRANSLATION_STEP_MM = 1.0
ANGLE_STEP_RAD = 2e-3


def refine_body_pose(
    model,
    cameras: Sequence[Camera],
    views: Sequence[ChamferView],
    pose: np.ndarray,
    steps: int,
    stick: tuple[np.ndarray, np.ndarray] | None = None,
    samples: int = DEFAULT_SAMPLES,
) -> LMResult:
    """At most ``steps`` Levenberg-Marquardt Jacobians on the chamfer residuals from ``pose``.

    Parameters
    ----------
    model : KinematicModel
    cameras : sequence of C cameras
    views : sequence of C ChamferView
        The tracking views' observed silhouettes (:func:`hoitrack_cli.tracking.chamfer.chamfer_views`).
    pose : ndarray of shape (D,)
        The start (the annealed estimate), clipped into the joint limits.
    steps : int
        >= 1.
    stick : (matrix (4, 4), cones (1, 4)), optional
        The tracked stick, rendered with the body and held fixed.
    samples : int
        Outline samples per part side.

    Returns
    -------
    LMResult
        ``x`` the refined pose (D,), ``cost`` its sum of squared residuals.
    """
    if int(steps) < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (model.n_params,) or not np.isfinite(pose).all():
        raise ValueError(f"pose must be {model.n_params} finite values, got shape {pose.shape}")
    rendered = model.rendered
    cones = model.cones[rendered]
    if stick is not None:
        cones = np.concatenate([cones, stick[1]])

    def residuals(poses: np.ndarray) -> np.ndarray:
        transforms = forward_kinematics(model, poses)[:, rendered]
        if stick is not None:
            stick_part = np.broadcast_to(stick[0], (transforms.shape[0], 1, 4, 4))
            transforms = np.concatenate([transforms, stick_part], axis=1)
        return chamfer_residuals(cameras, views, np.ascontiguousarray(transforms), cones, samples)

    lower, upper = model.limits[:, 0], model.limits[:, 1]
    step = np.full(model.n_params, ANGLE_STEP_RAD)
    step[model.root_translation] = TRANSLATION_STEP_MM
    return levenberg_marquardt(residuals, np.clip(pose, lower, upper), np.arange(model.n_params), lower, upper,
                               int(steps), step=step)
