"""Multi-view consistency of a capture's silhouettes: the hull of the other views, refinement, a report.

For view ``v`` of a frame, the **other views' hull silhouette** (:func:`other_views_silhouette`) is
the visual hull carved (:func:`hoitrack_cli.render.hull.visual_hull`, strict: a voxel is kept when
inside all of them) from the other views' masks on a ``voxel_mm`` grid over the rig's box
(:func:`~hoitrack_cli.render.hull.default_hull_bounds`), its low columns extended to the floor
(:func:`~hoitrack_cli.render.hull.extend_to_floor`), projected into ``v`` and dilated by a voxel's
footprint (:func:`~hoitrack_cli.render.hull.project_hull`). A visual hull contains the subject,
so this silhouette contains the true one (up to calibration error), a little larger.

**A view missing the subject**: another view whose mask is empty (the subject out of its frame,
or a failed mask) would carve everything away; it is left out of the carving. A view whose
subject is partly outside its image still carves (outside the image counts as outside the mask),
so a part of the subject only some views see is cut from the hull. With fewer than
``min_views`` (2) other views with a non-empty mask the hull is not defined: refinement leaves
the mask as it is and the agreement is None.

**Refinement** (:func:`refine_mask`, ``hoitrack masks --refine hull``), per view and frame, against
the hull silhouettes of the *unrefined* masks (one view's repair does not feed another's):

1. connected components (8-connected) of ``v``'s mask with less than ``support_fraction`` of their
   pixels inside the hull silhouette are dropped: no other view supports them (a false blob);
2. holes are filled: pixels inside the hull silhouette **and** inside the filled outer contours of
   the mask (a hole enclosed by the mask); a notch open to the outside is not filled, since the
   hull silhouette is larger than the subject and would grow its outline. Known limit: a true
   gap enclosed by the subject (an arm bent back to the hip, the space between the legs) lies
   inside the fat hull too and is filled. Measured on ``tests/rgb_capture.py``'s static clip
   (4 views x 20 frames): on the true masks, filled gaps of 21-520 px (up to 18 % of a mask),
   pooled IoU per view 1.000 -> 1.000, 0.955, 0.996, 0.948; on the masks of ``hoitrack masks``'
   defaults 0.960, 0.968, 0.981, 0.978 -> 0.961, 0.923, 0.974, 0.923 (only cam0's 30 px holes
   were real). Neither the size of a hole nor its colour distance from the clip background
   (true gaps: median 5, 90th percentile 53 grey levels with the soft shadow; missed subject:
   median 23) tells the two apart, so ``--refine hull`` suits damaged masks (holes punched by
   a background-coloured shirt), not masks that are already good.

**Agreement** (:func:`agreement`): IoU of ``v``'s mask and its hull silhouette. The hull silhouette
is larger than the subject (a few views carve a convex-ish shell), so clean masks do not reach 1:
on ``tests/rgb_capture.py``'s static clip (4 views, 25 mm voxels, 4 frames) the true masks score
0.56-0.75, the same masks shifted by 40 pixels 0.00-0.05. :data:`AGREEMENT_WARNING` (0.4) is the
level below which ``hoitrack inspect`` warns. Up to 5 % of a true mask falls outside its hull
silhouette (calibration and rounding at thin limbs): refinement never removes such pixels from a
supported component, it only drops whole components.

Cost: one carving per view and frame (C carvings of C - 1 views each); 100-140 ms per view and
frame at 406x306 with 4 views (measured on one of two shared CPU cores), most of it the coarse
pass over the whole rig's box.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.camera import Camera, Rig
from ..core.errors import CaptureError
from ..render.hull import default_hull_bounds, extend_to_floor, leave_one_out_hulls, project_hull, visual_hull
from .calib.native import read_calibration
from .capture import CALIBRATION_FILE, read_mask, write_mask

__all__ = ["AGREEMENT_WARNING", "HULL_VOXEL_MM", "FrameQuality", "QualityReport", "agreement", "components",
           "other_views_silhouette", "refine_mask", "refine_capture", "mask_quality", "frame_hull_silhouettes",
           "write_report_png", "sampled_frames"]

logger = logging.getLogger(__name__)

HULL_VOXEL_MM = 25.0
"""Voxel edge of the consistency hull, mm: coarse enough to be cheap, finer than a forearm."""
FLOOR_REACH_MM = 300.0
"""Columns of the hull whose lowest voxel is at most this high are extended to the floor."""
SUPPORT_FRACTION = 0.1
"""A component with less than this fraction of its pixels in the hull silhouette is dropped."""
MIN_OTHER_VIEWS = 2
"""Fewest other views with a non-empty mask for the hull to be defined."""
AGREEMENT_WARNING = 0.4
"""``inspect`` warns of a view and frame whose agreement is below this."""
INSPECT_FRAMES = 5
"""Frames ``inspect`` samples (evenly) for the agreement check; ``--deep``: every frame."""


# --------------------------------------------------------------------------------------------
# Pure array functions
# --------------------------------------------------------------------------------------------


def other_views_silhouette(cameras: Sequence[Camera], masks: Sequence[np.ndarray], index: int, *,
                           voxel_mm: float = HULL_VOXEL_MM, bounds=None, floor_reach_mm: float = FLOOR_REACH_MM,
                           min_views: int = MIN_OTHER_VIEWS) -> np.ndarray | None:
    """The hull silhouette in view ``index`` carved by the other views (module docstring).

    Parameters
    ----------
    cameras : sequence of C cameras
    masks : sequence of C bool arrays of shape (H, W) of their camera
    index : int
        The view to draw the silhouette in; its own mask is not used.
    voxel_mm, floor_reach_mm : float
    bounds : (lower (3,), upper (3,)), optional
        The carving box, mm; default the rig's :func:`default_hull_bounds`.
    min_views : int
        Fewest other views with a non-empty mask; fewer gives None.

    Returns
    -------
    ndarray of bool, shape (H, W), or None
    """
    bounds = default_hull_bounds(cameras) if bounds is None else bounds
    others = [i for i in range(len(cameras)) if i != index and np.any(masks[i])]
    if len(others) < min_views:
        return None
    hull = visual_hull([cameras[i] for i in others], [masks[i] for i in others], voxel_mm, tolerance=0,
                       bounds=bounds)
    return project_hull(extend_to_floor(hull, floor_reach_mm), cameras[index])


def frame_hull_silhouettes(cameras: Sequence[Camera], masks: Sequence[np.ndarray], *,
                           voxel_mm: float = HULL_VOXEL_MM, bounds=None, floor_reach_mm: float = FLOOR_REACH_MM,
                           min_views: int = MIN_OTHER_VIEWS) -> list[np.ndarray | None]:
    """:func:`other_views_silhouette` for every view of one frame; bounds default to the whole rig's.

    The views with a subject are carved together (:func:`~hoitrack_cli.render.hull.leave_one_out_hulls`:
    each grid projected into each camera once, the same hulls as one carving per view); a view
    with an empty mask gets :func:`other_views_silhouette` itself.
    """
    bounds = default_hull_bounds(cameras) if bounds is None else bounds
    usable = [i for i in range(len(cameras)) if np.any(masks[i])]
    hulls = {}
    if len(usable) - 1 >= max(min_views, 1):
        carved = leave_one_out_hulls([cameras[i] for i in usable], [masks[i] for i in usable], voxel_mm, bounds=bounds)
        hulls = dict(zip(usable, carved))
    return [project_hull(extend_to_floor(hulls[i], floor_reach_mm), cameras[i]) if i in hulls else
            other_views_silhouette(cameras, masks, i, voxel_mm=voxel_mm, bounds=bounds,
                                   floor_reach_mm=floor_reach_mm, min_views=min_views)
            for i in range(len(cameras))]


def components(mask: np.ndarray) -> int:
    """Number of 8-connected components of a bool (H, W) mask."""
    return int(cv2.connectedComponents(np.asarray(mask, dtype=np.uint8), connectivity=8)[0] - 1)


def agreement(mask: np.ndarray, hull: np.ndarray | None) -> float | None:
    """IoU of a mask (H, W) and its hull silhouette (H, W); None without a hull; 1 when both are empty."""
    if hull is None:
        return None
    union = np.count_nonzero(mask | hull)
    return 1.0 if union == 0 else float(np.count_nonzero(mask & hull) / union)


def refine_mask(mask: np.ndarray, hull: np.ndarray | None,
                support_fraction: float = SUPPORT_FRACTION) -> np.ndarray:
    """Drop unsupported components of ``mask`` and fill its holes inside ``hull`` (module docstring).

    Parameters
    ----------
    mask, hull : ndarray of bool, shape (H, W)
        The view's mask and the other views' hull silhouette in it; ``hull`` None = no change.
    support_fraction : float
        A component is kept when at least this fraction of its pixels lies inside ``hull``.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    mask = np.asarray(mask, dtype=bool)
    if hull is None:
        return mask.copy()
    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    size = np.bincount(labels.ravel(), minlength=count)
    inside = np.bincount(labels[hull], minlength=count)
    keep = inside >= support_fraction * size
    keep[0] = False  # the background label
    kept = keep[labels]
    outline = np.zeros(mask.shape, dtype=np.uint8)
    contours, _ = cv2.findContours(kept.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(outline, contours, -1, 1, thickness=cv2.FILLED)
    return kept | (outline.astype(bool) & hull)


# --------------------------------------------------------------------------------------------
# Captures
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameQuality:
    """One view's mask in one frame: ``area_px``, ``components``, ``agreement`` (None: no hull)."""

    area_px: int
    components: int
    agreement: float | None

    def to_dict(self) -> dict:
        return {"area_px": self.area_px, "components": self.components, "agreement": self.agreement}


@dataclass(frozen=True)
class QualityReport:
    """Per view (keys) the :class:`FrameQuality` of each frame (index = frame), and the seconds taken."""

    views: dict[str, list[FrameQuality]] = field(default_factory=dict)
    frames: tuple[int, ...] = ()
    seconds: float = 0.0

    def low(self, threshold: float = AGREEMENT_WARNING) -> list[tuple[str, int, float]]:
        """``(view, frame, agreement)`` of every mask whose agreement is below ``threshold``."""
        return [(view, frame, q.agreement) for view, rows in self.views.items()
                for frame, q in zip(self.frames, rows) if q.agreement is not None and q.agreement < threshold]

    def to_dict(self) -> dict:
        return {"frames": list(self.frames), "seconds": self.seconds,
                "views": {view: [q.to_dict() for q in rows] for view, rows in self.views.items()}}


def _silhouette_path(root: Path, view: str, frame: int) -> Path:
    return root / view / "silhouette" / f"{frame:06d}.png"


def _read_frame(root: Path, rig: Rig, frame: int) -> list[np.ndarray]:
    masks = []
    for camera in rig:
        path = _silhouette_path(root, camera.name, frame)
        try:
            masks.append(read_mask(path, camera.size))
        except CaptureError as exc:
            raise CaptureError(f"{path}: view {camera.name}, frame {frame}: {exc}") from None
    return masks


def _rig(root: Path) -> Rig:
    path = root / CALIBRATION_FILE
    if not path.is_file():
        raise CaptureError(f"{path}: no calibration: the hull needs the cameras")
    rig = read_calibration(path)
    if len(rig) < MIN_OTHER_VIEWS + 1:
        raise CaptureError(f"{path}: {len(rig)} cameras; the hull of the other views needs at least "
                           f"{MIN_OTHER_VIEWS + 1}")
    return rig


def _frame_count(root: Path, rig: Rig) -> int:
    counts = {c.name: len(list((root / c.name / "silhouette").glob("[0-9]" * 6 + ".png"))) for c in rig}
    if len(set(counts.values())) != 1 or not next(iter(counts.values())):
        raise CaptureError(f"{root}: silhouette masks per view differ or are missing: "
                           + ", ".join(f"{v} {n}" for v, n in counts.items()))
    return next(iter(counts.values()))


def refine_capture(capture_dir: str | Path, *, progress: Callable[[int, int], None] | None = None,
                   **options) -> dict[str, dict[str, int]]:
    """Refine every view's silhouettes of a capture by the other views' hull, rewriting the files.

    Parameters
    ----------
    capture_dir : str or Path
        With ``calibration.yaml`` (3 cameras or more) and ``<view>/silhouette/NNNNNN.png`` for every camera.
    progress : callable, optional
        ``progress(done, total)`` after each frame.
    **options
        Of :func:`other_views_silhouette` (``voxel_mm``, ``floor_reach_mm``, ``min_views``).

    Returns
    -------
    dict
        Per view ``{"filled_px", "dropped_px", "frames_changed", "frames_without_hull"}``.

    Raises
    ------
    CaptureError
        Naming the file: no calibration, fewer than 3 cameras, missing or unreadable masks (view, frame).
    """
    root = Path(capture_dir)
    rig = _rig(root)
    n = _frame_count(root, rig)
    cameras = list(rig)
    totals = {c.name: {"filled_px": 0, "dropped_px": 0, "frames_changed": 0, "frames_without_hull": 0}
              for c in cameras}
    for frame in range(n):
        masks = _read_frame(root, rig, frame)
        for camera, mask, hull in zip(cameras, masks, frame_hull_silhouettes(cameras, masks, **options)):
            _apply_refinement(root, camera.name, frame, mask, hull, totals[camera.name])
        if progress is not None:
            progress(frame + 1, n)
    return totals


def _apply_refinement(root: Path, view: str, frame: int, mask: np.ndarray, hull, total: dict) -> None:
    if hull is None:
        total["frames_without_hull"] += 1
        return
    refined = refine_mask(mask, hull)
    filled, dropped = int(np.count_nonzero(refined & ~mask)), int(np.count_nonzero(mask & ~refined))
    if filled or dropped:
        total["filled_px"] += filled
        total["dropped_px"] += dropped
        total["frames_changed"] += 1
        path = _silhouette_path(root, view, frame)
        temporary = path.with_name(f".{path.name}.tmp")  # whole files only, as extract_masks writes them
        write_mask(temporary, refined)
        temporary.replace(path)


def mask_quality(capture_dir: str | Path, frames: Sequence[int] | None = None, **options) -> QualityReport:
    """Area, components and agreement of every view's silhouette in ``frames`` (default: all).

    Raises
    ------
    CaptureError
        As :func:`refine_capture`; a frame index out of range.
    """
    import time

    start = time.perf_counter()
    root = Path(capture_dir)
    rig = _rig(root)
    n = _frame_count(root, rig)
    frames = tuple(range(n)) if frames is None else tuple(int(f) for f in frames)
    if any(not 0 <= f < n for f in frames):
        raise CaptureError(f"{root}: frames {list(frames)} out of range 0..{n - 1}")
    cameras = list(rig)
    rows: dict[str, list[FrameQuality]] = {c.name: [] for c in cameras}
    for frame in frames:
        masks = _read_frame(root, rig, frame)
        for camera, mask, hull in zip(cameras, masks, frame_hull_silhouettes(cameras, masks, **options)):
            rows[camera.name].append(FrameQuality(int(mask.sum()), components(mask), agreement(mask, hull)))
    return QualityReport(rows, frames, time.perf_counter() - start)


def sampled_frames(count: int, n: int) -> list[int]:
    """``count`` frame indices spread evenly over ``n`` frames (all when fewer)."""
    return np.unique(np.linspace(0, n - 1, min(count, n)).round().astype(int)).tolist()


def write_report_png(capture_dir: str | Path, report: QualityReport, path: str | Path, *, columns: int = 4,
                     frame_images: Callable[[str, list[int]], list[np.ndarray] | None] | None = None,
                     tile_width: int = 240) -> Path:
    """Tile masks over their frames: views in rows, ``columns`` frames (evenly sampled) in columns.

    Each tile is the frame darkened to 40 % with the mask in full brightness tinted green (the mask
    alone, white on black, when ``frame_images`` gives None), the view and frame, the area and the
    agreement printed on it; a tile whose agreement is below :data:`AGREEMENT_WARNING` is framed red.
    ``frame_images(view, frames)`` returns the BGR (H, W, 3) images of those frames, or None.
    """
    root = Path(capture_dir)
    rig = _rig(root)
    chosen = [report.frames[i] for i in sampled_frames(columns, len(report.frames))]
    rows = []
    for camera in rig:
        images = frame_images(camera.name, chosen) if frame_images is not None else None
        tiles = []
        for k, frame in enumerate(chosen):
            mask = read_mask(_silhouette_path(root, camera.name, frame), camera.size)
            q = report.views[camera.name][report.frames.index(frame)]
            tiles.append(_tile(mask, None if images is None else images[k], camera.name, frame, q, tile_width))
        rows.append(np.hstack(tiles))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.vstack(rows)):
        raise CaptureError(f"{path}: cannot write the report image")
    return path


def _tile(mask: np.ndarray, image: np.ndarray | None, view: str, frame: int, q: FrameQuality,
          width: int) -> np.ndarray:
    if image is None:
        tile = np.repeat(mask[..., None] * np.uint8(255), 3, axis=2)
    else:
        tile = (image * 0.4).astype(np.uint8)
        tile[mask] = (0.5 * image[mask] + 0.5 * np.array([60, 220, 60])).astype(np.uint8)
    scale = width / mask.shape[1]
    tile = cv2.resize(tile, (width, int(round(mask.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    low = q.agreement is not None and q.agreement < AGREEMENT_WARNING
    text = f"IoU {q.agreement:.2f}" if q.agreement is not None else "IoU -"
    for line, y in ((f"{view} f{frame}", 16), (f"{q.area_px} px, {q.components} comp", 34), (text, 52)):
        cv2.putText(tile, line, (5, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(tile, line, (5, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.rectangle(tile, (0, 0), (tile.shape[1] - 1, tile.shape[0] - 1), (0, 0, 255) if low else (80, 80, 80), 2)
    return tile
