"""Braille plots and sparklines: the dots land where the numbers say, colours follow series."""

from __future__ import annotations

import itertools
import math

import numpy as np

from sea_daemon.monitor.plot import Series, braille_plot, columns, finite_range, nice_range, sparkline
from sea_daemon.monitor.screen import Line


def _bits(lines: list[Line]) -> np.ndarray:
    """The braille dot bits of every cell (0 for a blank)."""
    return np.array([[0 if ch == " " else ord(ch) - 0x2800 for ch in line.plain] for line in lines])


def _lit_rows(lines: list[Line]) -> list[list[int]]:
    """Per dot column, the dot rows (0 = top) that are lit."""
    order = [
        (0, 0, 0x01),
        (1, 0, 0x02),
        (2, 0, 0x04),
        (3, 0, 0x40),
        (0, 1, 0x08),
        (1, 1, 0x10),
        (2, 1, 0x20),
        (3, 1, 0x80),
    ]
    bits = _bits(lines)
    height, width = bits.shape
    out: list[list[int]] = [[] for _ in range(2 * width)]
    for cy in range(height):
        for cx in range(width):
            for r, c, bit in order:
                if bits[cy, cx] & bit:
                    out[2 * cx + c].append(4 * cy + r)
    return [sorted(rows) for rows in out]


def test_the_extreme_dots_are_the_braille_corners() -> None:
    top = braille_plot([Series("a", [1.0, 1.0], "")], 1, 1, 0.0, 1.0)
    bottom = braille_plot([Series("a", [0.0, 0.0], "")], 1, 1, 0.0, 1.0)
    assert top[0].plain == chr(0x2800 + 0x01 + 0x08)  # dots 1 and 4: the top row
    assert bottom[0].plain == chr(0x2800 + 0x40 + 0x80)  # dots 7 and 8: the bottom row


def test_a_ramp_climbs_one_dot_row_per_step_and_stays_connected() -> None:
    width, height = 8, 2  # 16 x 8 dots
    values = np.linspace(0.0, 1.0, 16)
    rows = _lit_rows(braille_plot([Series("ramp", values, "")], width, height, 0.0, 1.0))
    tops = [min(r) for r in rows]
    assert tops[0] == 7 and tops[-1] == 0
    assert all(a >= b for a, b in itertools.pairwise(tops))  # it never goes down
    for a, b in itertools.pairwise(rows):  # each column touches the previous one
        assert min(b) <= max(a) + 1 and max(b) >= min(a) - 1


def test_fast_oscillation_shows_as_a_band_not_aliasing() -> None:
    # 1000 samples alternating +-1 onto 20 dot columns: every column spans the whole height
    values = [(-1.0) ** i for i in range(1000)]
    rows = _lit_rows(braille_plot([Series("osc", values, "")], 10, 2, -1.0, 1.0))
    assert all(r == list(range(8)) for r in rows)


def test_nan_is_a_gap_and_fewer_samples_fill_the_right_end() -> None:
    rows = _lit_rows(braille_plot([Series("a", [0.5, math.nan, 0.5], "")], 4, 1, 0.0, 1.0))
    lit = [i for i, r in enumerate(rows) if r]
    assert lit == [5, 7]  # the newest sample at the right edge, the gap unlit
    lo, hi = columns([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3)
    assert list(lo) == [1.0, 3.0, 5.0] and list(hi) == [2.0, 4.0, 6.0]


def test_the_later_series_owns_shared_cells_and_colours_them() -> None:
    a = Series("a", [0.0] * 8, "red")
    b = Series("b", [0.0] * 4 + [1.0] * 4, "green")
    line = braille_plot([a, b], 4, 1, 0.0, 1.0)[0]
    styles = [str(seg.style) for seg in line.segments]
    assert styles[-1] == "green"  # b is drawn last: its cells are green
    assert "red" not in styles  # a shares every cell with b in this plot
    both = braille_plot([b, a], 4, 1, 0.0, 1.0)[0]
    assert str(both.segments[0].style) == "red"  # now a is on top
    assert line.cells == 4 and both.cells == 4


def test_ranges_and_sparkline() -> None:
    assert finite_range([Series("a", [math.nan, 2.0, -1.0], ""), Series("b", [math.inf, 5.0], "")]) == (
        -1.0,
        5.0,
    )
    assert finite_range([Series("a", [math.nan], "")]) is None
    lo, hi = nice_range(1.0, 1.0, 0.5)
    assert hi - lo >= 0.5 and lo < 1.0 < hi
    s = sparkline(list(range(16)), 16, lo=0.0)
    assert len(s) == 16 and s[-1] == "█"
    assert list(s) == sorted(s, key=" ▁▂▃▄▅▆▇█".index)
    assert sparkline([], 5) == "     "
