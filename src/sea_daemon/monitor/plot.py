"""Terminal plots for the dashboard: braille line plots (2x4 dots per cell) and block sparklines.

Pure functions from numbers to screen lines. Each series is resampled to one min/max pair per
dot column, so fast oscillation shows as a filled band rather than aliasing away, and each
column is joined to the previous one's middle so lines stay continuous. Where series overlap in
a cell the later one's colour wins; the dots of all series are kept. numpy does the per-dot
work, so a 120 x 14 cell plot of three series costs well under a millisecond.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sea_daemon.monitor.screen import Line

#: Braille dot bits 0..7 (U+2800 + bits) as indices into a cell's dots listed column by column
#: (column 0 rows 0..3, then column 1): dots 1-2-3 and 4-5-6 of each column, then 7 and 8.
BIT_ORDER = [0, 1, 2, 4, 5, 6, 3, 7]
SPARK_CHARS = " ▁▂▃▄▅▆▇█"

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Series:
    """One line of a plot: samples (oldest first, nan for gaps) and its rich style."""

    label: str
    values: Sequence[float] | FloatArray
    style: str


def finite_range(series: Sequence[Series]) -> tuple[float, float] | None:
    """Smallest and largest finite sample of all series, or None if there is none."""
    parts = [np.asarray(s.values, dtype=np.float64) for s in series]
    parts = [p[np.isfinite(p)] for p in parts if len(p)]
    parts = [p for p in parts if len(p)]
    if not parts:
        return None
    return min(float(p.min()) for p in parts), max(float(p.max()) for p in parts)


def nice_range(lo: float, hi: float, min_span: float) -> tuple[float, float]:
    """Widen [lo, hi] to at least `min_span` around its middle, with 5 % headroom each side."""
    span = hi - lo
    if span < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi, span = mid - 0.5 * min_span, mid + 0.5 * min_span, min_span
    pad = 0.05 * span
    return lo - pad, hi + pad


def columns(values: Sequence[float] | FloatArray, n_cols: int) -> tuple[FloatArray, FloatArray]:
    """Min and max of the samples in each of `n_cols` columns (nan: none); newest at the right."""
    v = np.asarray(values, dtype=np.float64)
    v = np.where(np.isfinite(v), v, np.nan)
    n = len(v)
    lo = np.full(n_cols, np.nan)
    hi = np.full(n_cols, np.nan)
    if n == 0:
        return lo, hi
    if n <= n_cols:  # fewer samples than columns: they fill the right end
        lo[n_cols - n :] = v
        hi[n_cols - n :] = v
        return lo, hi
    edges = (np.arange(n_cols) * n) // n_cols
    with np.errstate(invalid="ignore"):
        return np.fmin.reduceat(v, edges), np.fmax.reduceat(v, edges)


def _dot_mask(
    values: Sequence[float] | FloatArray, n_x: int, n_y: int, lo: float, hi: float
) -> npt.NDArray[np.bool_]:
    """Which of the n_y x n_x dots one series lights."""
    cmin, cmax = columns(values, n_x)
    scale = (n_y - 1) / (hi - lo) if hi > lo else 0.0
    valid = np.isfinite(cmin)
    with np.errstate(invalid="ignore"):
        top = np.clip(np.rint((hi - cmax) * scale), 0, n_y - 1)
        bottom = np.clip(np.rint((hi - cmin) * scale), 0, n_y - 1)
        mid = np.clip(np.rint((hi - 0.5 * (cmin + cmax)) * scale), 0, n_y - 1)
    prev = np.concatenate(([np.nan], mid[:-1]))
    join = valid & np.isfinite(prev)
    top = np.where(join, np.minimum(top, prev), top)
    bottom = np.where(join, np.maximum(bottom, prev), bottom)
    rows = np.arange(n_y)[:, None]
    with np.errstate(invalid="ignore"):
        mask: npt.NDArray[np.bool_] = (rows >= top[None, :]) & (rows <= bottom[None, :]) & valid[None, :]
    return mask


def braille_plot(series: Sequence[Series], width: int, height: int, lo: float, hi: float) -> list[Line]:
    """`height` lines of `width` braille cells plotting `series` on the y range [lo, hi]."""
    width, height = max(1, width), max(1, height)
    n_x, n_y = 2 * width, 4 * height
    total = np.zeros((height, width), dtype=np.int64)
    owner = np.full((height, width), -1, dtype=np.int64)
    for k, s in enumerate(series):
        mask = _dot_mask(s.values, n_x, n_y, lo, hi)
        # (n_y, n_x) -> (height, width, 8 dots in braille bit order) -> one byte per cell
        dots = mask.reshape(height, 4, width, 2).transpose(0, 2, 3, 1).reshape(height, width, 8)
        cell = np.packbits(dots[..., BIT_ORDER], axis=-1, bitorder="little")[..., 0].astype(np.int64)
        total |= cell
        owner[cell > 0] = k
    styles = [s.style for s in series]
    codes = np.where(total > 0, 0x2800 + total, 0x20).astype("<u4")
    # a blank cell looks the same in any colour: it takes its left neighbour's (fewer segments)
    cols = np.broadcast_to(np.arange(width), (height, width))
    idx = np.maximum.accumulate(np.where(owner >= 0, cols, 0), axis=1)
    owner = np.where(owner >= 0, owner, np.take_along_axis(owner, idx, axis=1))
    changes = owner[:, 1:] != owner[:, :-1]
    lines = []
    for cy in range(height):
        chars = codes[cy].tobytes().decode("utf-32-le")
        own = owner[cy].tolist()
        cuts = [0, *(np.flatnonzero(changes[cy]) + 1).tolist(), width]
        line = Line()
        for a, b in itertools.pairwise(cuts):
            k = own[a]
            line.add(chars[a:b], styles[k] if k >= 0 else "")
        lines.append(line)
    return lines


def sparkline(
    values: Sequence[float] | FloatArray, width: int, lo: float | None = None, hi: float | None = None
) -> str:
    """A one-line block sparkline of the newest samples (max per column), `width` characters."""
    width = max(1, width)
    _, peaks = columns(values, width)
    ok = np.isfinite(peaks)
    if not ok.any():
        return " " * width
    lo = float(peaks[ok].min()) if lo is None else lo
    hi = float(peaks[ok].max()) if hi is None else hi
    top = len(SPARK_CHARS) - 1
    span = hi - lo
    with np.errstate(invalid="ignore"):
        levels = np.full(width, top // 2) if span <= 0 else np.rint((peaks - lo) / span * (top - 1)) + 1
    levels = np.clip(np.nan_to_num(levels, nan=0), 1, top)
    return "".join(
        SPARK_CHARS[int(lv)] if f else " " for lv, f in zip(levels.tolist(), ok.tolist(), strict=True)
    )
