"""Tests of hoitrack_cli.io.masks and hoitrack_cli.cli.masks: masks from images and video.

The end-to-end tests run on ``tests/rgb_capture.py``'s rendered frames of the grasp sample
(3 views x 6 frames, 406x306): textured floor and wall, shaded subject, red stick, soft floor
shadow, blur and sensor noise. Their true masks are exact (ray cast), so IoU is measured against
the truth, not against another segmentation.
"""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import typer
import yaml
from rgb_capture import (render_scene, render_static_scene, video_codec, write_image_capture, write_video,
                         write_video_capture)
from typer.testing import CliRunner

from hoitrack_cli.cli.masks import masks_command
from hoitrack_cli.core.errors import CaptureError, ConfigError
from hoitrack_cli.io.capture import Capture, read_mask
from hoitrack_cli.io.masks import (
    ColourRange,
    MaskSettings,
    clean_mask,
    clip_background,
    colour_mask,
    extract_masks,
    filter_components,
    hue_in_range,
    load_mask_settings,
    median_background,
    settings_from_dict,
    silhouette_from_foreground,
    subtract_background,
)

# The stick's colour (hue ~10 degrees, saturation ~0.85); skin (hue ~25, saturation ~0.4) and the
# beige floor (saturation < 0.2) stay out. The range wraps through 0 on purpose.
RED = (ColourRange(hue_deg=(340.0, 25.0), saturation=(0.55, 1.0), value=(0.2, 1.0)),)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def pooled_iou(pairs) -> float:
    """Sum of intersections over sum of unions: a small object's frames weigh by their size."""
    inter = sum(int(np.logical_and(a, b).sum()) for a, b in pairs)
    union = sum(int(np.logical_or(a, b).sum()) for a, b in pairs)
    return inter / union


@pytest.fixture(scope="module")
def scene():
    return render_scene()


@pytest.fixture
def image_capture(tmp_path, scene):
    return write_image_capture(tmp_path / "cap", scene)


def silhouette_ious(root, scene) -> np.ndarray:
    capture = Capture.open(root)
    return np.array([[iou(capture.silhouette(v, f), scene.silhouettes[v][f]) for f in range(scene.n_frames)]
                     for v in scene.views])


# --------------------------------------------------------------------------------------------
# End to end: IoU against the truth
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_plate_method_recovers_silhouettes_from_image_files(tmp_path, scene, suffix):
    root = write_image_capture(tmp_path / "cap", scene, suffix=suffix)
    report = extract_masks(root, MaskSettings(method="plate", object_colours=RED))
    assert report.frame_count == scene.n_frames and [v.view for v in report.views] == scene.views
    assert all(v.background.startswith("plate ") for v in report.views)
    ious = silhouette_ious(root, scene)
    # The requirement, for every view and frame (measured: PNG min 0.976, mean 0.980; JPEG
    # q95 min 0.956, mean 0.966; the misses are the blurred one-pixel boundary and the closing's
    # concave corners).
    assert ious.min() >= 0.9, ious.round(3)


def test_plate_method_treats_the_floor_shadow_as_background(image_capture, scene):
    extract_masks(image_capture, MaskSettings())
    capture = Capture.open(image_capture)
    flagged = [capture.silhouette(v, f)[scene.shadows[v][f]].mean() for v in scene.views for f in range(scene.n_frames)]
    # Shadow pixels (darkened to 55-85 %, not adjacent to the subject) that end up in the
    # silhouette: only where the closing rounds a corner next to the feet (measured <= 1 %).
    assert max(flagged) < 0.05, np.round(flagged, 3)
    # Without the shadow test (shadows no darker than 99 %) the same pixels are foreground.
    extract_masks(image_capture, MaskSettings(shadow_ratio=0.99), overwrite=True)
    capture = Capture.open(image_capture)
    flagged = [capture.silhouette(v, f)[scene.shadows[v][f]].mean() for v in scene.views for f in range(scene.n_frames)]
    assert np.mean(flagged) > 0.3


def test_object_masks_from_colour_thresholds(image_capture, scene):
    extract_masks(image_capture, MaskSettings(object_colours=RED))
    capture = Capture.open(image_capture)
    assert capture.has_object_masks
    pairs = [(capture.object_mask(v, f), scene.objects[v][f]) for v in scene.views for f in range(scene.n_frames)]
    # The stick is 2-3 pixels wide (27-367 visible pixels per view and frame), so a one-pixel
    # boundary error costs a lot of IoU: measured pooled 0.953 (per view 0.966, 0.963, 0.824),
    # worst frame 0.71; required 0.85 pooled, 0.6 per frame. (JPEG/MJPG chroma subsampling bleeds
    # the thin stick's colour: pooled 0.77 / 0.72 there, see the video test.)
    assert pooled_iou(pairs) >= 0.85
    assert min(iou(a, b) for a, b in pairs) >= 0.6


@pytest.mark.parametrize("method", ["mog2", "knn"])
def test_opencv_subtractor_on_video(tmp_path, scene, method):
    codec = video_codec()
    if codec is None:
        pytest.skip("the installed OpenCV writes neither MJPG .avi nor mp4v .mp4")
    root = write_video_capture(tmp_path / "cap", scene, codec)
    report = extract_masks(root, MaskSettings(method=method, object_colours=RED))
    assert all(v.background.startswith("warm-up on 8 frames of") for v in report.views)
    ious = silhouette_ious(root, scene)
    # Every view and frame (measured MJPG: mog2 min 0.938, mean 0.958; knn min 0.935, mean 0.953;
    # the misses are the compression's colour bleed around the stick).
    assert ious.min() >= 0.9, ious.round(3)
    capture = Capture.open(root)
    pairs = [(capture.object_mask(v, f), scene.objects[v][f]) for v in scene.views for f in range(scene.n_frames)]
    assert pooled_iou(pairs) >= 0.6  # measured 0.72 on MJPG: chroma subsampling of a 2-3 px stick
    flagged = [capture.silhouette(v, f)[scene.shadows[v][f]].mean() for v in scene.views for f in range(scene.n_frames)]
    assert max(flagged) < 0.05  # shadows (label 127) count as background


def test_mog2_warm_up_from_the_plate(tmp_path, scene):
    codec = video_codec()
    if codec is None:
        pytest.skip("the installed OpenCV writes neither MJPG .avi nor mp4v .mp4")
    root = write_video_capture(tmp_path / "cap", scene, codec, background_clip=False)
    for view in scene.views:
        (root / view).mkdir()
        assert cv2.imwrite(str(root / view / "background.png"), scene.plates[view])
    report = extract_masks(root, MaskSettings(method="mog2"))
    assert all(v.background.startswith("warm-up on plate") for v in report.views)
    # The plate is uncompressed while the video is not, so compression artefacts all read as
    # change: a looser bound (measured mean 0.908, min 0.878).
    assert silhouette_ious(root, scene).mean() >= 0.85


def test_components_filter_removes_speckle_and_a_false_positive_blob(tmp_path, scene):
    rng = np.random.default_rng(1)
    frames = {v: scene.frames[v].copy() for v in scene.views}
    blob = (slice(280, 292), slice(20, 32))  # a 12x12 bag on the floor, far from the person
    for v in scene.views:
        for image in frames[v]:
            impulses = rng.random(image.shape[:2]) < 0.002  # salt-and-pepper: 0.2 % of the pixels
            image[impulses] = rng.integers(0, 256, (int(impulses.sum()), 3))
            image[blob] = (200, 40, 160)
    dirty = type(scene)(**{**scene.__dict__, "frames": frames})
    for v in scene.views:
        assert not scene.silhouettes[v][:, blob[0], blob[1]].any()
    root = write_image_capture(tmp_path / "cap", dirty)
    extract_masks(root, MaskSettings(min_component_fraction=0.0, min_component_px=0))
    before = silhouette_ious(root, scene)
    extract_masks(root, MaskSettings(), overwrite=True)
    after = silhouette_ious(root, scene)
    capture = Capture.open(root)
    assert not any(capture.silhouette(v, f)[blob].any() for v in scene.views for f in range(scene.n_frames))
    # ~250 impulse pixels and the blob cost ~10 % of IoU before (measured min 0.847, mean 0.880),
    # nothing after (measured min 0.975, mean 0.978: as on clean frames).
    assert after.min() >= 0.9
    assert after.mean() >= before.mean() + 0.05, (before.mean(), after.mean())


def test_median_background_when_there_is_no_plate(tmp_path, scene):
    root = write_image_capture(tmp_path / "cap", scene, plate=False)
    report = extract_masks(root, MaskSettings(method="plate", plate_frames=4))
    assert all(v.background == "median of 4 frames" and v.method == "plate" for v in report.views)
    Capture.open(root)  # the masks are valid; how good depends on the subject moving (documented)


# --------------------------------------------------------------------------------------------
# A subject who never leaves: the background from the clip (method clip, auto's default)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def static_scene():
    return render_static_scene()  # 4 views x 20 frames; trunk and head never move


def test_clip_background_when_the_subject_never_leaves(tmp_path, static_scene):
    scene = static_scene
    root = write_image_capture(tmp_path / "cap", scene, plate=False)
    report = extract_masks(root)  # the defaults: auto -> clip, as no view has a plate
    assert [v.method for v in report.views] == ["clip"] * 4
    capture = Capture.open(root)
    pooled = []
    for view in report.views:
        pairs = [(capture.silhouette(view.view, f), scene.silhouettes[view.view][f]) for f in range(scene.n_frames)]
        pooled.append(pooled_iou(pairs))
        # The issue asks 0.95 per view. Measured pooled IoU: cam0 0.960, cam2 0.968, cam4 0.981,
        # cam6 0.978 (before issue 19's fix: 0.953, 0.944, 0.977, 0.973; cam2's loss was a false
        # region between the legs that hid itself from the estimate; clip_hidden_factor 1: cam0 0.936).
        assert pooled[-1] >= 0.95, (view.view, pooled[-1])
        assert min(iou(a, b) for a, b in pairs) >= 0.85, view.view
        # Never seen: the pixels under the subject in every frame, grown by the dilation of the
        # masks (5 px kernel), so between the truth and three times it (measured 1.3-1.7 x).
        truth = scene.silhouettes[view.view].all(axis=0).mean()
        assert truth <= view.never_seen_fraction <= 3 * truth, (view.view, view.never_seen_fraction, truth)
    assert np.mean(pooled) >= 0.96, pooled  # measured 0.972 (0.962 before issue 19's fix)
    assert report.to_dict()["views"][0]["never_seen_fraction"] == report.views[0].never_seen_fraction
    # The defect reported: the median of the sequence bakes the still trunk into the background
    # (measured pooled IoU 0.14-0.25).
    extract_masks(root, MaskSettings(method="plate"), overwrite=True)
    capture = Capture.open(root)
    for view in scene.views:
        pairs = [(capture.silhouette(view, f), scene.silhouettes[view][f]) for f in range(scene.n_frames)]
        assert pooled_iou(pairs) < 0.5, view


def test_auto_uses_the_plate_when_there_is_one(image_capture):
    report = extract_masks(image_capture, views=["cam0"])
    assert report.views[0].method == "plate" and report.views[0].background.startswith("plate ")
    assert report.views[0].never_seen_fraction is None


def test_clip_background_recovers_an_analytic_scene():
    # A smooth background (a linear ramp: inpainting from the surroundings reproduces it to a few
    # grey levels), a still block the colour of nothing around it (never uncovered) and a bar that
    # sweeps across the picture (every pixel it covers is uncovered in most frames).
    h, w, n = 60, 80, 16
    ramp = np.linspace(80.0, 160.0, w)[None, :, None] * np.ones((h, 1, 3))
    truth = np.clip(ramp + np.array([0.0, 10.0, 20.0]), 0, 255).astype(np.uint8)
    frames = np.repeat(truth[None], n, axis=0)
    frames[:, 20:40, 30:46] = (40, 160, 40)             # the still trunk: 20 x 16 px
    for i in range(n):
        frames[i, 35:42, 5 * i:5 * i + 4] = (200, 30, 30)  # the moving limb, 7 x 4 px
    background, never = clip_background(frames, MaskSettings(min_component_px=0))
    block = np.zeros((h, w), bool)
    block[20:40, 30:46] = True
    grown = cv2.dilate(block.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert never[block].all() and not never[~grown].any()  # never seen: the block, grown by the dilation
    error = np.abs(background.astype(float) - truth).max(axis=2)
    assert error[~never].max() <= 1.0  # seen pixels: their median, exact (no noise here)
    # Inpainted pixels: a smooth guess of the ramp; measured max error 9 grey levels (Telea's
    # weighting is not linear interpolation), far below the 30-level threshold.
    assert error[never].max() <= 10.0
    median = median_background(frames)
    assert np.abs(median[block].astype(float) - (40, 160, 40)).max() == 0  # the defect clip_background fixes


def test_clip_background_sees_a_patch_the_inpainting_misses():
    # The scene of the analytic test plus a brighter floor patch (+30 per channel: 52 grey levels
    # from the ramp, between threshold 30 and 2 x 30) just below the limb's sweep, inside the first
    # inpainted region and never covered. Inpainting guesses the ramp there, so the patch reads as
    # foreground at the threshold in every frame; if that hid it, it would never be seen again
    # and stay false foreground (the self-sustaining region of the static clip, issue 19).
    h, w, n = 60, 80, 16
    ramp = np.linspace(80.0, 160.0, w)[None, :, None] * np.ones((h, 1, 3)) + np.array([0.0, 10.0, 20.0])
    patch = np.zeros((h, w), bool)
    patch[42:46, 10:30] = True
    truth = np.clip(ramp + 30.0 * patch[..., None], 0, 255).astype(np.uint8)
    frames = np.repeat(truth[None], n, axis=0)
    frames[:, 20:40, 30:46] = (40, 160, 40)
    for i in range(n):
        frames[i, 35:42, 5 * i:5 * i + 4] = (200, 30, 30)
    for factor, patch_seen in ((2.0, True), (1.0, False)):  # the default; the masks' own threshold
        settings = MaskSettings(min_component_px=0, clip_hidden_factor=factor)
        background, never = clip_background(frames, settings)
        error = np.abs(background.astype(float) - truth).max(axis=2)
        false = sum(int((silhouette_from_foreground(subtract_background(f, background), settings) & patch).sum())
                    for f in frames)
        assert never[20:40, 30:46].all()  # the still block is found either way
        if patch_seen:
            assert not never[patch].any() and error[patch].max() <= 1.0 and false == 0
        else:  # measured: the whole patch never seen, 31 grey levels off, false in all 16 frames
            assert never[patch].all() and error[patch].min() >= 20.0 and false == n * patch.sum()
    with pytest.raises(ValueError, match="clip_hidden_factor"):
        MaskSettings(clip_hidden_factor=0.5)


# --------------------------------------------------------------------------------------------
# Pure functions
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "hue, inside",
    [(340.0, True), (350.0, True), (359.9, True), (0.0, True), (10.0, True), (20.0, True), (360.0, True),
     (20.1, False), (30.0, False), (180.0, False), (339.9, False), (-5.0, True), (725.0, True), (750.0, False)],
)
def test_hue_range_wraps_through_zero(hue, inside):
    assert bool(hue_in_range(np.array([hue]), 340.0, 20.0)[0]) is inside


def test_hue_range_without_wrap_and_full_circle():
    hues = np.array([0.0, 59.0, 60.0, 120.0, 180.0, 181.0, 359.0])
    assert hue_in_range(hues, 60.0, 180.0).tolist() == [False, False, True, True, True, False, False]
    assert hue_in_range(hues, 0.0, 360.0).all()


def test_colour_mask_with_wrapping_range():
    # BGR pixels: red (hue 0), magenta-red (hue ~350), orange (~30), pale red (low saturation),
    # dark red (value 0.1).
    image = np.array([[[0, 0, 255], [40, 0, 230], [0, 128, 255], [200, 200, 255], [0, 0, 25]]], dtype=np.uint8)
    mask = colour_mask(image, (ColourRange((340.0, 20.0), (0.5, 1.0), (0.2, 1.0)),))
    assert mask.tolist() == [[True, True, False, False, False]]
    assert not colour_mask(image, ()).any()


def test_filter_components():
    mask = np.zeros((40, 40), dtype=bool)
    mask[2:12, 2:12] = True      # 100 px
    mask[20:25, 20:30] = True    # 50 px
    mask[35:37, 35:37] = True    # 4 px
    mask[30, 5] = mask[31, 6] = True  # 2 px, diagonal: one 8-connected component
    assert filter_components(mask).sum() == mask.sum()
    assert filter_components(mask, max_components=1).sum() == 100
    assert filter_components(mask, max_components=2).sum() == 150
    assert filter_components(mask, min_fraction=0.3).sum() == 150
    assert filter_components(mask, min_area_px=3).sum() == 154
    assert filter_components(mask, min_area_px=2).sum() == 156  # the diagonal pair counts as one
    assert not filter_components(np.zeros((5, 5), bool)).any()
    with pytest.raises(ValueError, match="max_components"):
        filter_components(mask, max_components=0)


def test_clean_mask_removes_specks_and_fills_holes():
    mask = np.zeros((30, 30), dtype=bool)
    mask[5:25, 5:25] = True
    mask[15, 15] = False   # a one-pixel hole
    mask[1, 28] = True     # a one-pixel speck
    cleaned = clean_mask(mask, open_px=3, close_px=3)
    assert cleaned[15, 15] and not cleaned[1, 28]
    assert cleaned[5:25, 5:25].sum() >= 20 * 20 - 4  # the square keeps its body (corners may round)
    with pytest.raises(ValueError, match="odd"):
        clean_mask(mask, open_px=2)


def test_subtract_background_shadow_test():
    background = np.full((4, 5, 3), (120.0, 140.0, 160.0))
    frame = background.copy()
    frame[0, 0] *= 0.6                  # a shadow: same colour, 60 % brightness
    frame[0, 1] *= 0.3                  # darker than any shadow (shadow_ratio 0.5)
    frame[0, 2] = (160.0, 140.0, 120.0)  # another colour, same brightness
    frame[0, 3] *= 1.5                  # brighter: no shadow brightens
    frame[0, 4] += 10.0                 # below the threshold
    fg = subtract_background(frame, background, blur_px=0.0)
    assert fg[0].tolist() == [False, True, True, True, False]
    assert not fg[1:].any()


def test_median_background_ignores_a_moving_blob():
    rng = np.random.default_rng(0)
    background = rng.integers(0, 256, (20, 30, 3)).astype(np.uint8)
    frames = np.repeat(background[None], 5, axis=0)
    for i in range(5):
        frames[i, :, 6 * i:6 * i + 6] = 255  # the blob is at each pixel in one frame of five
    assert np.array_equal(median_background(frames), background)


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


def test_settings_from_yaml_mapping():
    data = yaml.safe_load("""
        method: mog2
        close_px: 5
        max_components: 2
        object_colours:
          - {hue_deg: [340, 20], saturation: [0.5, 1]}
    """)
    settings = settings_from_dict(data)
    assert settings.method == "mog2" and settings.close_px == 5 and settings.max_components == 2
    assert settings.object_colours == (ColourRange((340.0, 20.0), (0.5, 1.0), (0.0, 1.0)),)
    assert settings_from_dict({}) == MaskSettings()


@pytest.mark.parametrize(
    "data, words",
    [
        ({"treshold": 20}, ["treshold", "unknown key", "threshold"]),
        ({"object_colours": [{"hue": [0, 10]}]}, ["object_colours", "hue", "unknown key"]),
        ({"object_colours": [{"hue_deg": [0, 400]}]}, ["hue_deg", "[0, 360]"]),
        ({"method": "grabcut"}, ["method", "plate"]),
        ({"open_px": 4}, ["open_px", "odd"]),
        ({"shadow_ratio": 1.5}, ["shadow_ratio"]),
        ({"clip_dilate_px": 4}, ["clip_dilate_px", "odd"]),
        ({"clip_frames": 0}, ["clip_frames", "> 0"]),
    ],
)
def test_bad_settings_name_the_key(data, words):
    with pytest.raises(ConfigError) as info:
        settings_from_dict(data, source="masks.yaml")
    for word in ["masks.yaml"] + words:
        assert word in str(info.value)


def test_load_settings_from_a_masks_section(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("capture: somewhere\nmasks:\n  threshold: 25\n  nonsense: 1\n")
    with pytest.raises(ConfigError, match="masks.*nonsense"):
        load_mask_settings(path)
    path.write_text("capture: somewhere\nmasks:\n  threshold: 25\n")
    assert load_mask_settings(path).threshold == 25.0


# --------------------------------------------------------------------------------------------
# Files: errors, overwrite, atomic writes
# --------------------------------------------------------------------------------------------


def test_refuses_to_overwrite_unless_asked(image_capture):
    extract_masks(image_capture, MaskSettings(), views=["cam0"])
    with pytest.raises(CaptureError, match="cam0.*already has 6 silhouette masks.*overwrite"):
        extract_masks(image_capture, MaskSettings(), views=["cam0"])
    extract_masks(image_capture, MaskSettings(), views=["cam0"], overwrite=True)


def test_overwrite_removes_masks_of_frames_that_no_longer_exist(image_capture):
    extract_masks(image_capture, MaskSettings())
    for view in ("cam0", "cam3", "cam6"):
        (image_capture / view / "frames" / "000005.png").unlink()
    extract_masks(image_capture, MaskSettings(), overwrite=True)
    assert Capture.open(image_capture).frame_count == 5


def test_no_temporary_files_are_left_and_masks_are_whole(image_capture):
    (image_capture / "cam3" / "frames" / "000004.png").write_bytes(b"not a png")
    with pytest.raises(CaptureError) as info:
        extract_masks(image_capture, MaskSettings())
    message = str(info.value)
    assert "000004.png" in message and "view cam3, frame 4" in message and "decoded" in message
    for folder in image_capture.glob("*/silhouette"):
        names = sorted(p.name for p in folder.iterdir())
        assert not [n for n in names if n.startswith(".")], names
        for name in names:
            read_mask(folder / name, (406, 306))  # every file written is a whole PNG


def test_missing_frame_names_view_and_frame(image_capture):
    (image_capture / "cam3" / "frames" / "000002.png").unlink()
    with pytest.raises(CaptureError, match=r"view cam3, frame 2 is missing"):
        extract_masks(image_capture)
    assert not (image_capture / "cam0" / "silhouette").exists()  # nothing written before the check


def test_frame_count_mismatch_between_views(image_capture):
    for frame in (4, 5):
        (image_capture / "cam6" / "frames" / f"{frame:06d}.png").unlink()
    with pytest.raises(CaptureError, match=r"different frame counts \(cam0: 6, cam3: 6, cam6: 4\)"):
        extract_masks(image_capture)


def test_image_size_disagreeing_with_calibration(image_capture):
    path = image_capture / "cam3" / "frames" / "000000.png"
    cv2.imwrite(str(path), np.zeros((300, 400, 3), np.uint8))
    with pytest.raises(CaptureError) as info:
        extract_masks(image_capture)
    assert str(path) in str(info.value)
    assert "view cam3, frame 0: image is 400x300, calibration.yaml says 406x306" in str(info.value)
    assert not (image_capture / "cam0" / "silhouette").exists()


def test_view_without_frames_or_video(image_capture):
    shutil.rmtree(image_capture / "cam6" / "frames")
    with pytest.raises(CaptureError, match=r"view cam6 has no frames/ folder and no video \(cam6.mp4 or cam6.avi\)"):
        extract_masks(image_capture)


def test_unknown_view(image_capture):
    with pytest.raises(CaptureError, match=r"view\(s\) cam9 not in calibration.yaml"):
        extract_masks(image_capture, views=["cam0", "cam9"])


def test_unreadable_video_names_the_file_and_view(tmp_path, scene):
    root = write_image_capture(tmp_path / "cap", scene)
    shutil.rmtree(root / "cam3" / "frames")
    (root / "cam3.mp4").write_bytes(b"\x00" * 1000)
    with pytest.raises(CaptureError, match=r"cam3.mp4: view cam3: cannot open the video"):
        extract_masks(root)


def test_video_with_too_few_frames(tmp_path, scene):
    codec = video_codec()
    if codec is None:
        pytest.skip("the installed OpenCV writes neither MJPG .avi nor mp4v .mp4")
    root = write_video_capture(tmp_path / "cap", scene, codec, background_clip=False)
    write_video(root / f"cam6{codec[1]}", scene.frames["cam6"][:4], codec[0])
    with pytest.raises(CaptureError, match=r"different frame counts \(cam0: 6, cam3: 6, cam6: 4\)"):
        extract_masks(root)


def test_frames_and_video_for_the_same_view_is_refused(image_capture, scene):
    (image_capture / "cam0.avi").write_bytes(b"x")
    with pytest.raises(CaptureError, match="view cam0 has both cam0/frames/ and cam0.avi"):
        extract_masks(image_capture)


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def make_app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """A group, so that the command is called by its name as under ``hoitrack``."""

    app.command("masks")(masks_command)
    return app


def test_cli_writes_masks_that_capture_open_accepts(image_capture, tmp_path):
    config = tmp_path / "masks.yaml"
    config.write_text(yaml.safe_dump({"method": "plate", "object_colours": [
        {"hue_deg": [340, 25], "saturation": [0.55, 1.0], "value": [0.2, 1.0]}]}))
    runner = CliRunner()
    result = runner.invoke(make_app(), ["masks", str(image_capture), "--config", str(config), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["frame_count"] == 6 and summary["object_masks"] is True
    assert [v["view"] for v in summary["views"]] == ["cam0", "cam3", "cam6"]
    capture = Capture.open(image_capture)
    assert capture.views == ("cam0", "cam3", "cam6") and capture.has_object_masks

    again = runner.invoke(make_app(), ["masks", str(image_capture), "--quiet"])
    assert again.exit_code == 2
    assert "error:" in again.stderr and "--overwrite" in again.stderr
    replaced = runner.invoke(make_app(), ["masks", str(image_capture), "--overwrite", "--views", "cam0,cam3"])
    assert replaced.exit_code == 0, replaced.output
    assert "wrote silhouette masks of 2 views x 6 frames" in replaced.stdout


def test_cli_bad_config_exits_2_naming_the_key(image_capture, tmp_path):
    config = tmp_path / "masks.yaml"
    config.write_text("close_pix: 3\n")
    result = CliRunner().invoke(make_app(), ["masks", str(image_capture), "--config", str(config)])
    assert result.exit_code == 2
    assert "close_pix" in result.stderr and "close_px" in result.stderr
    assert not (image_capture / "cam0" / "silhouette").exists()
