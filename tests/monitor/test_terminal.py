"""The screen writer: alternate screen in and out, only changed lines rewritten, NO_COLOR."""

from __future__ import annotations

import io

from rich.console import Console

from sea_daemon.monitor.screen import Frame, Line
from sea_daemon.monitor.terminal import FullScreen


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _console(no_color: bool = False) -> Console:
    return Console(
        file=_Tty(), width=40, height=5, force_terminal=True, color_system="standard", no_color=no_color
    )


def _frame(trip: str) -> Frame:
    return Frame([Line("header"), Line(f" TRIP {trip} ", "bold white on red"), Line("footer")])


def test_enters_and_leaves_the_alternate_screen_and_shows_the_cursor_again() -> None:
    con = _console()
    with FullScreen(con) as screen:
        screen.draw(_frame("ESTOP"), 40, 5)
    out = con.file.getvalue()  # type: ignore[attr-defined]
    assert out.index("\x1b[?1049h") < out.index("TRIP ESTOP") < out.index("\x1b[?1049l")
    assert out.rstrip().endswith("\x1b[?1049l") and "\x1b[?25h" in out


def test_only_changed_lines_are_written_and_a_resize_redraws_all() -> None:
    con = _console()
    screen = FullScreen(con)
    screen.draw(_frame("ESTOP"), 40, 5)
    first = con.file.getvalue()  # type: ignore[attr-defined]
    assert "\x1b[2J" in first and "header" in first and ";41m" in first  # red background
    screen.draw(_frame("ESTOP"), 40, 5)
    assert con.file.getvalue() == first  # type: ignore[attr-defined]
    screen.draw(_frame("DRIVE_FAULT"), 40, 5)
    delta = con.file.getvalue()[len(first) :]  # type: ignore[attr-defined]
    assert "\x1b[2;1H" in delta and "DRIVE_FAULT" in delta and "header" not in delta
    screen.draw(_frame("DRIVE_FAULT"), 50, 5)
    resized = con.file.getvalue()[len(first) + len(delta) :]  # type: ignore[attr-defined]
    assert "\x1b[2J" in resized and "header" in resized


def test_no_color_keeps_the_words_and_bold_but_drops_colour() -> None:
    con = _console(no_color=True)
    FullScreen(con).draw(_frame("ESTOP"), 40, 5)
    out = con.file.getvalue()  # type: ignore[attr-defined]
    assert "TRIP ESTOP" in out and "\x1b[1m" in out
    assert "\x1b[41" not in out and "\x1b[31" not in out and ";41m" not in out
