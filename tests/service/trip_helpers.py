"""Lockstep trip scenarios: inject a fault, find the trip cycle, check the safe state and clearing.

`TripRun` wraps a `Lockstep` (engine + simulated SEA on one virtual clock) and logs every
DRIVE_CMD the engine sends, so a test can read the command of the very cycle that tripped and
the simulated drive's applied torque right after it. `FlakyBus` fails the host's bus for a
window of simulated time (send and receive raise like a downed SocketCAN interface).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import can

from sea_daemon.config import load_config
from sea_daemon.control.safety import TripReason
from sea_daemon.devices.actuator import Lifecycle
from sea_daemon.protocol.messages import DriveCmd
from sea_daemon.runtime.clock import SimClock
from sea_daemon.service.lockstep import Lockstep
from sea_daemon.service.telemetry import FIELD_INDEX
from sea_daemon.sim.faults import FaultEvent, FaultPlan


class SentCommand(NamedTuple):
    """A DRIVE_CMD the engine sent, with its cycle index and time [s]."""

    cycle: int
    t: float
    cmd: DriveCmd


class FlakyBus(can.BusABC):
    """A python-can bus that raises CanOperationError on send and receive inside [t0, t1)."""

    def __init__(self, inner: can.BusABC, clock: SimClock, t0: float, t1: float = math.inf) -> None:
        super().__init__(channel=getattr(inner, "channel_info", "flaky"))
        self.inner, self.clock, self.t0, self.t1 = inner, clock, t0, t1

    def _down(self) -> bool:
        return self.t0 <= self.clock.now() < self.t1

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send through the inner bus, or fail while down."""
        if self._down():
            raise can.CanOperationError("Network is down (injected)")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._down():
            raise can.CanOperationError("Network is down (injected)")
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        """Shut the inner bus."""
        self.inner.shutdown()
        super().shutdown()


class TripRun:
    """A lockstep run set up for one fault, with a log of the commands sent."""

    def __init__(self, events: Iterable[FaultEvent] = (), **overrides: Any) -> None:
        self.dut = Lockstep(load_config(overrides=overrides), FaultPlan(events))
        self.engine = self.dut.engine
        self.sent: deque[SentCommand] = deque(maxlen=64)
        drive_cmd_id = self.dut.codec.frame_id_of("DRIVE_CMD")
        decode = self.dut.codec.decode

        def log(frames_in: list[Any], frames_out: list[tuple[int, bytes]], now: float) -> None:
            for fid, data in frames_out:
                if fid == drive_cmd_id:
                    self.sent.append(SentCommand(self.engine.cycle_count, now, decode(fid, data)))

        self.engine.on_frames = log

    def __enter__(self) -> TripRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.dut.close()

    @property
    def now(self) -> float:
        """Simulated time [s]."""
        return self.dut.now

    def start(self, torque: float = 2.0, hold: float = 10.0) -> None:
        """Bring up, enable, and hold `torque` [N m] (the operating point the fault hits)."""
        self.dut.bring_up()
        if torque:
            self.engine.do_set_torque(torque, hold)(self.now)

    def run_until_trip(self, timeout: float, before_tick: Callable[[], None] | None = None) -> TripReason:
        """Tick until a trip latches (at most `timeout` simulated seconds); its reason."""
        end = self.now + timeout
        while self.engine.safety.latched is None:
            assert self.now < end, f"no trip within {timeout} s (events {self.engine.events[-3:]})"
            if before_tick is not None:
                before_tick()
            self.dut.tick()
        return self.engine.safety.latched

    def assert_safe_state_in_the_trip_cycle(
        self,
        reason: TripReason,
        drive_zero_within: float = 0.0,
        before_tick: Callable[[], None] | None = None,
    ) -> float:
        """The cycle that latched `reason` already commanded zero torque with Enable=0, the
        telemetry shows the trip, and the simulated drive applies zero torque right after that
        tick (or, with `drive_zero_within` > 0, within that time: a bus that is down cannot carry
        the command, the drive's watchdog must act). Returns when the drive's torque was zero
        [s after the trip cycle]."""
        last = self.sent[-1]
        assert last.cycle == self.engine.cycle_count - 1, "the trip cycle built no DRIVE_CMD"
        assert last.cmd.torque_cmd == 0.0 and last.cmd.current_cmd == 0.0, last
        assert last.cmd.enable == 0, last
        rec = self.engine.telemetry.latest()
        assert rec is not None
        assert rec[FIELD_INDEX["trip"]] == int(reason)
        assert rec[FIELD_INDEX["tau_cmd"]] == 0.0
        assert self.engine.actuator.state is not Lifecycle.ACTIVE
        assert self.engine.trip_detail
        tripped = last.t
        while self.dut.sim.snapshot().motor_torque_motor != 0.0:
            assert self.now - tripped < drive_zero_within, "the drive still applies torque"
            if before_tick is not None:
                before_tick()
            self.dut.tick()
        return self.now - self.dut.period - tripped

    def assert_stays_latched(
        self, reason: TripReason, seconds: float, before_tick: Callable[[], None] | None = None
    ) -> None:
        """The reason stays latched, the command zero, for `seconds`."""
        for _ in range(max(1, round(seconds / self.dut.period))):
            if before_tick is not None:
                before_tick()
            self.dut.tick()
            assert self.engine.safety.latched is reason
            assert self.sent[-1].cmd.torque_cmd == 0.0 and self.sent[-1].cmd.enable == 0

    def clear(self, before_tick: Callable[[], None] | None = None) -> str:
        """The operator's `sea clear`; a clear the drive must confirm (DRIVE_FAULT) is followed
        until the engine releases or keeps the trip. Returns "cleared" or "refused: ..." (the
        condition is still present), as a client would learn from `clear` and `status`."""
        try:
            result: str = self.engine.do_clear(self.now)
        except ValueError as exc:
            return f"refused: {exc}"
        if result.startswith("clearing"):
            while self.engine.clearing_drive_fault:
                if before_tick is not None:
                    before_tick()
                self.dut.tick()
            if self.engine.safety.latched is not None:
                return f"refused: {self.engine.events[-1][1]}"
            return "cleared"
        return result

    def enable_again(self) -> None:
        """`sea enable` after a clear: the actuator must come back to ACTIVE without a new trip."""
        self.engine.do_enable(self.now)
        self.dut.run_until(lambda: self.engine.actuator.state is not Lifecycle.ACTIVATING, 0.5)
        assert self.engine.actuator.state is Lifecycle.ACTIVE, self.engine.actuator.error
        self.dut.run_for(0.05)
        assert self.engine.safety.latched is None, self.engine.trip_detail
