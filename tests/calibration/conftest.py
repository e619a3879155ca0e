"""Fixtures of the calibration tests (defined in calib_helpers)."""

from calib_helpers import bench, e2e

__all__ = ["bench", "e2e"]
