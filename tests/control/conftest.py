"""Fixtures of the control tests (defined in control_helpers)."""

from control_helpers import bench_recording

__all__ = ["bench_recording"]
