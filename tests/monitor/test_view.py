"""The dashboard's screen from real daemon-side data (lockstep simulator, virtual time)."""

from __future__ import annotations

import re

from monitor_helpers import SimSnapshot

from sea_daemon.monitor.state import MonitorState
from sea_daemon.monitor.view import render


def _value(screen: str, label: str) -> float:
    m = re.search(rf"{re.escape(label)}\s+([+-]\d+\.\d+)", screen)
    assert m, f"no {label!r} on the screen:\n{screen}"
    return float(m.group(1))


def test_a_held_torque_shows_in_numbers_and_plot(snapshot: SimSnapshot) -> None:
    e = snapshot.lockstep.engine
    snapshot.act(e.do_set_torque(2.0, 5.0))
    snapshot.run(1.5)
    screen = render(snapshot.state, 130, 48, wall=0.0).plain
    assert "lifecycle ACTIVE" in screen and "ENABLED" in screen and "estimator DFM" in screen
    assert "trip: none (OK)" in screen
    assert _value(screen, "reference") == 2.0
    assert abs(_value(screen, "sensor") - 2.0) < 0.5
    assert "frames/s" in screen and "drive" in screen
    plot_rows = [line for line in screen.splitlines() if "|" in line and any("⠁" <= ch <= "⣿" for ch in line)]
    assert len(plot_rows) >= 3  # the step is drawn
    assert all(len(line) == 130 for line in screen.splitlines())


def test_the_estop_trip_is_red_with_its_reason_and_time(snapshot: SimSnapshot) -> None:
    e = snapshot.lockstep.engine
    snapshot.run(0.3)
    snapshot.act(e.do_estop)
    snapshot.run(0.3)
    frame = render(snapshot.state, 130, 48, wall=0.0)
    screen = frame.plain
    assert "TRIP ESTOP" in screen and "e-stop requested" in screen and "s ago" in screen
    assert "DISABLED" in screen
    trip = next(line for line in frame.lines if "TRIP ESTOP" in line.plain)
    red = "".join(seg.text for seg in trip.segments if seg.style and "red" in str(seg.style))
    assert "TRIP ESTOP" in red and "e-stop requested" in red


def test_small_and_narrow_terminals_still_fit(snapshot: SimSnapshot) -> None:
    snapshot.run(0.5)
    for width, height in ((80, 24), (100, 40), (200, 60)):
        frame = render(snapshot.state, width, height, wall=0.0)
        assert all(line.fit(width).cells == width for line in frame.lines)
        assert len(frame.lines) <= height
        assert "SEA MONITOR" in frame.plain and "E-STOP" in frame.plain
    small = render(snapshot.state, 80, 24, wall=0.0).plain
    assert "newest at the right" not in small and "trip: none" in small  # no room for plots
    assert len(render(snapshot.state, 80, 3, wall=0.0).lines) == 3  # tiny: trip line and keys stay
    assert "newest at the right" in render(snapshot.state, 100, 50, wall=0.0).plain  # stacked, plots


def test_no_daemon_says_so_and_how_to_start_one() -> None:
    s = MonitorState("/run/user/1000/sea-daemon.sock")
    s.on_disconnected("no daemon on /run/user/1000/sea-daemon.sock (No such file or directory)", wall=100.0)
    screen = render(s, 100, 30, wall=104.0).plain
    assert "DAEMON NOT RUNNING" in screen
    assert "No such file or directory" in screen and "down for 4 s" in screen
    assert "sea daemon --sim --socket /run/user/1000/sea-daemon.sock" in screen
