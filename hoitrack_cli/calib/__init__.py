"""Calibration file formats. Each reader returns a :class:`hoitrack_cli.camera.Rig` in mm."""

from .native import read_calibration, write_calibration

__all__ = ["read_calibration", "write_calibration"]
