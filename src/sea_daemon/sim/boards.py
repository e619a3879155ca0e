"""The firmware side of the protocol: motor drive, spring encoder board, torque sensor board.

Each board consumes typed messages and produces typed messages, with `now` [s] handed in; none
touches the bus or a clock (the bench does). Sensors are wired in as sampler callables that the
bench builds over the plant. The drive's enable state machine is data: `DRIVE_TRANSITIONS` maps
(state, event) to the next state; guards (stale commands, clear conditions) are checked before an
event is raised, and an event without an entry changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum

from sea_daemon.protocol.messages import (
    ActiveLimit,
    DriveCmd,
    DriveMode,
    DriveState,
    DriveStatus,
    Estop,
    FaultCode,
    Heartbeat,
    Message,
    MotorFb,
    Node,
    NodeState,
    SpringFb,
    SpringStatus,
    Sync,
    TorqueFb,
    TorqueStatus,
    Version,
    VersionReq,
)

__all__ = [
    "DRIVE_TRANSITIONS",
    "FIRMWARE_VERSION",
    "DriveBoard",
    "DriveCounters",
    "DriveEvent",
    "SpringEncoderBoard",
    "TorqueSensorBoard",
]

FIRMWARE_VERSION = (1, 0, 0)
"""Firmware version (major, minor, patch) every simulated board reports."""

#: Timer tolerance [s]: a deadline counts as reached this close before it (float sums of periods).
EPS = 1e-7
INF = math.inf
_NOTHING: tuple[Message, ...] = ()

#: DBC ranges of the wire fields the boards fill (saturate rather than fail to encode).
_VELOCITY_MAX = 1638.35
_CURRENT_MAX = 32.767
_TORQUE_MAX = 32.767
_OK = int(TorqueStatus.OK)
_OVERLOAD = int(TorqueStatus.OVERLOAD)
#: Enum members as module globals: `DriveState.BOOT` costs about 0.2 us per access on Python
#: 3.11 (the class attribute goes through the enum machinery), paid several times per frame.
_BOOT, _DISABLED, _ENABLING, _ENABLED, _FAULT = (
    DriveState.BOOT,
    DriveState.DISABLED,
    DriveState.ENABLING,
    DriveState.ENABLED,
    DriveState.FAULT,
)
_TORQUE_MODE = DriveMode.TORQUE


class DriveEvent(IntEnum):
    """Inputs of the drive's state table."""

    BOOTED = 0
    ENABLE = 1
    ENABLE_DONE = 2
    DISABLE = 3
    WATCHDOG = 4
    ESTOP = 5
    FAULT = 6
    CLEAR = 7


_S, _E = DriveState, DriveEvent
DRIVE_TRANSITIONS: Mapping[tuple[DriveState, DriveEvent], DriveState] = {
    (_S.BOOT, _E.BOOTED): _S.DISABLED,
    (_S.DISABLED, _E.ENABLE): _S.ENABLING,
    (_S.ENABLING, _E.ENABLE_DONE): _S.ENABLED,
    (_S.ENABLING, _E.DISABLE): _S.DISABLED,
    (_S.ENABLED, _E.DISABLE): _S.DISABLED,
    (_S.ENABLING, _E.WATCHDOG): _S.FAULT,
    (_S.ENABLED, _E.WATCHDOG): _S.FAULT,
    (_S.FAULT, _E.CLEAR): _S.DISABLED,
    **{(s, _E.ESTOP): _S.FAULT for s in DriveState},
    **{(s, _E.FAULT): _S.FAULT for s in DriveState},
}
"""The drive's state table (PROTOCOL.md): (state, event) -> next state."""


def _clamp(x: float, limit: float) -> float:
    return limit if x > limit else -limit if x < -limit else x


class _Board:
    """What every board does: heartbeat every `heartbeat_period`, VERSION on request."""

    def __init__(
        self,
        node: Node,
        bus_node_id: int,
        protocol_version: tuple[int, int],
        serial: int,
        start_time: float,
        heartbeat_period: float,
    ) -> None:
        self.node = node
        self.bus_node_id = bus_node_id
        self.start_time = start_time
        self.heartbeat_period = heartbeat_period
        self._next_heartbeat = start_time
        self._version = Version(
            node, protocol_version[0], protocol_version[1], *FIRMWARE_VERSION, int(node), serial
        )

    def node_state(self) -> NodeState:
        """NodeState for the heartbeat."""
        return NodeState.OPERATIONAL

    def version(self) -> Version:
        """This board's VERSION message."""
        return self._version

    def heartbeat(self, now: float) -> Heartbeat:
        """This board's HEARTBEAT at `now` (uptime since `start_time`, wraps at 2^32 ms)."""
        uptime_ms = int((now - self.start_time) * 1000.0 + 1e-6) & 0xFFFFFFFF
        return Heartbeat(self.node, self.node_state(), uptime_ms)

    def _answers(self, req: VersionReq) -> bool:
        return req.target_node in (0, self.bus_node_id)

    def _heartbeat_due(self, now: float) -> Heartbeat | None:
        if now < self._next_heartbeat - EPS:
            return None
        while self._next_heartbeat <= now + EPS:  # skip missed periods instead of bursting
            self._next_heartbeat += self.heartbeat_period
        return self.heartbeat(now)

    def tick(self, now: float) -> tuple[Message, ...]:
        """Periodic work at `now`: the heartbeat when due."""
        hb = self._heartbeat_due(now)
        return _NOTHING if hb is None else (hb,)

    def next_deadline(self) -> float:
        """Earliest time [s] at which `tick` has something to do."""
        return self._next_heartbeat


class SpringEncoderBoard(_Board):
    """19-bit spring encoder board: SPRING_FB on SYNC, heartbeat, version."""

    def __init__(
        self,
        sampler: Callable[[float], float],
        *,
        bus_node_id: int,
        protocol_version: tuple[int, int],
        serial: int,
        start_time: float = 0.0,
        heartbeat_period: float = 0.1,
    ) -> None:
        super().__init__(Node.SPRING, bus_node_id, protocol_version, serial, start_time, heartbeat_period)
        self._sampler = sampler
        self._seq = -1
        self.status = int(SpringStatus.OK)
        """SPRING_FB.Status the board reports."""

    def sample(self, now: float) -> SpringFb:
        """The SPRING_FB a SYNC at `now` produces (next Seq)."""
        self._seq = seq = (self._seq + 1) & 0xFF
        return SpringFb(self._sampler(now), self.status, seq)

    def receive(self, msg: Message, now: float) -> tuple[Message, ...]:
        """SYNC: sample the (already quantized) deflection [rad] at `now`; VERSION_REQ: answer."""
        t = type(msg)
        if t is Sync:
            return (self.sample(now),)
        if t is VersionReq and self._answers(msg):  # type: ignore[arg-type]
            return (self._version,)
        return _NOTHING


class TorqueSensorBoard(_Board):
    """Bench torque sensor board: TORQUE_FB on SYNC (OVERLOAD beyond its capacity)."""

    def __init__(
        self,
        sampler: Callable[[float], float],
        *,
        bus_node_id: int,
        protocol_version: tuple[int, int],
        serial: int,
        capacity: float = 22.6,
        start_time: float = 0.0,
        heartbeat_period: float = 0.1,
    ) -> None:
        super().__init__(Node.TSENSOR, bus_node_id, protocol_version, serial, start_time, heartbeat_period)
        self._sampler = sampler
        self.capacity = capacity
        self._seq = -1

    def sample(self, now: float) -> TorqueFb:
        """The TORQUE_FB a SYNC at `now` produces (next Seq; OVERLOAD beyond `capacity`)."""
        self._seq = seq = (self._seq + 1) & 0xFF
        tau = self._sampler(now)
        if tau > self.capacity or tau < -self.capacity:
            return TorqueFb(_clamp(tau, _TORQUE_MAX), _OVERLOAD, seq)
        return TorqueFb(tau, _OK, seq)

    def receive(self, msg: Message, now: float) -> tuple[Message, ...]:
        """SYNC: sample the torque [N m] at `now`; VERSION_REQ: answer."""
        t = type(msg)
        if t is Sync:
            return (self.sample(now),)
        if t is VersionReq and self._answers(msg):  # type: ignore[arg-type]
            return (self._version,)
        return _NOTHING


@dataclass(slots=True)
class DriveCounters:
    """Command frames the drive refused, by reason (none of them feeds the watchdog)."""

    valid: int = 0
    stale: int = 0
    bad_length: int = 0
    out_of_range: int = 0
    while_booting: int = 0

    @property
    def invalid(self) -> int:
        """All refused command frames."""
        return self.stale + self.bad_length + self.out_of_range + self.while_booting


class DriveBoard(_Board):
    """Motor drive with its encoder: enable handshake, watchdog, limits, faults, MOTOR_FB on SYNC.

    Torque is MOTOR side [N m]; `encoder(now)` returns (PositionCounts, motor-side velocity
    [rad/s]) as the drive measures them. Torque reaches the motor only in ENABLED."""

    def __init__(
        self,
        encoder: Callable[[float], tuple[int, float]],
        *,
        bus_node_id: int,
        protocol_version: tuple[int, int],
        serial: int,
        torque_constant_motor: float,
        current_max: float,
        bus_voltage: float,
        start_time: float = 0.0,
        boot_time: float = 0.0,
        enable_delay: float = 0.002,
        status_period: float = 0.010,
        heartbeat_period: float = 0.1,
        temperature: int = 35,
    ) -> None:
        super().__init__(Node.DRIVE, bus_node_id, protocol_version, serial, start_time, heartbeat_period)
        self._encoder = encoder
        self.k_t = torque_constant_motor
        self.torque_max_motor = current_max * torque_constant_motor
        self.bus_voltage = bus_voltage
        self.temperature = temperature
        self.enable_delay = enable_delay
        self.status_period = status_period
        self._boot_at = start_time + boot_time
        self._next_status = self._boot_at
        self.state = _BOOT
        self.fault_code = FaultCode.NONE
        self.active_limit = 0
        self.motor_torque_motor = 0.0
        """Torque the drive applies now, motor side [N m]."""
        self.counters = DriveCounters()
        self._cmd: DriveCmd | None = None
        self._last_seq = -1
        self._prev_clear = 0
        self._last_valid = -INF
        self._watchdog = INF
        self._enable_at = INF
        self._cause_until = -INF
        self._fb_seq = -1

    # -- state table ------------------------------------------------------------------------

    def node_state(self) -> NodeState:
        """BOOT while booting, ERROR in FAULT, OPERATIONAL otherwise."""
        if self.state == _BOOT:
            return NodeState.BOOT
        return NodeState.ERROR if self.state == _FAULT else NodeState.OPERATIONAL

    def status(self) -> DriveStatus:
        """The DRIVE_STATUS message for the present state."""
        current = _clamp(self.motor_torque_motor / self.k_t, _CURRENT_MAX)
        return DriveStatus(
            int(self.state),
            int(self.fault_code),
            self.active_limit,
            self.bus_voltage,
            self.temperature,
            current,
        )

    def _fire(self, event: DriveEvent, now: float, code: FaultCode = FaultCode.NONE) -> bool:
        """Apply one event of the state table; True when state or fault code changed."""
        nxt = DRIVE_TRANSITIONS.get((self.state, event))
        if nxt is None:
            return False
        before = (self.state, self.fault_code)
        self.state = nxt
        if nxt == _FAULT:
            self.fault_code = code
        elif nxt == _DISABLED:
            self.fault_code = FaultCode.NONE
            self._cause_until = -INF
        if event == DriveEvent.ENABLE:
            self._enable_at = now + self.enable_delay
        if nxt != _ENABLING:
            self._enable_at = INF
        self._apply_command()
        return (self.state, self.fault_code) != before

    def _apply_command(self) -> None:
        """Set the applied motor torque from the last valid command (zero unless ENABLED)."""
        cmd = self._cmd
        if self.state != _ENABLED or cmd is None:
            self.motor_torque_motor = 0.0
            self.active_limit = 0
            return
        tau = cmd.torque_cmd if cmd.mode == _TORQUE_MODE else cmd.current_cmd * self.k_t
        limit = self.torque_max_motor
        if tau > limit or tau < -limit:
            tau = limit if tau > 0.0 else -limit
            self.active_limit = ActiveLimit.CURRENT | ActiveLimit.TORQUE
        else:
            self.active_limit = 0
        self.motor_torque_motor = tau

    # -- inputs -----------------------------------------------------------------------------

    def receive(self, msg: Message, now: float) -> tuple[Message, ...]:
        """Handle one decoded frame at `now`; returns the frames the drive sends in answer."""
        t = type(msg)
        if t is DriveCmd:
            return self._command(msg, now)  # type: ignore[arg-type]
        if t is Sync:
            fb = self.sample(now)
            return _NOTHING if fb is None else (fb,)
        if t is Estop:
            return self.inject_fault(FaultCode.ESTOP, now, cause_until=now, event=DriveEvent.ESTOP)
        if t is VersionReq and self._answers(msg):  # type: ignore[arg-type]
            return (self._version,)
        return _NOTHING

    def sample(self, now: float) -> MotorFb | None:
        """The MOTOR_FB a SYNC at `now` produces (None while booting)."""
        if self.state == _BOOT:
            return None
        counts, velocity_motor = self._encoder(now)
        self._fb_seq = seq = (self._fb_seq + 1) & 0xFF
        if velocity_motor > _VELOCITY_MAX or velocity_motor < -_VELOCITY_MAX:
            velocity_motor = _clamp(velocity_motor, _VELOCITY_MAX)
        return MotorFb(counts, velocity_motor, seq)

    def reject(self, reason: str) -> None:
        """Count a DRIVE_CMD frame that failed to decode: `bad_length` or `out_of_range`."""
        if reason == "bad_length":
            self.counters.bad_length += 1
        else:
            self.counters.out_of_range += 1

    def _command(self, cmd: DriveCmd, now: float) -> tuple[Message, ...]:
        if self.state == _BOOT:
            self.counters.while_booting += 1
            return _NOTHING
        if cmd.seq == self._last_seq:
            self.counters.stale += 1
            return _NOTHING
        self.counters.valid += 1
        self._last_seq = cmd.seq
        self._last_valid = now
        self._watchdog = cmd.watchdog_ms * 1e-3
        rising = cmd.clear_fault and not self._prev_clear
        self._prev_clear = cmd.clear_fault
        self._cmd = cmd
        st = self.state
        changed = False
        if st == _FAULT:
            if rising and not cmd.enable and now >= self._cause_until:
                changed = self._fire(DriveEvent.CLEAR, now)
        elif not cmd.enable:
            changed = self._fire(DriveEvent.DISABLE, now)
        elif st == _DISABLED:
            changed = self._fire(DriveEvent.ENABLE, now)
        elif st == _ENABLING and now >= self._enable_at - EPS:
            changed = self._fire(DriveEvent.ENABLE_DONE, now)
        if not changed:
            self._apply_command()
            return _NOTHING
        return (self.status(),)

    def inject_fault(
        self,
        code: FaultCode,
        now: float,
        cause_until: float = INF,
        event: DriveEvent = DriveEvent.FAULT,
    ) -> tuple[Message, ...]:
        """Fault with `code` at `now`; a ClearFault cannot clear it before `cause_until` [s]."""
        if self.state == _FAULT:
            cause_until = max(cause_until, self._cause_until)
        self._cause_until = cause_until
        return (self.status(),) if self._fire(event, now, code) else _NOTHING

    # -- timers -----------------------------------------------------------------------------

    def watchdog_expiry(self) -> float:
        """Time [s] at which the watchdog trips if no valid command comes (inf if not armed)."""
        if self.state in (_ENABLING, _ENABLED):
            return self._last_valid + self._watchdog + EPS
        return INF

    @property
    def enable_at(self) -> float:
        """Time [s] at which ENABLING turns ENABLED (inf when not enabling)."""
        return self._enable_at

    def next_torque_event(self) -> float:
        """Earliest timer that changes the applied torque: boot, enable done, watchdog."""
        st = self.state
        if st == _ENABLED:
            return self._last_valid + self._watchdog + EPS
        if st == _ENABLING:
            return min(self._enable_at, self._last_valid + self._watchdog + EPS)
        return self._boot_at if st == _BOOT else INF

    def next_deadline(self) -> float:
        """Earliest time [s] at which `tick` has something to do."""
        return min(self.next_torque_event(), self._next_status, self._next_heartbeat)

    def tick(self, now: float) -> tuple[Message, ...]:
        """Timers at `now`: boot, watchdog, enable delay, 10 ms status, 100 ms heartbeat."""
        out: list[Message] = []
        if self.state == _BOOT and now >= self._boot_at - EPS:
            self._fire(DriveEvent.BOOTED, now)
            out.append(self.status())
        if now >= self.watchdog_expiry():
            self._fire(DriveEvent.WATCHDOG, now, FaultCode.WATCHDOG)
            self._cause_until = now
            out.append(self.status())
        if now >= self._enable_at - EPS and self._fire(DriveEvent.ENABLE_DONE, now):
            out.append(self.status())
        if self.state != _BOOT and now >= self._next_status - EPS:
            while self._next_status <= now + EPS:
                self._next_status += self.status_period
            if not out:
                out.append(self.status())
        hb = self._heartbeat_due(now)
        if hb is not None:
            out.append(hb)
        return tuple(out)
