"""The silhouette-boundary chamfer term (hoitrack_cli.tracking.chamfer) and its hook in the human error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import make_camera, segment_transform

from hoitrack_cli.core.errors import ConfigError
from hoitrack_cli.io.capture import Capture
from hoitrack_cli.io.config import load_config
from hoitrack_cli.io.results import read_groundtruth
from hoitrack_cli.models.body import body_model
from hoitrack_cli.models.kinematic import forward_kinematics
from hoitrack_cli.render.spans import ObservedMask, render_masks
from hoitrack_cli.tracking.chamfer import (
    OBSERVED_TRUNCATION_PX,
    ChamferView,
    bilinear_sample,
    chamfer_terms,
    distances_to_parts,
    mask_from_observed,
    view_distances,
)
from hoitrack_cli.tracking.likelihood import silhouette_errors
from hoitrack_cli.tracking.tracker import HumanSettings, human_error_function

ROOT = Path(__file__).resolve().parents[1]
MODEL = body_model()

# A cylinder 1200 mm long, radius 40 mm, 3 m in front of a 600 px camera, seen sideways: 240 x 16 px.
CAMERA = make_camera((400, 300), 600.0, [0.0, -3000.0, 0.0], [0.0, 0.0, 0.0])
CYLINDER_T, CYLINDER_LENGTH = segment_transform([-600.0, 0.0, 0.0], [600.0, 0.0, 0.0])
CYLINDER = np.array([[0.0, CYLINDER_LENGTH, 40.0, 40.0]])
MM_PER_PX = 3000.0 / 600.0


def _cylinder_shifted(d_px: float) -> np.ndarray:
    """The cylinder's transform moved ``d_px`` image pixels up (world +z at 3 m), shape (1, 1, 4, 4)."""
    T = CYLINDER_T.copy()
    T[2, 3] += d_px * MM_PER_PX
    return T[None, None]


def test_a_sideways_shift_of_d_pixels_costs_about_d_and_the_true_silhouette_nothing():
    # Shifted d px across its axis (less than its 16 px width), half of the cylinder's outline lies
    # d px outside the silhouette: model -> observed = d / 2. Half of the observed edge (pixel
    # centres, half a pixel inside the outline) lies d - 1/2 px from the model, cut off at
    # OBSERVED_TRUNCATION_PX: observed -> model = (min(d, cut + 1/2) - 1/2) / 2. Up to the cut the
    # two add up to about d. The ends (16 of 240 px) and the pixel grid bound the rest.
    mask = render_masks(CAMERA, CYLINDER_T[None, None], CYLINDER)[0]
    view = ChamferView.from_mask(mask)
    for d in (0.0, 1.0, 2.0, 3.0, 5.0, 10.0):
        to_observed, to_model = view_distances(CAMERA, view, _cylinder_shifted(d), CYLINDER)
        assert np.mean(to_observed) == pytest.approx(d / 2, abs=0.1), d
        expected = max(min(d, OBSERVED_TRUNCATION_PX + 0.5) - 0.5, 0.0) / 2
        assert np.mean(to_model) == pytest.approx(expected, abs=0.1), d
        if d <= OBSERVED_TRUNCATION_PX:
            assert np.mean(to_observed) + np.mean(to_model) == pytest.approx(d, abs=0.35), d
    term = chamfer_terms([CAMERA], [view], _cylinder_shifted(2.0), CYLINDER)
    assert term.shape == (1, 1)
    assert term[0, 0] == pytest.approx(1.73 / np.sqrt(mask.sum()), rel=0.05)  # pixels over sqrt(|D|)


def test_a_noise_blob_far_from_the_model_costs_at_most_the_cut_off():
    # Shadows and segmentation specks: edge points of a blob 60 px from the cylinder count at most
    # OBSERVED_TRUNCATION_PX each, so they cannot drag the model towards them from afar.
    mask = render_masks(CAMERA, CYLINDER_T[None, None], CYLINDER)[0]
    noisy = mask.copy()
    noisy[60:66, 195:201] = True  # 6 x 6 px, ~85 px above the cylinder's axis
    to_observed, to_model = view_distances(CAMERA, ChamferView.from_mask(noisy, 10_000), CYLINDER_T[None, None],
                                           CYLINDER)
    assert to_model.max() == pytest.approx(OBSERVED_TRUNCATION_PX)
    clean_observed, clean_model = view_distances(CAMERA, ChamferView.from_mask(mask, 10_000), CYLINDER_T[None, None],
                                                 CYLINDER)
    assert clean_model.max() < 1.0 and np.array_equal(to_observed, clean_observed)  # outside the model: no effect


def test_distances_to_parts_match_a_brute_force_capsule_distance():
    # An independent oracle: sampled points of each capsule (its axis segment thickened by the
    # interpolated radius), the nearest over all parts, 0 inside. The kernel's pruning of parts
    # that cannot be nearer must not change the minimum.
    rng = np.random.default_rng(3)
    P, R, Q = 4, 6, 50
    a = rng.uniform(0, 200, (P, R, 2))
    direction = rng.uniform(0, 2 * np.pi, (P, R))
    b = a + rng.uniform(20, 80, (P, R))[..., None] * np.stack([np.cos(direction), np.sin(direction)], axis=-1)
    ra = rng.uniform(2, 12, (P, R))
    rb = ra + rng.uniform(-2, 2, (P, R))  # body parts taper little: slope <= 0.1
    centres = np.stack([a, b], axis=2)
    radii = np.stack([ra, rb], axis=2)
    points = rng.uniform(-20, 220, (Q, 2))
    got = distances_to_parts(points, centres, radii)
    t = np.linspace(0.0, 1.0, 4001)
    axis = a[..., None, :] + t[:, None] * (b - a)[..., None, :]  # (P, R, T, 2)
    radius = ra[..., None] + t * (rb - ra)[..., None]
    # The kernel measures at the foot of the perpendicular on the axis; the exact distance to the
    # union of discs is the dense minimum below. For a radius slope s they differ by about
    # r s^2 / 2 (< 0.06 px here), the dense sampling by < 0.01 px.
    dense = np.linalg.norm(points[None, None, None] - axis[:, :, :, None], axis=-1) - radius[..., None]
    expected = np.maximum(dense.min(axis=2).min(axis=1), 0.0)
    assert np.all(got >= expected - 1e-6)  # never nearer than some point of a capsule
    assert np.allclose(got, expected, atol=0.1)
    # a plain case: a capsule from (0, 0) to (10, 0) of radius 2
    one = distances_to_parts(np.array([[5.0, 5.0], [15.0, 0.0], [5.0, 1.0]]),
                             np.array([[[[0.0, 0.0], [10.0, 0.0]]]]), np.array([[[2.0, 2.0]]]))
    assert np.allclose(one, [[3.0, 3.0, 0.0]])


def test_bilinear_sample_is_exact_on_an_affine_image_and_nan_for_missing_points():
    v, u = np.mgrid[0:30, 0:40].astype(np.float64)
    image = 2.0 * u + 3.0 * v + 1.0
    points = np.random.default_rng(0).uniform([0, 0], [38.9, 28.9], (200, 2))
    assert np.allclose(bilinear_sample(image, points), 2.0 * points[:, 0] + 3.0 * points[:, 1] + 1.0)
    assert np.isnan(bilinear_sample(image, np.array([[np.nan, 3.0]]))).all()
    assert bilinear_sample(image, np.array([[-5.0, 0.0]]))[0] == pytest.approx(1.0)  # clipped into the image


def test_mask_round_trips_through_observed_mask_and_an_empty_view_contributes_nothing():
    mask = render_masks(CAMERA, CYLINDER_T[None, None], CYLINDER)[0]
    assert np.array_equal(mask_from_observed(ObservedMask.from_mask(mask)), mask)
    empty = ChamferView.from_mask(np.zeros_like(mask))
    assert empty.distance is None
    assert chamfer_terms([CAMERA], [empty], _cylinder_shifted(5.0), CYLINDER)[0, 0] == 0.0


# --- on the body, 8 views -------------------------------------------------------------------------


def _body_frame():
    capture = Capture.open(ROOT / "sample_data" / "walk_stick")
    pose = read_groundtruth(ROOT / "sample_data" / "walk_stick" / "groundtruth.h5").human_pose[20]
    cameras = [capture.camera(f"cam{i}") for i in range(8)]
    transforms = forward_kinematics(MODEL, pose[None])[:, MODEL.rendered]
    observed = [ObservedMask.from_mask(render_masks(c, transforms, MODEL.cones[MODEL.rendered])[0]) for c in cameras]
    return pose, cameras, observed


def test_the_chamfer_term_keeps_a_slope_where_iou_is_flat():
    # The left arm swung out by 30 and by 60 degrees: by 30 it has mostly left its silhouette, and
    # 1 - IoU barely moves from there (measured: 0.121 -> 0.133); the chamfer term, which still
    # sees how far off the arm is, grows by more than twice as much (0.038 -> 0.067 at weight 1:
    # 2.4 times).
    pose, cameras, observed = _body_frame()
    iou_only = human_error_function(MODEL, cameras, observed)
    with_chamfer = human_error_function(MODEL, cameras, observed, chamfer_weight=1.0)
    index = MODEL.param_names.index("l_shoulder_abd")
    errors = {}
    for degrees in (0, 30, 60):
        p = pose.copy()
        p[index] += np.radians(degrees)
        particle = np.concatenate([p, [np.nan, np.nan]])[None]
        errors[degrees] = (float(iou_only(particle)[0]), float(with_chamfer(particle)[0] - iou_only(particle)[0]))
    assert errors[0][0] == 0.0 and errors[0][1] < 0.005  # the true pose: sub-pixel outline error only
    iou_gain = errors[60][0] - errors[30][0]
    chamfer_gain = errors[60][1] - errors[30][1]
    assert chamfer_gain > 2.0 * iou_gain > 0.0


def test_weight_zero_is_eq3_alone_bit_for_bit():
    pose, cameras, observed = _body_frame()
    particles = np.concatenate([pose[None] + np.random.default_rng(1).normal(0, 0.05, (20, 40)),
                                np.full((20, 2), np.nan)], axis=1)
    transforms = np.ascontiguousarray(forward_kinematics(MODEL, particles[:, :40])[:, MODEL.rendered])
    reference = silhouette_errors(cameras, observed, transforms, MODEL.cones[MODEL.rendered]).mean(axis=1)
    assert np.array_equal(human_error_function(MODEL, cameras, observed, chamfer_weight=0.0)(particles), reference)
    assert not np.array_equal(human_error_function(MODEL, cameras, observed, chamfer_weight=1.0)(particles), reference)


def test_bad_weights_are_refused_with_the_key_named(tmp_path: Path):
    with pytest.raises(ValueError, match="chamfer_weight"):
        HumanSettings(chamfer_weight=-1.0)
    with pytest.raises(ValueError, match="refine_steps"):
        HumanSettings(refine_steps=-1)
    path = tmp_path / "r.yaml"
    path.write_text(yaml.safe_dump({"capture": "c", "human": {"chamfer_weight": -0.5}}))
    with pytest.raises(ConfigError, match="human.*chamfer_weight"):
        load_config(path)
    path.write_text(yaml.safe_dump({"capture": "c", "human": {"refine": {"steps": -2}}}))
    with pytest.raises(ConfigError, match="human.refine.*steps"):
        load_config(path)
    cfg = load_config(path.parent / _write(path, {"capture": "c", "human": {"chamfer_weight": 1.5,
                                                                            "refine": {"steps": 4}}}))
    assert (cfg.human.chamfer_weight, cfg.human.refine.steps) == (1.5, 4)


def _write(path: Path, data: dict) -> str:
    path.write_text(yaml.safe_dump(data))
    return path.name
