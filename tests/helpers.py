"""Test utilities: small synthetic capture folders written to disk.

The cameras stand on a ring around the origin (world mm, Z up) and look at it, so every camera
centre and viewing direction is known in closed form.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np
import yaml

from hoitrack_cli.core.camera import Camera, Rig, look_at_rotation
from hoitrack_cli.core.geometry import make_transform
from hoitrack_cli.io.calib.native import write_calibration

RING_RADIUS_MM = 3000.0
RING_HEIGHT_MM = 1500.0


def look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """World-to-camera rotation of an OpenCV camera at ``center`` looking at ``target`` (rows:
    camera x right, y down, z forward in world coordinates), shape (3, 3)."""
    return look_at_rotation(center, target, up)


def make_camera(size, f, center, target, dist=np.zeros(5), name="cam", principal=None, up=(0.0, 0.0, 1.0)):
    """A camera at ``center`` looking at ``target`` with focal ``f`` px (principal point at the image
    centre unless given)."""
    width, height = size
    cx, cy = principal if principal is not None else ((width - 1) / 2, (height - 1) / 2)
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    center = np.asarray(center, dtype=np.float64)
    R = look_at(center, np.asarray(target, dtype=np.float64), np.asarray(up, dtype=np.float64))
    return Camera(name, size, K, dist, R, -R @ center)


def segment_transform(a, b):
    """A part transform whose local z runs from world point ``a`` to ``b``; returns (T (4, 4), length)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    z = (b - a) / np.linalg.norm(b - a)
    helper = np.array([0.3, 0.5, 0.7]) if abs(z @ [0.3, 0.5, 0.7]) < 0.8 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, helper)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, a
    return T, float(np.linalg.norm(b - a))


def ring_rig(n_cameras: int, size: tuple[int, int]) -> Rig:
    """``n_cameras`` cameras ``cam0..`` evenly on a ring of radius 3 m at 1.5 m, looking at the origin."""
    width, height = size
    K = np.array([[1.2 * width, 0.0, (width - 1) / 2], [0.0, 1.2 * width, (height - 1) / 2], [0.0, 0.0, 1.0]])
    cameras = {}
    for i in range(n_cameras):
        angle = 2 * np.pi * i / n_cameras
        center = np.array([RING_RADIUS_MM * np.cos(angle), RING_RADIUS_MM * np.sin(angle), RING_HEIGHT_MM])
        R = look_at(center, np.zeros(3))
        cameras[f"cam{i}"] = Camera(f"cam{i}", size, K, np.zeros(5), R, -R @ center)
    return Rig(cameras)


def rectangle_mask(size: tuple[int, int], frame: int, scale: float = 0.5) -> np.ndarray:
    """A uint8 0/255 mask of shape (H, W): a centred rectangle shifted one pixel per frame."""
    width, height = size
    mask = np.zeros((height, width), dtype=np.uint8)
    w, h = max(1, int(width * scale / 2)), max(1, int(height * scale / 2))
    x0, y0 = width // 2 - w // 2 + frame % 4, height // 2 - h // 2
    mask[y0 : y0 + h, x0 : x0 + w] = 255
    return mask


def mask_path(root: Path, view: str, frame: int, kind: str = "silhouette", suffix: str = ".png") -> Path:
    """``root/<view>/<kind>/<frame:06d><suffix>``."""
    return Path(root) / view / kind / f"{frame:06d}{suffix}"


def write_capture(
    root: str | Path,
    n_cameras: int = 3,
    n_frames: int = 4,
    size: tuple[int, int] = (64, 48),
    with_object: bool = True,
    meta: dict | None = None,
) -> Rig:
    """Write a valid capture folder.

    Parameters
    ----------
    root : str or Path
        Created if needed.
    n_cameras, n_frames : int
    size : tuple of int
        ``(width, height)`` of every camera.
    with_object : bool
        Also write ``<view>/object/`` masks.
    meta : dict, optional
        Written as ``capture.yaml`` when given.

    Returns
    -------
    Rig
        The cameras written to ``calibration.yaml``.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rig = ring_rig(n_cameras, size)
    write_calibration(rig, root / "calibration.yaml")
    if meta is not None:
        (root / "capture.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    kinds = ["silhouette", "object"] if with_object else ["silhouette"]
    for camera in rig:
        for kind in kinds:
            (root / camera.name / kind).mkdir(parents=True, exist_ok=True)
            scale = 0.5 if kind == "silhouette" else 0.2
            for frame in range(n_frames):
                cv2.imwrite(str(mask_path(root, camera.name, frame, kind)), rectangle_mask(size, frame, scale))
    return rig


def calib_cli():
    """Invoke ``hoitrack calib ...`` through typer's runner: ``run("calib", "import", ...)``.

    The calib group mounted on a bare root group, as :mod:`hoitrack_cli.cli.app` mounts it, so
    the tests of the calibration commands need not build the whole app.
    """
    import typer
    from typer.testing import CliRunner

    from hoitrack_cli.cli.calib import calib_app

    app = typer.Typer()
    app.add_typer(calib_app, name="calib")

    @app.callback()
    def _root():  # a group, as in hoitrack_cli.cli.app
        pass

    runner = CliRunner()
    return lambda *args: runner.invoke(app, [str(a) for a in args])


def results_datasets(path: Path, *, checkpoint: bool = False) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file by its path, read whole; ``/checkpoint`` (the filters' state,
    not results) only with ``checkpoint``. For byte-for-byte comparisons of two runs."""
    out = {}

    def read(name, item):
        if isinstance(item, h5py.Dataset) and (checkpoint or not name.startswith("checkpoint")):
            out[name] = item[()]

    with h5py.File(path, "r") as f:
        f.visititems(read)
    return out


def interrupt_after(frames: int):
    """A ``run_plan`` progress callback that interrupts the run (KeyboardInterrupt, as Ctrl-C)
    once ``frames`` rows are written."""

    def progress(step):
        if step.done == frames:
            raise KeyboardInterrupt

    return progress


def stick_through(point, axis, coordinate) -> np.ndarray:
    """Stick transform (4, 4) with local z along ``axis`` and ``point`` at ``coordinate`` (mm) on it."""
    z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=1), np.asarray(point) - coordinate * z)
