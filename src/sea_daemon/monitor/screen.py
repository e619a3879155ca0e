"""A cheap screen model for the dashboard: lines of styled segments, boxes, and a rich renderable.

rich's Table, Panel and Text re-measure and re-wrap everything on every frame, which cost about
15 ms a frame (15 % of a core at 10 Hz). The dashboard's layout is fixed-width, so it builds
each screen line once from segments of known width (every character it uses is one cell wide)
and hands rich a `Frame`, which only turns styles into escape codes.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import lru_cache

from rich.console import Console, ConsoleOptions, RenderResult
from rich.segment import Segment
from rich.style import Style


@lru_cache(maxsize=512)
def style(spec: str) -> Style | None:
    """A parsed rich style, cached ('' is no style)."""
    return Style.parse(spec) if spec else None


class Line:
    """One screen line: text segments with styles; `cells` is its width in terminal cells."""

    __slots__ = ("cells", "segments")

    def __init__(self, text: str = "", spec: str = "") -> None:
        self.segments: list[Segment] = []
        self.cells = 0
        if text:
            self.add(text, spec)

    def add(self, text: str, spec: str = "") -> Line:
        """Append `text` in style `spec`; returns self for chaining."""
        if text:
            self.segments.append(Segment(text, style(spec)))
            self.cells += len(text)
        return self

    def extend(self, other: Line) -> Line:
        """Append another line's segments."""
        self.segments.extend(other.segments)
        self.cells += other.cells
        return self

    def fit(self, width: int) -> Line:
        """This line cropped (last cell '~' when cut) or padded with spaces to exactly `width`."""
        if self.cells == width:
            return self
        out = Line()
        if self.cells < width:
            out.segments = [*self.segments, Segment(" " * (width - self.cells))]
            out.cells = width
            return out
        room = width
        for seg in self.segments:
            n = len(seg.text)
            if n < room:
                out.segments.append(seg)
                room -= n
                continue
            text = seg.text[:room] if n == room else seg.text[: max(0, room - 1)] + "~"
            out.segments.append(Segment(text, seg.style))
            break
        out.cells = width
        return out

    @property
    def plain(self) -> str:
        """The text without styles."""
        return "".join(s.text for s in self.segments)


def boxed(title: str, body: Iterable[Line], width: int, border: str = "blue") -> list[Line]:
    """`body` inside a rounded box of total `width` cells with `title` in the top edge."""
    inner = max(1, width - 4)
    title = title[: max(0, width - 6)]
    top = Line("╭─ ", border).add(title, "bold").add(" " + "─" * max(0, width - 5 - len(title)) + "╮", border)
    lines = [top.fit(width)]
    for row in body:
        lines.append(Line("│ ", border).extend(row.fit(inner)).add(" │", border))
    lines.append(Line("╰" + "─" * max(0, width - 2) + "╯", border))
    return lines


def side_by_side(left: list[Line], left_width: int, right: list[Line], right_width: int) -> list[Line]:
    """Two columns of lines next to each other (the shorter one padded with blank lines)."""
    n = max(len(left), len(right))
    blank = Line()
    return [
        Line()
        .extend((left[i] if i < len(left) else blank).fit(left_width))
        .extend((right[i] if i < len(right) else blank).fit(right_width))
        for i in range(n)
    ]


class Frame:
    """A whole screen as a rich renderable: the lines, cropped or padded to the console's width."""

    def __init__(self, lines: list[Line]) -> None:
        self.lines = lines

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width = options.max_width
        height = options.height or len(self.lines)
        newline = Segment.line()
        for line in self.lines[:height]:
            yield from line.fit(width).segments
            yield newline

    @property
    def plain(self) -> str:
        """The screen as plain text, one line per row (for tests and captures)."""
        return "\n".join(line.plain for line in self.lines)
