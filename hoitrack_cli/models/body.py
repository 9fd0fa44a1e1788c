"""The 40-parameter truncated-cone body of the CVPR paper (spec: ``specs/body40.yaml``).

Root axes at the zero pose: x forward, y to the subject's left, z up; the root is the midpoint of
the hip joints. At the zero pose the subject stands upright with the arms hanging at the sides,
palms facing the thighs. See the spec file for every parameter's meaning and sign.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..core.errors import ModelSpecError
from .kinematic import KinematicModel, build_model, forward_kinematics, load_spec

BODY40_SPEC_PATH = Path(__file__).with_name("specs") / "body40.yaml"


@lru_cache(maxsize=1)
def _body40_spec() -> dict:
    return load_spec(BODY40_SPEC_PATH)


def body_model(subject: dict | None = None) -> KinematicModel:
    """The body40 model, with optional subject dimensions.

    Parameters
    ----------
    subject : dict, optional
        ``{"scale": float, "lengths": {segment: mm}, "radii": {segment: [r0, r1]}}``, any subset;
        the form of ``capture.yaml``'s ``subject`` entry.
    """
    subject = dict(subject or {})
    unknown = set(subject) - {"scale", "lengths", "radii"}
    if unknown:
        raise ModelSpecError(f"subject: unknown key(s) {sorted(unknown)} (expected scale, lengths, radii)")
    for key in ("lengths", "radii"):
        if not isinstance(subject.get(key) or {}, dict):
            raise ModelSpecError(f"subject: {key} must be a mapping of segment names, got {subject[key]!r}")
    try:
        scale = float(subject.get("scale", 1.0))
    except (TypeError, ValueError):
        raise ModelSpecError(f"subject: scale must be a number, got {subject['scale']!r}") from None
    return build_model(_body40_spec(), scale=scale, lengths=subject.get("lengths"), radii=subject.get("radii"))


BODY40_PARAM_NAMES: tuple[str, ...] = body_model().param_names
"""The 40 parameter names in state order."""

BODY40_PART_NAMES: tuple[str, ...] = tuple(body_model().segment_names[j] for j in body_model().rendered)
"""The 15 rendered parts."""


def standing_height(model: KinematicModel) -> float:
    """Root height (mm) at which the zero pose stands with the soles on the ground plane."""
    zero = np.zeros((1, model.n_params))
    transforms = forward_kinematics(model, zero)[:, model.rendered]
    return -float(lowest_points(transforms, model.cones[model.rendered])[0])


def lowest_points(transforms: np.ndarray, cones: np.ndarray) -> np.ndarray:
    """The height (world z, mm) of the lowest point of every pose's parts, shape (P,).

    ``transforms`` (P, R, 4, 4) of the R parts ``cones`` (R, 4: ``z0, z1, r0, r1``). A cone's
    lowest point is the lower of its two end circles' lowest points: the axis end less the radius
    times the axis' horizontal extent.
    """
    axis_z = transforms[:, :, 2, 2]
    side = np.sqrt(np.maximum(0.0, 1.0 - axis_z**2))
    ends = [transforms[:, :, 2, 3] + axis_z * cones[:, k] - cones[:, 2 + k] * side for k in (0, 1)]
    return np.minimum(ends[0], ends[1]).min(axis=1)


def standing_pose(model: KinematicModel, position_xy=(0.0, 0.0), heading: float = 0.0) -> np.ndarray:
    """The zero pose standing on the ground at ``position_xy`` (mm), facing ``heading`` (rad from +x).

    Returns
    -------
    ndarray of shape (D,)
    """
    pose = np.zeros(model.n_params)
    pose[model.root_translation] = [position_xy[0], position_xy[1], standing_height(model)]
    pose[model.root_rotation[0]] = heading  # yaw is the first angle of the zyx root order
    return pose
