"""Foreground and object masks from a capture's images or video, by background subtraction.

A capture lab hands over colour frames, not clean masks. This module makes the
``<camera>/silhouette/NNNNNN.png`` and ``<camera>/object/NNNNNN.png`` masks of the capture layout
(DESIGN.md, "Capture folder") from them, so that :meth:`hoitrack_cli.io.capture.Capture.open` works.

Inputs, per view (matched to ``calibration.yaml`` by name)
------------------------------------------------------------
- **frames**: ``<capture>/<camera>/frames/NNNNNN.png`` (or ``.jpg``, ``.jpeg``, ``.bmp``), six-digit
  frame indices from 0 without gaps; or
- **video**: one file ``<capture>/<camera>.mp4`` (or ``.avi``); frame ``i`` is the ``i``-th decoded
  frame. A view with both frames/ and a video is refused (which one is meant is not guessed).
- optional **background plate** ``<capture>/<camera>/background.png`` (or ``.jpg``, ``.jpeg``,
  ``.bmp``): the empty scene seen by that camera;
- optional **background clip** ``<capture>/<camera>/background.mp4`` (or ``.avi``): empty-scene
  video (as HumanEva ships per camera).

Every frame must have the calibration's ``size``; all views must have the same frame count.

Methods
-------
``auto`` (the default) chooses per view: ``plate`` when the view has a background plate or a
background clip, else ``clip``. Each view's result says which method it used.

``clip`` (no empty frames needed; for a subject who never leaves the volume): the background is
estimated from the sequence itself (:func:`clip_background`, on ``clip_frames`` frames spread over
it), then each frame is compared with it as in ``plate``. The estimate, per view:

1. the per-pixel median ``M`` of the frames; the masks against ``M`` catch what moves (the limbs);
2. rounds of growth: the region ``R`` = the union over frames of the current masks (in the first
   round its convex hull), dilated by ``clip_grow`` times the union's height in pixels (at least
   5 px), is **inpainted** from its surroundings (``cv2.inpaint``, Telea, radius
   ``inpaint_radius_px``): what the subject covers in every frame (a still trunk) is replaced by
   the scene around it, and differs from the frames there;
3. in every round, ``clip_refine_iterations`` refinements: the **hiding masks** against the
   background -- the same test with the threshold raised to ``clip_hidden_factor`` times
   ``threshold`` -- dilated by ``clip_dilate_px``; per pixel, the median over the frames where
   it lies outside every dilated hiding mask; the pixels under a hiding mask in every frame are
   **never seen**, and so are the pixels they enclose (the inside of a still trunk, whose
   inpainted guess bleeds from the trunk's own colour while the region grows); the never-seen
   pixels are inpainted from their surroundings. Why a higher threshold: the
   inpainted guess is off by up to ~40 grey levels in front of texture (grout, the soft shadow,
   the brightness field), so the floor there reads as foreground at ``threshold``; counted as
   hidden it would never be seen again, stay inpainted and stay foreground (a false region that
   sustains itself, e.g. between the legs). The subject differs from the scene by far more, and
   the dilation covers its blurred outline. Measured on ``tests/rgb_capture.py``'s static clip
   (4 views x 20 frames, seeds 0 and 1): before (the masks' own threshold, no filling of
   enclosed pixels) pooled IoU 0.944-0.977 per view, now 0.960-0.981; factors 1.5 to 3 differ
   by < 0.01 except one view at 1.5 (0.948);
4. the rounds stop when the union of the masks changes by at most 0.5 % of its area, or after
   ``clip_rounds``.

The fraction of each view's pixels never seen is logged ("never seen: 2.3 % of view cam2") and
reported (:attr:`ViewResult.never_seen_fraction`). Its limits: the inpainted background is a
smooth guess, so a never-seen region in front of strong texture (tile grout, stripes) can leave
false foreground there; and a subject who moves nothing at all is never found (the first masks
are empty), which the result says by a never-seen fraction of 0 and empty silhouettes. A plate,
when the lab has one, is always better: ``auto`` uses it.

``plate`` (method A): per-pixel comparison with a background image. The background is the plate
if there is one, else the per-pixel **median** of the background clip, else the per-pixel median
of ``plate_frames`` frames spread evenly over the sequence itself. The median of the sequence is
the empty scene only where every pixel shows the background in more than half of those frames: it
works for a subject who moves through the scene, **not for one who stands still** (the subject is
then baked into the background and disappears from the masks) -- give a plate, or use ``clip``.

The comparison is the *brightness / chromaticity distortion* test of Horprasert, Harwood & Davis
(1999) in RGB. For a pixel ``I`` and its background ``E`` (both blurred by ``blur_px``)::

    alpha = I . E / |E|^2          brightness ratio (how much darker / lighter along E)
    cd    = |I - alpha E|          chromaticity distortion: distance from the line through E, grey levels
    diff  = |I - E|                plain colour distance, grey levels

A pixel is **foreground** where ``diff > threshold``, unless it is a **shadow**:
``shadow_ratio <= alpha < 1`` and ``cd <= shadow_chroma * alpha |E| + shadow_noise``. A cast
shadow dims the light falling on a surface but keeps its colour, so ``I`` stays on the line
through ``E`` (``cd`` small) and only ``alpha`` drops; a subject in front of the background
changes the colour (``cd`` large) or the brightness beyond what a shadow does
(``alpha < shadow_ratio``) or brightens it. Why not HSV: hue is undefined for the greys of most
lab backgrounds and noisy for dark pixels, where this test degrades gracefully (``shadow_noise``,
grey levels, absorbs sensor noise). Its known blind spot: a subject whose clothes have the
background's colour but are darker by less than ``shadow_ratio`` reads as shadow.

``mog2`` / ``knn`` (method B): OpenCV's adaptive mixture subtractors
(``cv2.createBackgroundSubtractorMOG2`` / ``KNN``), shadow detection on, with their shadow
threshold set to ``shadow_ratio``; pixels they label shadow (127) count as background. A
**warm-up pass** learns the background before any mask is written: from the background clip if
there is one, else from the plate fed ``warmup_frames`` times, else from the first
``warmup_frames`` frames of the sequence (learning at OpenCV's automatic rate). The masks are then
made in a second pass from frame 0, learning at ``learning_rate`` (small: the model follows slow
lighting changes; a subject who stands still for about ``1 / learning_rate`` frames fades into
the background; 0 freezes it). These methods suit video; they work on frame folders too.

Clean-up, in this order, on every silhouette: morphological **opening** (kernel ``open_px``,
removes specks and thin false bridges) then **closing** (``close_px``, fills small holes and
cracks), both with elliptical kernels (size 0 or 1 = skip); then the **connected-components
filter** (8-connected): components smaller than ``min_component_fraction`` of the largest, or than
``min_component_px`` pixels, are dropped, and of the rest the ``max_components`` largest are kept
(None = no limit). The defaults keep the person and the stick they hold (usually one component)
and drop speckle and false positives away from the person.

Defaults, and why (measured on ``tests/rgb_capture.py``'s rendered frames, 406x306):

- No opening (``open_px: 0``): a 30 mm stick at 4 m is 2-3 pixels wide at 406 pixels across,
  and a 3-pixel opening cuts it (IoU of the silhouettes 0.989 -> 0.978); isolated speckle is
  removed by the components filter anyway. Set ``open_px: 3`` for noisy footage where speckle
  touches the person, at the price of a thin stick.
- Closing 3: fills one-pixel holes and cracks; costs ~1 % IoU on clean frames (concave corners).
- No pre-blur (``blur_px: 0``): blurring widens the difference at the boundary by a pixel
  (IoU 0.989 -> 0.975 at sigma 0.5); the 30-grey-level threshold is far above sensor noise
  (sigma of a few grey levels). Blur very noisy footage.
- ``var_threshold: 49`` (7 sigma), not OpenCV's 16: after a warm-up on the empty scene MOG2's
  variances are the sensor noise alone, and 4 sigma flags the colour bleed of compressed video
  (MJPG, MPEG-4) around thin saturated parts such as the stick (IoU 0.88 -> 0.95 on MJPG).

Object masks (the stick) are colour thresholds in HSV given by ``object_colours`` (any number of
:class:`ColourRange`; a pixel matching any of them is the object). Hue is in degrees ``[0, 360)``;
a range with ``hue_deg[0] > hue_deg[1]`` wraps through 0 (``[340, 20]`` is red). Saturation and
value are in ``[0, 1]``. With ``object_within_silhouette`` the object mask is restricted to the
cleaned silhouette dilated by ``object_margin_px`` (the stick is foreground too; colour alone would
also catch a red object in the background). Then the object's own clean-up (``object_close_px``,
then components with ``object_min_component_fraction``, ``object_max_components``). No
``object_colours`` (the default) = no object masks are written.

Output: masks are written with :func:`hoitrack_cli.io.capture.write_mask`, each file atomically (to a
hidden temporary name in the same folder, then renamed), so an interrupted run leaves only whole
mask files; existing masks are refused unless ``overwrite`` (then mask files of frames beyond the
new frame count are removed too, so the folder stays consistent).

Arrays: frames are ``uint8`` BGR (OpenCV order) of shape (H, W, 3); masks ``bool`` (H, W). The
pure image functions (:func:`subtract_background`, :func:`median_background`, :func:`clean_mask`,
:func:`filter_components`, :func:`colour_mask`, :func:`hue_in_range`, :func:`make_subtractor`,
:func:`apply_subtractor`, :func:`silhouette_from_foreground`, :func:`object_from_frame`) touch no
files; the file walking is in :func:`find_sources` and :func:`extract_masks`.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from ..core.camera import Rig
from ..core.errors import CaptureError
from .calib.native import read_calibration
from .capture import CALIBRATION_FILE, IMAGE_SUFFIXES, MASK_KINDS, write_mask
from .config import from_dict, read_yaml_mapping

__all__ = [
    "ColourRange",
    "MaskSettings",
    "settings_from_dict",
    "load_mask_settings",
    "ViewSource",
    "ViewResult",
    "MaskReport",
    "subtract_background",
    "median_background",
    "clip_background",
    "clean_mask",
    "filter_components",
    "hue_in_range",
    "colour_mask",
    "make_subtractor",
    "apply_subtractor",
    "silhouette_from_foreground",
    "object_from_frame",
    "find_sources",
    "sample_frame_images",
    "view_method",
    "extract_masks",
    "VIDEO_SUFFIXES",
]

logger = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".avi")
FRAMES_DIR = "frames"
BACKGROUND_STEM = "background"
_FRAME_STEM = re.compile(r"^\d{6}$")


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


def _check_pair(name: str, pair: tuple[float, float], lo: float, hi: float) -> tuple[float, float]:
    if len(pair) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair):
        raise ValueError(f"{name}: expected two numbers, got {pair!r}")
    a, b = float(pair[0]), float(pair[1])
    if not (lo <= a <= hi and lo <= b <= hi):
        raise ValueError(f"{name}: values must lie in [{lo:g}, {hi:g}], got [{a:g}, {b:g}]")
    return a, b


@dataclass(frozen=True)
class ColourRange:
    """One HSV box of the object's colour.

    Attributes
    ----------
    hue_deg : tuple of float
        ``(low, high)`` in degrees, each in ``[0, 360]``; ``low > high`` wraps through 0 (red:
        ``(340, 20)``). Both inclusive.
    saturation : tuple of float
        ``(low, high)`` in ``[0, 1]``, ``low <= high``.
    value : tuple of float
        ``(low, high)`` in ``[0, 1]`` (brightness: max of B, G, R / 255), ``low <= high``.
    """

    hue_deg: tuple[float, float]
    saturation: tuple[float, float] = (0.0, 1.0)
    value: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hue_deg", _check_pair("hue_deg", self.hue_deg, 0.0, 360.0))
        for name in ("saturation", "value"):
            pair = _check_pair(name, getattr(self, name), 0.0, 1.0)
            if pair[0] > pair[1]:
                raise ValueError(f"{name}: low must not exceed high, got [{pair[0]:g}, {pair[1]:g}]")
            object.__setattr__(self, name, pair)


@dataclass(frozen=True)
class MaskSettings:
    """How masks are made (see the module docstring for each step).

    Attributes
    ----------
    method : 'auto', 'clip', 'plate', 'mog2' or 'knn'
        ``auto``: ``plate`` for a view with a plate or background clip, else ``clip``.
    threshold : float
        ``plate``: colour distance (grey levels, Euclidean over B, G, R in 0..255) beyond which a
        pixel differs from the background.
    shadow_ratio : float
        The darkest a shadow makes a surface, as a brightness ratio in (0, 1); also the shadow
        threshold of ``mog2`` / ``knn``.
    shadow_chroma : float
        ``plate``: largest chromaticity distortion of a shadow, relative to its brightness.
    shadow_noise : float
        ``plate``: grey levels added to the shadow's chromaticity tolerance (sensor noise).
    blur_px : float
        ``plate``: Gaussian sigma (pixels) applied to frame and background before comparing; 0 = none.
    plate_frames : int
        ``plate`` without a plate image: frames the median background is taken over.
    history : int
        ``mog2`` / ``knn``: frames of history.
    var_threshold : float
        ``mog2``: squared Mahalanobis distance of a foreground pixel (OpenCV's ``varThreshold``).
    knn_threshold : float
        ``knn``: squared distance threshold (OpenCV's ``dist2Threshold``).
    warmup_frames : int
        ``mog2`` / ``knn``: length of the warm-up pass when it uses the plate or the sequence.
    learning_rate : float
        ``mog2`` / ``knn``: learning rate while masks are made, in [0, 1] (0 = frozen), or -1 for
        OpenCV's automatic rate.
    clip_frames : int
        ``clip``: frames the background is estimated from (spread evenly; all if fewer).
    clip_grow : float
        ``clip``: growth of the inpainted region per round, as a fraction of the masks' height.
    clip_dilate_px : int
        ``clip``: dilation of the masks (odd kernel, pixels) before a pixel counts as seen.
    clip_rounds, clip_refine_iterations : int
        ``clip``: most growth rounds; refinements per round.
    clip_hidden_factor : float
        ``clip``: a pixel counts as hidden by the subject in a frame (left out of its background
        median) where it differs from the current estimate by more than this times
        ``threshold`` (shadows excepted); >= 1. 1 = the masks' own threshold (as before this
        key existed, when the pixels enclosed by never-seen ones were not filled either).
    inpaint_radius_px : float
        ``clip``: the neighbourhood of ``cv2.inpaint``.
    open_px, close_px : int
        Sizes of the elliptical opening and closing kernels, pixels; odd, or 0 / 1 = skip.
    min_component_fraction : float
        Components smaller than this fraction of the largest are dropped, in [0, 1].
    min_component_px : int
        Components smaller than this many pixels are dropped.
    max_components : int or None
        At most this many (largest) components are kept; None = no limit.
    object_colours : tuple of ColourRange
        The object's colour; empty = no object masks.
    object_within_silhouette : bool
        Restrict the object mask to the dilated silhouette.
    object_margin_px : int
        That dilation, pixels.
    object_close_px : int
        Closing kernel of the object mask (0 or 1 = skip).
    object_min_component_fraction : float
    object_min_component_px : int
    object_max_components : int or None
        The components filter of the object mask. The defaults keep every piece of 4 pixels or
        more: a hand splits the stick into pieces of any relative size.
    """

    method: Literal["auto", "clip", "plate", "mog2", "knn"] = "auto"
    threshold: float = 30.0
    shadow_ratio: float = 0.5
    shadow_chroma: float = 0.06
    shadow_noise: float = 6.0
    blur_px: float = 0.0
    plate_frames: int = 25
    history: int = 500
    var_threshold: float = 49.0
    knn_threshold: float = 400.0
    warmup_frames: int = 50
    learning_rate: float = 0.002
    clip_frames: int = 40
    clip_grow: float = 0.1
    clip_dilate_px: int = 5
    clip_rounds: int = 10
    clip_refine_iterations: int = 2
    clip_hidden_factor: float = 2.0
    inpaint_radius_px: float = 5.0
    open_px: int = 0
    close_px: int = 3
    min_component_fraction: float = 0.1
    min_component_px: int = 20
    max_components: int | None = None
    object_colours: tuple[ColourRange, ...] = ()
    object_within_silhouette: bool = True
    object_margin_px: int = 3
    object_close_px: int = 3
    object_min_component_fraction: float = 0.0
    object_min_component_px: int = 4
    object_max_components: int | None = None

    def __post_init__(self) -> None:
        positive = ("threshold", "plate_frames", "history", "var_threshold", "knn_threshold", "warmup_frames",
                    "clip_frames", "clip_grow", "clip_rounds", "clip_refine_iterations", "inpaint_radius_px")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        non_negative = ("shadow_chroma", "shadow_noise", "blur_px", "open_px", "close_px", "min_component_px",
                        "clip_dilate_px",
                        "object_margin_px", "object_close_px", "object_min_component_px")
        for name in non_negative:
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("open_px", "close_px", "object_close_px", "clip_dilate_px"):
            if getattr(self, name) > 1 and getattr(self, name) % 2 == 0:
                raise ValueError(f"{name}: kernel sizes must be odd (or 0 = none), got {getattr(self, name)}")
        if not self.clip_hidden_factor >= 1.0:
            raise ValueError(f"clip_hidden_factor: must be >= 1, got {self.clip_hidden_factor}")
        if not 0.0 < self.shadow_ratio < 1.0:
            raise ValueError(f"shadow_ratio: must be in (0, 1), got {self.shadow_ratio}")
        for name in ("min_component_fraction", "object_min_component_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: must be in [0, 1], got {getattr(self, name)}")
        for name in ("max_components", "object_max_components"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name}: must be >= 1 or null, got {value}")
        if not (self.learning_rate == -1.0 or 0.0 <= self.learning_rate <= 1.0):
            raise ValueError(f"learning_rate: must be in [0, 1] or -1 (automatic), got {self.learning_rate}")
        object.__setattr__(self, "object_colours", tuple(self.object_colours))
        for i, colour in enumerate(self.object_colours):
            if not isinstance(colour, ColourRange):
                raise ValueError(f"object_colours: item {i} must be a ColourRange, got {type(colour).__name__}")


def settings_from_dict(data: Any, *, source: str = "masks") -> MaskSettings:
    """:class:`MaskSettings` from a parsed YAML mapping (``{}`` = defaults).

    Raises
    ------
    ConfigError
        Naming ``source`` and the key path of every unknown key or bad value.
    """
    return from_dict(MaskSettings, {} if data is None else data, source=source)


def load_mask_settings(path: str | Path) -> MaskSettings:
    """Read :class:`MaskSettings` from a YAML file.

    The file holds the settings' keys at its top level, or (like a run config) a ``masks:``
    section holding them, in which case the file's other keys are not read here.

    Raises
    ------
    ConfigError
        Naming the file and the key path of every problem.
    """
    path = Path(path)
    data = read_yaml_mapping(path)
    if isinstance(data.get("masks"), dict):
        return from_dict(MaskSettings, data["masks"], source=f"{path}: masks")
    return settings_from_dict(data, source=str(path))


# --------------------------------------------------------------------------------------------
# Pure image functions
# --------------------------------------------------------------------------------------------


def _as_bgr(image: np.ndarray, name: str) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name} must have shape (H, W, 3) (BGR), got {image.shape}")
    return image


def _as_mask(mask: np.ndarray, name: str) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"{name} must have shape (H, W), got {mask.shape}")
    return mask != 0


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    image = image.astype(np.float32)
    return cv2.GaussianBlur(image, (0, 0), sigma) if sigma > 0 else image


def subtract_background(
    frame: np.ndarray,
    background: np.ndarray,
    *,
    threshold: float = 30.0,
    shadow_ratio: float = 0.5,
    shadow_chroma: float = 0.06,
    shadow_noise: float = 6.0,
    blur_px: float = 0.0,
) -> np.ndarray:
    """Foreground of a frame against a background image, shadows excluded (module docstring).

    Parameters
    ----------
    frame, background : ndarray of shape (H, W, 3)
        BGR, 0..255 (any numeric dtype).
    threshold : float
        Colour distance (grey levels) beyond which a pixel differs from the background.
    shadow_ratio : float
        Lowest brightness ratio ``alpha`` a shadow gives, in (0, 1).
    shadow_chroma, shadow_noise : float
        A shadow's chromaticity distortion is at most ``shadow_chroma * alpha |E| + shadow_noise``.
    blur_px : float
        Gaussian sigma applied to both images first (0 = none).

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    frame = _as_bgr(frame, "frame")
    background = _as_bgr(background, "background")
    if frame.shape != background.shape:
        raise ValueError(f"frame {frame.shape} and background {background.shape} differ in shape")
    i = _blur(frame, blur_px)
    e = _blur(background, blur_px)
    e_norm2 = np.einsum("hwc,hwc->hw", e, e)
    alpha = np.einsum("hwc,hwc->hw", i, e) / np.maximum(e_norm2, 1.0)
    diff = np.linalg.norm(i - e, axis=2)
    chroma = np.linalg.norm(i - alpha[..., None] * e, axis=2)
    tolerance = shadow_chroma * alpha * np.sqrt(e_norm2) + shadow_noise
    shadow = (alpha >= shadow_ratio) & (alpha < 1.0) & (chroma <= tolerance)
    return (diff > threshold) & ~shadow


def median_background(frames: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    """Per-pixel, per-channel median of frames: the empty scene where it is seen in most of them.

    Parameters
    ----------
    frames : ndarray of shape (N, H, W, 3), or a sequence of (H, W, 3)

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
    """
    stack = np.asarray(frames)
    if stack.ndim != 4 or stack.shape[0] == 0 or stack.shape[3] != 3:
        raise ValueError(f"frames must have shape (N, H, W, 3) with N >= 1, got {stack.shape}")
    return np.clip(np.rint(np.median(stack, axis=0)), 0, 255).astype(np.uint8)


def _ellipse(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(size), int(size)))


def clean_mask(mask: np.ndarray, open_px: int = 0, close_px: int = 3) -> np.ndarray:
    """Morphological opening then closing with elliptical kernels.

    Parameters
    ----------
    mask : ndarray of shape (H, W)
        Nonzero = foreground.
    open_px, close_px : int
        Kernel sizes, pixels: odd (an even elliptical kernel has no centre and shifts the mask),
        or 0 / 1 to skip that step. Beyond the border counts as background for the closing.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    image = _as_mask(mask, "mask").astype(np.uint8)
    for name, size in (("open_px", open_px), ("close_px", close_px)):
        if size < 0 or (size > 1 and size % 2 == 0):
            raise ValueError(f"{name} must be odd, 0 or 1, got {size}")
    if open_px > 1:
        image = cv2.morphologyEx(image, cv2.MORPH_OPEN, _ellipse(open_px))
    if close_px > 1:
        image = cv2.morphologyEx(image, cv2.MORPH_CLOSE, _ellipse(close_px), borderType=cv2.BORDER_CONSTANT,
                                 borderValue=0)
    return image.astype(bool)


def filter_components(
    mask: np.ndarray,
    *,
    max_components: int | None = None,
    min_fraction: float = 0.0,
    min_area_px: int = 0,
) -> np.ndarray:
    """Keep the large 8-connected components of a mask.

    A component survives when its area is at least ``min_fraction`` times the largest one's and
    at least ``min_area_px``; of the survivors the ``max_components`` largest are kept (ties:
    the one whose first pixel in row-major order comes first).

    Parameters
    ----------
    mask : ndarray of shape (H, W)
    max_components : int or None
        None = no limit.
    min_fraction : float
        In [0, 1].
    min_area_px : int

    Returns
    -------
    ndarray of bool, shape (H, W)
        A subset of ``mask`` (empty when ``mask`` is).
    """
    binary = _as_mask(mask, "mask")
    if max_components is not None and max_components < 1:
        raise ValueError(f"max_components must be >= 1 or None, got {max_components}")
    if not 0.0 <= min_fraction <= 1.0:
        raise ValueError(f"min_fraction must be in [0, 1], got {min_fraction}")
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary.astype(np.uint8), connectivity=8)
    if count <= 1:
        return binary.copy()
    areas = stats[1:, cv2.CC_STAT_AREA].astype(np.int64)
    keep = (areas >= min_fraction * areas.max()) & (areas >= min_area_px)
    order = np.argsort(-areas, kind="stable")  # labels are numbered in row-major order of first pixel
    order = order[keep[order]]
    if max_components is not None:
        order = order[:max_components]
    lookup = np.zeros(count, dtype=bool)
    lookup[order + 1] = True
    return lookup[labels]


def _bgr_to_hsv(image: np.ndarray) -> np.ndarray:
    """Hue in degrees [0, 360), saturation and value in [0, 1], float32 (H, W, 3)."""
    return cv2.cvtColor(image.astype(np.float32) / 255.0, cv2.COLOR_BGR2HSV)


def hue_in_range(hue_deg: np.ndarray, low: float, high: float) -> np.ndarray:
    """Whether hues lie in ``[low, high]`` degrees, wrapping through 0 when ``low > high``.

    Parameters
    ----------
    hue_deg : ndarray
        Hues, degrees (any real value; taken modulo 360).
    low, high : float
        Degrees in [0, 360]; ``(340, 20)`` is 340..360 and 0..20. ``(0, 360)`` is every hue.

    Returns
    -------
    ndarray of bool, the shape of ``hue_deg``
    """
    hue = np.mod(np.asarray(hue_deg, dtype=np.float64), 360.0)
    if high - low >= 360.0:
        return np.ones(hue.shape, dtype=bool)
    low = low % 360.0
    high = high if high == 360.0 else high % 360.0
    if low <= high:
        return (hue >= low) & (hue <= high)
    return (hue >= low) | (hue <= high)


def colour_mask(image: np.ndarray, ranges: Sequence[ColourRange]) -> np.ndarray:
    """Pixels whose HSV colour falls in any of ``ranges``.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        BGR, 0..255.
    ranges : sequence of ColourRange

    Returns
    -------
    ndarray of bool, shape (H, W)
        All False for no ranges.
    """
    image = _as_bgr(image, "image")
    out = np.zeros(image.shape[:2], dtype=bool)
    if not ranges:
        return out
    hsv = _bgr_to_hsv(image)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    for r in ranges:
        inside = hue_in_range(h, *r.hue_deg)
        inside &= (s >= r.saturation[0]) & (s <= r.saturation[1]) & (v >= r.value[0]) & (v <= r.value[1])
        out |= inside
    return out


def make_subtractor(settings: MaskSettings):
    """A fresh OpenCV subtractor for ``settings.method`` ('mog2' or 'knn'), shadow detection on."""
    if settings.method == "mog2":
        subtractor = cv2.createBackgroundSubtractorMOG2(settings.history, settings.var_threshold, True)
    elif settings.method == "knn":
        subtractor = cv2.createBackgroundSubtractorKNN(settings.history, settings.knn_threshold, True)
    else:
        raise ValueError(f"method {settings.method!r} has no OpenCV subtractor (use 'mog2' or 'knn')")
    subtractor.setShadowThreshold(settings.shadow_ratio)
    return subtractor


def apply_subtractor(subtractor, frame: np.ndarray, learning_rate: float = -1.0) -> np.ndarray:
    """Feed one frame to an OpenCV subtractor; its foreground, shadows (label 127) as background.

    Parameters
    ----------
    subtractor : cv2.BackgroundSubtractor
    frame : ndarray of shape (H, W, 3)
        BGR uint8.
    learning_rate : float
        -1 = OpenCV's automatic rate, 0 = no learning.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    frame = _as_bgr(frame, "frame")
    labels = subtractor.apply(np.ascontiguousarray(frame, dtype=np.uint8), learningRate=float(learning_rate))
    return labels == 255


def silhouette_from_foreground(foreground: np.ndarray, settings: MaskSettings) -> np.ndarray:
    """Clean-up and components filter of a raw foreground mask (H, W) -> bool (H, W)."""
    cleaned = clean_mask(foreground, settings.open_px, settings.close_px)
    return filter_components(cleaned, max_components=settings.max_components,
                             min_fraction=settings.min_component_fraction, min_area_px=settings.min_component_px)


def _foreground(frame: np.ndarray, background: np.ndarray, settings: MaskSettings) -> np.ndarray:
    return subtract_background(frame, background, threshold=settings.threshold, shadow_ratio=settings.shadow_ratio,
                               shadow_chroma=settings.shadow_chroma, shadow_noise=settings.shadow_noise,
                               blur_px=settings.blur_px)


def _silhouettes(frames: np.ndarray, background: np.ndarray, settings: MaskSettings) -> np.ndarray:
    """Cleaned silhouettes (N, H, W) of frames (N, H, W, 3) against one background."""
    return np.stack([silhouette_from_foreground(_foreground(f, background, settings), settings) for f in frames])


def _inpaint(background: np.ndarray, region: np.ndarray, radius: float) -> np.ndarray:
    """``background`` (H, W, 3) with ``region`` (H, W) filled from its surroundings, uint8."""
    image = np.clip(np.rint(background), 0, 255).astype(np.uint8)
    if not region.any():
        return image
    return cv2.inpaint(image, region.astype(np.uint8), float(radius), cv2.INPAINT_TELEA)


def _median_where_seen(frames: np.ndarray, hidden: np.ndarray, median: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the median of the frames where it is not ``hidden``.

    Parameters
    ----------
    frames : ndarray of uint8, shape (N, H, W, 3)
    hidden : ndarray of bool, shape (N, H, W)
    median : ndarray, shape (H, W, 3)
        The median of all frames: the answer where a pixel is hidden in none, and a placeholder
        where it is hidden in all (to be inpainted).

    Returns
    -------
    background : ndarray of float32, shape (H, W, 3)
    never_seen : ndarray of bool, shape (H, W)
    """
    out = median.astype(np.float32).copy()
    rows, cols = np.nonzero(hidden.any(axis=0))  # only pixels hidden somewhere need the masked median
    values = frames[:, rows, cols].astype(np.float32)
    covered = hidden[:, rows, cols]
    values[covered] = np.nan
    seen = ~covered.all(axis=0)
    out[rows[seen], cols[seen]] = np.nanmedian(values[:, seen], axis=0)
    never = np.zeros(hidden.shape[1:], dtype=bool)
    never[rows[~seen], cols[~seen]] = True
    return out, never


def _filled(mask: np.ndarray) -> np.ndarray:
    """``mask`` (H, W) with its holes filled: the inside of its outer contours, bool (H, W)."""
    out = np.zeros(mask.shape, dtype=np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, 1, thickness=cv2.FILLED)
    return out.astype(bool)


def _grow_region(masks: np.ndarray, settings: MaskSettings, first: bool) -> np.ndarray:
    """The region a round inpaints: the masks' union (its convex hull the first time), dilated."""
    union = masks.any(axis=0).astype(np.uint8)
    if first:
        cv2.fillConvexPoly(union, cv2.convexHull(cv2.findNonZero(union)), 1)
    rows = np.nonzero(union.any(axis=1))[0]
    grow = max(5, int(round(settings.clip_grow * (rows[-1] - rows[0] + 1))))
    return cv2.dilate(union, _ellipse(2 * grow + 1)).astype(bool)


def clip_background(frames: np.ndarray, settings: MaskSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The background of a view estimated from frames that all show the subject (method ``clip``).

    See the module docstring, method ``clip``, for the steps.

    Parameters
    ----------
    frames : ndarray of shape (N, H, W, 3)
        BGR uint8 frames of one view, spread over the sequence.
    settings : MaskSettings, optional
        The comparison (``threshold``, shadows, ``blur_px``), the clean-up and the ``clip_*``
        settings; default ``MaskSettings()``.

    Returns
    -------
    background : ndarray of uint8, shape (H, W, 3)
    never_seen : ndarray of bool, shape (H, W)
        Pixels under a (dilated) hiding mask in every frame: their background is inpainted, not
        observed.
    """
    settings = MaskSettings() if settings is None else settings
    stack = np.asarray(frames)
    median = median_background(stack)
    masks = _silhouettes(stack, median, settings)
    background, never = median, np.zeros(median.shape[:2], dtype=bool)
    if not masks.any():  # nothing moves: nothing tells the subject from the scene
        return median, never
    kernel = _ellipse(settings.clip_dilate_px) if settings.clip_dilate_px > 1 else None
    hiding = replace(settings, threshold=settings.threshold * settings.clip_hidden_factor)
    previous = 0
    for round_ in range(settings.clip_rounds):
        # Inpaint a region larger than every mask: a trunk that never moves is replaced by the
        # scene around it and then differs from the frames.
        background = _inpaint(background, _grow_region(masks, settings, round_ == 0), settings.inpaint_radius_px)
        for _ in range(settings.clip_refine_iterations):
            hiders = _silhouettes(stack, background, hiding)
            hidden = hiders if kernel is None else np.stack([cv2.dilate(m.astype(np.uint8), kernel) for m in hiders])
            hidden = hidden.astype(bool) | _filled(hidden.all(axis=0))[None]  # the trunk's inside too
            estimate, never = _median_where_seen(stack, hidden, median)
            background = _inpaint(estimate, never, settings.inpaint_radius_px)
        masks = _silhouettes(stack, background, settings)
        area = int(masks.any(axis=0).sum())
        logger.debug("clip background: round %d, masks' union %d px, never seen %d px", round_, area, int(never.sum()))
        if not area or abs(area - previous) <= 0.005 * previous:
            break
        previous = area
    return background, never


def object_from_frame(frame: np.ndarray, settings: MaskSettings, silhouette: np.ndarray | None = None) -> np.ndarray:
    """The object mask of a frame: colour thresholds, within the silhouette, cleaned.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3)
        BGR.
    settings : MaskSettings
    silhouette : ndarray of shape (H, W), optional
        The cleaned silhouette; used when ``settings.object_within_silhouette``.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    mask = colour_mask(frame, settings.object_colours)
    if settings.object_within_silhouette and silhouette is not None:
        region = _as_mask(silhouette, "silhouette").astype(np.uint8)
        if settings.object_margin_px > 0:
            region = cv2.dilate(region, _ellipse(2 * settings.object_margin_px + 1))
        mask &= region.astype(bool)
    mask = clean_mask(mask, 0, settings.object_close_px)
    return filter_components(mask, max_components=settings.object_max_components,
                             min_fraction=settings.object_min_component_fraction,
                             min_area_px=settings.object_min_component_px)


# --------------------------------------------------------------------------------------------
# Sources: frames folders and videos
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViewSource:
    """Where one view's images come from.

    Attributes
    ----------
    view : str
    kind : 'frames' or 'video'
    path : Path
        The frames folder or the video file.
    frame_files : tuple of Path
        For ``frames``: the F files in frame order (empty for video).
    frame_count : int
        F.
    size : tuple of int
        ``(width, height)`` the calibration gives.
    plate : Path or None
        ``<view>/background.<image suffix>``.
    background_clip : Path or None
        ``<view>/background.<video suffix>``.
    """

    view: str
    kind: Literal["frames", "video"]
    path: Path
    frame_files: tuple[Path, ...]
    frame_count: int
    size: tuple[int, int]
    plate: Path | None = None
    background_clip: Path | None = None


def _single(candidates: list[Path], what: str, view: str) -> Path | None:
    existing = [p for p in candidates if p.is_file()]
    if len(existing) > 1:
        names = ", ".join(p.name for p in existing)
        raise CaptureError(f"{existing[0].parent}: view {view} has several {what} files ({names}): keep one")
    return existing[0] if existing else None


def _frame_files(folder: Path, view: str) -> tuple[Path, ...]:
    files: dict[int, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or not path.is_file() or path.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if not _FRAME_STEM.match(path.stem):
            raise CaptureError(f"{path}: view {view}: frame file name is not a 6-digit frame index like 000000.png")
        index = int(path.stem)
        if index in files:
            raise CaptureError(f"{path}: view {view}, frame {index}: two frame files ({files[index].name} and "
                               f"{path.name})")
        files[index] = path
    if not files:
        raise CaptureError(f"{folder}: view {view}: frames/ holds no images (expected 000000.png, 000001.png, ...)")
    for expected in range(max(files) + 1):
        if expected not in files:
            raise CaptureError(f"{folder / f'{expected:06d}.png'}: view {view}, frame {expected} is missing "
                               f"(frames/ has frames up to {max(files)})")
    return tuple(files[i] for i in range(len(files)))


def _open_video(path: Path, view: str) -> cv2.VideoCapture:
    reader = cv2.VideoCapture(str(path))
    if not reader.isOpened():
        reader.release()
        raise CaptureError(f"{path}: view {view}: cannot open the video (unreadable file or unsupported codec)")
    return reader


def _count_video_frames(path: Path, view: str) -> int:
    """Frames in a video, counted by decoding (container frame counts are often wrong)."""
    reader = _open_video(path, view)
    try:
        count = 0
        while reader.grab():
            count += 1
    finally:
        reader.release()
    if count == 0:
        raise CaptureError(f"{path}: view {view}: the video has no decodable frames")
    return count


def find_sources(capture_dir: str | Path, views: Sequence[str] | None = None,
                 rig: Rig | None = None) -> list[ViewSource]:
    """Locate every selected view's frames or video, plate and background clip.

    Views are the calibration's cameras (in its order), or ``views`` (each must be one of them).
    Video frame counts are counted by decoding.

    Raises
    ------
    CaptureError
        Naming the file, view and frame: no calibration, an unknown view, a view with no frames
        and no video (or both), a gap in the frames, an unreadable video, views whose frame counts
        differ.
    """
    root = Path(capture_dir)
    if not root.is_dir():
        raise CaptureError(f"{root}: capture folder does not exist")
    if rig is None:
        calibration = root / CALIBRATION_FILE
        if not calibration.is_file():
            raise CaptureError(f"{calibration}: no {CALIBRATION_FILE} (needed for the views and their image sizes)")
        rig = read_calibration(calibration)
    names = list(rig.names) if views is None else list(views)
    if not names:
        raise CaptureError(f"{root}: no views selected")
    unknown = [v for v in names if v not in rig]
    if unknown:
        raise CaptureError(f"{root}: view(s) {', '.join(unknown)} not in {CALIBRATION_FILE} "
                           f"(cameras: {', '.join(rig.names)})")
    repeated = sorted({v for v in names if names.count(v) > 1})
    if repeated:
        raise CaptureError(f"{root}: view(s) listed twice: {', '.join(repeated)}")
    sources = [_find_view(root, name, rig[name].size) for name in names]
    counts = {s.view: s.frame_count for s in sources}
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{view}: {n}" for view, n in counts.items())
        raise CaptureError(f"{root}: views have different frame counts ({listing})")
    return sources


def _find_view(root: Path, view: str, size: tuple[int, int]) -> ViewSource:
    folder = root / view
    frames = folder / FRAMES_DIR
    video = _single([root / f"{view}{s}" for s in VIDEO_SUFFIXES], "video", view)
    plate = _single([folder / f"{BACKGROUND_STEM}{s}" for s in IMAGE_SUFFIXES], "background plate", view)
    clip = _single([folder / f"{BACKGROUND_STEM}{s}" for s in VIDEO_SUFFIXES], "background clip", view)
    if frames.is_dir() and video is not None:
        raise CaptureError(f"{root}: view {view} has both {view}/{FRAMES_DIR}/ and {video.name}: keep one")
    if frames.is_dir():
        files = _frame_files(frames, view)
        return ViewSource(view, "frames", frames, files, len(files), tuple(size), plate, clip)
    if video is not None:
        count = _count_video_frames(video, view)
        return ViewSource(view, "video", video, (), count, tuple(size), plate, clip)
    suffixes = " or ".join(f"{view}{s}" for s in VIDEO_SUFFIXES)
    raise CaptureError(f"{folder / FRAMES_DIR}: view {view} has no frames/ folder and no video ({suffixes})")


def _read_image(path: Path, view: str, frame: int | None, size: tuple[int, int]) -> np.ndarray:
    where = f"view {view}, frame {frame}" if frame is not None else f"view {view}"
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise CaptureError(f"{path}: {where}: cannot read ({exc.strerror or exc})") from None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise CaptureError(f"{path}: {where}: cannot be decoded as an image")
    _check_size(path, where, image, size)
    return image


def _check_size(path: Path, where: str, image: np.ndarray, size: tuple[int, int]) -> None:
    height, width = image.shape[:2]
    if (width, height) != tuple(size):
        raise CaptureError(f"{path}: {where}: image is {width}x{height}, {CALIBRATION_FILE} says "
                           f"{size[0]}x{size[1]} (width x height)")


def _video_frames(path: Path, view: str, size: tuple[int, int], expected: int | None) -> Iterator[np.ndarray]:
    reader = _open_video(path, view)
    try:
        index = 0
        while expected is None or index < expected:
            ok, image = reader.read()
            if not ok:
                if expected is None and index > 0:
                    return
                raise CaptureError(f"{path}: view {view}, frame {index}: cannot be decoded "
                                   f"(expected {expected if expected is not None else 'at least 1'} frames)")
            if image.ndim == 2:
                image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
            _check_size(path, f"view {view}, frame {index}", image, size)
            yield image
            index += 1
    finally:
        reader.release()


def _iter_frames(source: ViewSource) -> Iterator[np.ndarray]:
    if source.kind == "frames":
        for index, path in enumerate(source.frame_files):
            yield _read_image(path, source.view, index, source.size)
    else:
        yield from _video_frames(source.path, source.view, source.size, source.frame_count)


def sample_frame_images(source: ViewSource, frames: Sequence[int]) -> list[np.ndarray]:
    """The BGR (H, W, 3) images of ``frames`` (indices, in that order) of one view's frames or video.

    Raises
    ------
    CaptureError
        A frame index beyond the view's frames (naming the view), or an unreadable frame.
    """
    wanted = {int(f) for f in frames}
    if wanted and max(wanted) >= source.frame_count:
        raise CaptureError(f"{source.path}: view {source.view} has {source.frame_count} frames, not {max(wanted) + 1}")
    found = {}
    for index, image in enumerate(_iter_frames(source)):  # a video decodes in order: one pass
        if index in wanted:
            found[index] = image
        if len(found) == len(wanted):
            break
    return [found[int(f)] for f in frames]


def _sample_frames(source: ViewSource, count: int) -> np.ndarray:
    """``count`` frames spread evenly over the sequence (all of them if it is shorter), (N, H, W, 3)."""
    n = source.frame_count
    wanted = set(np.unique(np.linspace(0, n - 1, min(count, n)).round().astype(int)).tolist())
    return np.stack([image for i, image in enumerate(_iter_frames(source)) if i in wanted])


# --------------------------------------------------------------------------------------------
# Extraction
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViewResult:
    """What :func:`extract_masks` did for one view.

    Attributes
    ----------
    view : str
    source : str
        The frames folder or video file.
    background : str
        ``plate <file>``, ``median of N frames of <clip>``, ``median of N frames``, or for the
        OpenCV subtractors ``warm-up on ...``.
    frames : int
    foreground_fraction : float
        Mean fraction of silhouette pixels over the frames.
    object_fraction : float or None
        The same for object masks; None when none were written.
    empty_frames : tuple of int
        Frames whose silhouette came out empty (not an error; the tracker records a status).
    method : str
        The method used for this view (``auto`` resolved: ``plate`` or ``clip``).
    never_seen_fraction : float or None
        ``clip``: the fraction of the view's pixels whose background was never seen (inpainted);
        None for the other methods.
    """

    view: str
    source: str
    background: str
    frames: int
    foreground_fraction: float
    object_fraction: float | None
    empty_frames: tuple[int, ...] = ()
    method: str = "plate"
    never_seen_fraction: float | None = None

    def to_dict(self) -> dict:
        return {"view": self.view, "source": self.source, "method": self.method, "background": self.background,
                "never_seen_fraction": self.never_seen_fraction, "frames": self.frames,
                "foreground_fraction": self.foreground_fraction, "object_fraction": self.object_fraction,
                "empty_frames": list(self.empty_frames)}


@dataclass(frozen=True)
class MaskReport:
    """The result of :func:`extract_masks`: the capture, its frame count, one entry per view."""

    capture: Path
    method: str
    frame_count: int
    views: tuple[ViewResult, ...] = field(default_factory=tuple)
    object_masks: bool = False

    def to_dict(self) -> dict:
        return {"capture": str(self.capture), "method": self.method, "frame_count": self.frame_count,
                "object_masks": self.object_masks, "views": [v.to_dict() for v in self.views]}


def _existing_masks(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return [p for p in folder.iterdir()
            if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES]


def _write_atomic(path: Path, mask: np.ndarray) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    write_mask(temporary, mask)
    try:
        os.replace(temporary, path)
    except OSError as exc:
        raise CaptureError(f"{path}: cannot write ({exc.strerror or exc})") from None


def _remove_stale(folder: Path, frame_count: int) -> None:
    """Remove old mask files the new ones did not replace: frames >= frame_count, and files of a
    frame index with another suffix than ``.png`` (the scanner would see two files for that frame)."""
    for path in _existing_masks(folder):
        if _FRAME_STEM.match(path.stem) and (int(path.stem) >= frame_count or path.suffix != ".png"):
            logger.info("removing stale mask %s", path)
            path.unlink()


def _plate_background(source: ViewSource, settings: MaskSettings) -> tuple[np.ndarray, str]:
    if source.plate is not None:
        return _read_image(source.plate, source.view, None, source.size), f"plate {source.plate}"
    if source.background_clip is not None:
        frames = np.stack(list(_video_frames(source.background_clip, source.view, source.size, None)))
        if len(frames) > settings.plate_frames:
            frames = frames[np.linspace(0, len(frames) - 1, settings.plate_frames).round().astype(int)]
        return median_background(frames), f"median of {len(frames)} frames of {source.background_clip}"
    frames = _sample_frames(source, settings.plate_frames)
    return median_background(frames), f"median of {len(frames)} frames"


def _warm_up(subtractor, source: ViewSource, settings: MaskSettings) -> str:
    if source.background_clip is not None:
        n = 0
        for image in _video_frames(source.background_clip, source.view, source.size, None):
            apply_subtractor(subtractor, image, -1.0)
            n += 1
        return f"warm-up on {n} frames of {source.background_clip}"
    if source.plate is not None:
        plate = _read_image(source.plate, source.view, None, source.size)
        for _ in range(settings.warmup_frames):
            apply_subtractor(subtractor, plate, -1.0)
        return f"warm-up on plate {source.plate} x {settings.warmup_frames}"
    n = 0
    for image in _iter_frames(source):
        if n >= settings.warmup_frames:
            break
        apply_subtractor(subtractor, image, -1.0)
        n += 1
    return f"warm-up on the first {n} frames"


def view_method(source: ViewSource, method: str) -> str:
    """``method`` resolved for one view: ``auto`` is ``plate`` with a plate or background clip, else ``clip``."""
    if method != "auto":
        return method
    return "plate" if source.plate is not None or source.background_clip is not None else "clip"


def _clip_background(source: ViewSource, settings: MaskSettings) -> tuple[np.ndarray, str, float]:
    frames = _sample_frames(source, settings.clip_frames)
    background, never = clip_background(frames, settings)
    fraction = float(never.mean())
    logger.info("view %s: background from the clip (%d frames); never seen: %.1f %% of view %s",
                source.view, len(frames), 100 * fraction, source.view)
    return background, f"estimated from {len(frames)} frames of the clip", fraction


def _extract_view(root: Path, source: ViewSource, settings: MaskSettings,
                  step: Callable[[], None]) -> ViewResult:
    method = view_method(source, settings.method)
    never_seen = None
    if method in ("plate", "clip"):
        if method == "plate":
            background, description = _plate_background(source, settings)
        else:
            background, description, never_seen = _clip_background(source, settings)

        def foreground(image: np.ndarray) -> np.ndarray:
            return _foreground(image, background, settings)
    else:
        subtractor = make_subtractor(settings)
        description = _warm_up(subtractor, source, settings)

        def foreground(image: np.ndarray) -> np.ndarray:
            return apply_subtractor(subtractor, image, settings.learning_rate)

    with_object = bool(settings.object_colours)
    fg_total, obj_total, empty = 0.0, 0.0, []
    for index, image in enumerate(_iter_frames(source)):
        silhouette = silhouette_from_foreground(foreground(image), settings)
        _write_atomic(root / source.view / "silhouette" / f"{index:06d}.png", silhouette)
        fg_total += float(silhouette.mean())
        if not silhouette.any():
            empty.append(index)
        if with_object:
            obj = object_from_frame(image, settings, silhouette)
            _write_atomic(root / source.view / "object" / f"{index:06d}.png", obj)
            obj_total += float(obj.mean())
        step()
    n = source.frame_count
    if empty:
        logger.warning("view %s: %d of %d silhouettes are empty (frames %s)", source.view, len(empty), n,
                       ", ".join(map(str, empty[:10])) + (" ..." if len(empty) > 10 else ""))
    return ViewResult(source.view, str(source.path), description, n, fg_total / n,
                      obj_total / n if with_object else None, tuple(empty), method, never_seen)


def extract_masks(
    capture_dir: str | Path,
    settings: MaskSettings | None = None,
    views: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
) -> MaskReport:
    """Make and write the silhouette (and object) masks of a capture from its frames or videos.

    Parameters
    ----------
    capture_dir : str or Path
        A capture folder with ``calibration.yaml`` and per view ``<view>/frames/`` or
        ``<view>.mp4`` / ``.avi`` (see the module docstring).
    settings : MaskSettings, optional
        Defaults: ``MaskSettings()`` (``auto``: plate where there is one, else clip; no object masks).
    views : sequence of str, optional
        The views to process; default: every camera of the calibration.
    progress : callable, optional
        ``progress(done, total)`` after each frame of each view; ``total = views x frames``.
    overwrite : bool
        Replace existing masks of the selected views; without it any existing mask file is an error.

    Returns
    -------
    MaskReport

    Raises
    ------
    CaptureError
        Before anything is written: no calibration, an unknown view, missing frames or video,
        an unreadable video, a frame-count mismatch between views, the first frame's size
        disagreeing with the calibration, existing masks without ``overwrite``. While writing:
        a frame that cannot be decoded or has the wrong size (naming the file, view and frame);
        masks written until then are whole files.
    """
    settings = MaskSettings() if settings is None else settings
    if not isinstance(settings, MaskSettings):
        raise TypeError(f"settings must be a MaskSettings, got {type(settings).__name__}")
    root = Path(capture_dir)
    sources = find_sources(root, views)
    kinds = MASK_KINDS if settings.object_colours else MASK_KINDS[:1]
    if not overwrite:
        for source in sources:
            for kind in kinds:
                existing = _existing_masks(root / source.view / kind)
                if existing:
                    raise CaptureError(f"{root / source.view / kind}: view {source.view} already has "
                                       f"{len(existing)} {kind} masks: pass --overwrite (overwrite=True) to "
                                       "replace them")
    for source in sources:  # an unreadable or wrongly sized first frame, before any file is written
        frames = _iter_frames(source)
        next(frames)
        frames.close()
    frame_count = sources[0].frame_count
    total, done = frame_count * len(sources), 0

    def step() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    results = []
    for source in sources:
        logger.info("view %s: %s from %s", source.view, view_method(source, settings.method), source.path)
        results.append(_extract_view(root, source, settings, step))
        for kind in kinds:
            _remove_stale(root / source.view / kind, frame_count)
    return MaskReport(root, settings.method, frame_count, tuple(results), bool(settings.object_colours))
