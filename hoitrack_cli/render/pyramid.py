"""A mask pyramid: observed silhouettes and cameras at 2x, 4x, ... reduced resolution.

The span kernel's cost grows with the rows it scans (:mod:`hoitrack_cli.render.spans`), so an
early annealing layer scored on a coarser pixel grid is cheaper: level k halves the rows k times.
Each level is an exact problem of its own, not an approximation of level 0: the kernel run on the
level-k camera against the level-k mask gives the exact counts of that grid, and the tests hold it
to the dense ray caster on the same camera and mask, as at full resolution.

Definitions (``b = 2^k``)
-------------------------
- **Grid.** Level-k pixel ``(R, C)`` is the block of full-resolution pixels with rows
  ``b R .. b R + b - 1`` and columns ``b C .. b C + b - 1``; the level is
  ``ceil(W / b) x ceil(H / b)`` pixels, the last block row/column partial when ``b`` does not
  divide the size.
- **Mask.** A level-k pixel is foreground iff at least half of its block's pixels that lie in the
  image are (``2 * count >= n``; ties count as foreground). This keeps the area of a silhouette
  (an edge cuts a block at a uniformly distributed offset, and the block goes with its majority)
  where "any" would grow it by half a coarse pixel all round.
- **Camera.** The level-k pixel centre ``(U, V)`` is the centre of its block, the full-resolution
  point ``(b U + (b - 1) / 2, b V + (b - 1) / 2)``; so ``u_k = (u + 0.5) / b - 0.5``: the
  intrinsics ``fx, s, fy`` are divided by ``b`` and ``c_k = (c + 0.5) / b - 0.5``. Distortion acts
  on normalised coordinates and is unchanged, as are R and t.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..core.camera import Camera
from .spans import ObservedMask

MAX_LEVEL = 4


def _check_level(level) -> int:
    if isinstance(level, bool) or int(level) != level or not 0 <= level <= MAX_LEVEL:
        raise ValueError(f"pyramid level must be an integer in 0..{MAX_LEVEL}, got {level!r}")
    return int(level)


def reduce_mask(mask: np.ndarray, level: int) -> np.ndarray:
    """The level-k mask of a full-resolution mask (see the module docstring).

    Parameters
    ----------
    mask : ndarray of shape (H, W)
        Nonzero = foreground.
    level : int
        0 returns the mask as bool.

    Returns
    -------
    ndarray of bool, shape (ceil(H / 2^k), ceil(W / 2^k))
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"Invalid mask shape {mask.shape}: expected (H, W).")
    block = 1 << _check_level(level)
    mask = mask.astype(bool)
    if block == 1:
        return mask
    height, width = mask.shape
    rows, cols = -(-height // block), -(-width // block)
    padded = np.zeros((rows * block, cols * block), dtype=np.uint8)
    padded[:height, :width] = mask
    # Block counts as b + b strided slice sums (rows, then columns): ~20x faster than a sum over
    # the axes of a (rows, b, cols, b) view, which the per-frame pipeline pays on every view.
    tall = padded[0::block].astype(np.uint16)  # holds b * b <= 256 (MAX_LEVEL 4)
    for i in range(1, block):
        tall += padded[i::block]
    counts = tall[:, 0::block].copy()
    for j in range(1, block):
        counts += tall[:, j::block]
    # pixels of each block inside the image: the block's rows in the image x its columns
    block_rows = np.minimum(block, height - block * np.arange(rows))
    block_cols = np.minimum(block, width - block * np.arange(cols))
    return 2 * counts.astype(np.int32) >= block_rows[:, None] * block_cols[None, :]


def level_camera(camera: Camera, level: int) -> Camera:
    """The camera of pyramid level k: the same rays, the level-k pixel grid (module docstring)."""
    if _check_level(level) == 0:
        return camera
    return _level_camera(_camera_key(camera), _check_level(level))


def _camera_key(camera: Camera) -> tuple:
    return (camera.name, tuple(camera.size), camera.K.tobytes(), camera.dist.tobytes(), camera.R.tobytes(),
            camera.t.tobytes())


@functools.lru_cache(maxsize=256)  # a Camera checks its rotation on construction: ~tens of us
def _level_camera(key: tuple, level: int) -> Camera:
    name, (width, height), K, dist, R, t = key
    K = np.frombuffer(K).reshape(3, 3)
    dist, R, t = np.frombuffer(dist), np.frombuffer(R).reshape(3, 3), np.frombuffer(t)
    block = float(1 << level)
    scaled = K.copy()
    scaled[0, 0], scaled[0, 1], scaled[1, 1] = K[0, 0] / block, K[0, 1] / block, K[1, 1] / block
    scaled[0, 2] = (K[0, 2] + 0.5) / block - 0.5
    scaled[1, 2] = (K[1, 2] + 0.5) / block - 0.5
    size = (-(-width // int(block)), -(-height // int(block)))
    return Camera(f"{name} (pyramid level {level})", size, scaled, dist.copy(), R.copy(), t.copy())


@dataclass(frozen=True)
class MaskPyramid:
    """An observed silhouette prepared for overlap counting at levels 0..L-1.

    Attributes
    ----------
    levels : tuple of ObservedMask
        ``levels[k]`` is :func:`reduce_mask` at level k; ``levels[0]`` the full-resolution mask.
    """

    levels: tuple[ObservedMask, ...]

    @classmethod
    def from_mask(cls, mask: np.ndarray, n_levels: int = 3) -> MaskPyramid:
        """Parameters: mask : ndarray of shape (H, W), nonzero = foreground; n_levels : 1..MAX_LEVEL + 1."""
        if isinstance(n_levels, bool) or int(n_levels) != n_levels or not 1 <= n_levels <= MAX_LEVEL + 1:
            raise ValueError(f"n_levels must be an integer in 1..{MAX_LEVEL + 1}, got {n_levels!r}")
        return cls(tuple(ObservedMask.from_mask(reduce_mask(mask, k)) for k in range(int(n_levels))))

    @property
    def shape(self) -> tuple[int, int]:
        """The full-resolution ``(H, W)``."""
        return self.levels[0].shape

    @property
    def area(self) -> int:
        """Foreground pixels at full resolution."""
        return self.levels[0].area

    def level(self, k: int) -> ObservedMask:
        """The level-k mask; a clear error when the pyramid was built with fewer levels."""
        k = _check_level(k)
        if k >= len(self.levels):
            raise ValueError(f"pyramid level {k} asked of a mask pyramid with levels 0..{len(self.levels) - 1}")
        return self.levels[k]


def full_resolution(observed: ObservedMask | MaskPyramid) -> ObservedMask:
    """The full-resolution mask of an observation, a pyramid's level 0."""
    return observed.level(0) if isinstance(observed, MaskPyramid) else observed
