"""Pictures for people: contact sheets of captures (more plots arrive with evaluation).

Colours: silhouette (foreground) light grey, object mask red on top, as in the paper's figures
where the object is drawn in red.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .capture import Capture
from .errors import CaptureError

SILHOUETTE_BGR = (200, 200, 200)
OBJECT_BGR = (40, 40, 230)
LABEL_BGR = (80, 220, 80)


def mask_tile(silhouette: np.ndarray, object_mask: np.ndarray | None, label: str) -> np.ndarray:
    """One view's masks as a BGR image with a label in the top-left corner, shape (H, W, 3)."""
    tile = np.zeros(silhouette.shape + (3,), dtype=np.uint8)
    tile[silhouette] = SILHOUETTE_BGR
    if object_mask is not None:
        tile[object_mask] = OBJECT_BGR
    scale = max(0.35, silhouette.shape[1] / 900.0)
    cv2.putText(tile, label, (4, int(16 * scale / 0.45)), cv2.FONT_HERSHEY_SIMPLEX, scale, LABEL_BGR, 1, cv2.LINE_AA)
    return tile


def contact_sheet(
    captures: Sequence[Capture],
    views: Sequence[str] | None = None,
    frame: int | None = None,
    tile_width: int = 300,
) -> np.ndarray:
    """A grid of mask tiles: one row per capture (one frame), one column per view.

    Parameters
    ----------
    captures : sequence of Capture
    views : sequence of str, optional
        View names (default: up to four views spread over each capture's rig).
    frame : int, optional
        Frame index (default: each capture's middle frame).
    tile_width : int
        Pixel width of each tile; heights keep the views' aspect.

    Returns
    -------
    ndarray of uint8, shape (rows * H, columns * W, 3), BGR
    """
    rows = []
    for capture in captures:
        names = list(views) if views else _spread(capture.views, 4)
        missing = [v for v in names if v not in capture.views]
        if missing:
            raise CaptureError(f"{capture.root}: no view(s) {', '.join(missing)} (views: {', '.join(capture.views)})")
        index = capture.frame_count // 2 if frame is None else frame
        if not 0 <= index < capture.frame_count:
            raise CaptureError(f"{capture.root}: frame {index} out of range (0..{capture.frame_count - 1})")
        tiles = []
        for view in names:
            obj = capture.object_mask(view, index) if capture.has_object_masks else None
            tile = mask_tile(capture.silhouette(view, index), obj, f"{capture.root.name} {view} #{index}")
            height = int(round(tile.shape[0] * tile_width / tile.shape[1]))
            tiles.append(cv2.resize(tile, (tile_width, height), interpolation=cv2.INTER_AREA))
        rows.append(_hstack_padded(tiles))
    width = max(row.shape[1] for row in rows)
    return np.vstack([np.pad(row, ((0, 0), (0, width - row.shape[1]), (0, 0))) for row in rows])


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write a BGR image as PNG, creating the parent folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: could not write the image")


def _spread(names: Sequence[str], count: int) -> list[str]:
    if len(names) <= count:
        return list(names)
    return [names[int(round(i * len(names) / count))] for i in range(count)]


def _hstack_padded(tiles: list[np.ndarray]) -> np.ndarray:
    height = max(t.shape[0] for t in tiles)
    return np.hstack([np.pad(t, ((0, height - t.shape[0]), (0, 2), (0, 0))) for t in tiles])
