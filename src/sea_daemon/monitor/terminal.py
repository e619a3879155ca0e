"""The dashboard's output: rich's alternate screen, redrawing only the lines that changed.

rich.live.Live re-measures and re-crops every segment of the screen on every refresh (about
1.7 ms a frame here, a third of the dashboard's CPU at 10 Hz) and rewrites all of it. The
dashboard's lines are already cut to the terminal's width, so this writer turns each line into
escape codes with rich's own `Style.render` (honouring the console's colour system and
NO_COLOR), and sends only lines that differ from the previous frame, each at its absolute
position. A size change clears the screen and redraws everything.
"""

from __future__ import annotations

from functools import lru_cache
from types import TracebackType

from rich.color import ColorSystem
from rich.console import Console
from rich.style import Style

from sea_daemon.monitor.screen import Frame, Line

COLOR_SYSTEMS = {
    "standard": ColorSystem.STANDARD,
    "256": ColorSystem.EIGHT_BIT,
    "truecolor": ColorSystem.TRUECOLOR,
    "windows": ColorSystem.WINDOWS,
}


@lru_cache(maxsize=512)
def _without_color(style: Style) -> Style:
    return style.without_color


class FullScreen:
    """A context manager owning the terminal's alternate screen; `draw` shows one frame."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.color_system = COLOR_SYSTEMS.get(console.color_system or "")
        self.no_color = console.no_color
        self._previous: list[str] = []
        self._size: tuple[int, int] | None = None
        self.bytes_written = 0

    def __enter__(self) -> FullScreen:
        self.console.set_alt_screen(True)
        self.console.show_cursor(False)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.console.show_cursor(True)
        self.console.set_alt_screen(False)
        self.console.file.flush()

    def ansi(self, line: Line) -> str:
        """One line as text with escape codes (none without a colour system)."""
        cs = self.color_system
        if cs is None:
            return line.plain
        out = []
        for seg in line.segments:
            style = seg.style
            if style is None:
                out.append(seg.text)
                continue
            if self.no_color:
                style = _without_color(style)
            out.append(style.render(seg.text, color_system=cs))
        return "".join(out)

    def draw(self, frame: Frame, width: int, height: int) -> None:
        """Show `frame` on a `width` x `height` terminal, writing only the lines that changed."""
        out: list[str] = []
        if self._size != (width, height):
            self._size = (width, height)
            self._previous = []
            out.append("\x1b[0m\x1b[2J")
        rows = frame.lines[:height]
        rows += [Line()] * (height - len(rows))
        previous = self._previous
        current = []
        for i, line in enumerate(rows):
            text = self.ansi(line.fit(width))
            current.append(text)
            if i < len(previous) and previous[i] == text:
                continue
            out.append(f"\x1b[{i + 1};1H\x1b[0m{text}")
        self._previous = current
        if out:
            data = "".join(out)
            self.bytes_written += len(data)
            self.console.file.write(data)
            self.console.file.flush()
