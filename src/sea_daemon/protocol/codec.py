"""Fast per-message codecs compiled from the DBC at load time.

cantools is the reference (about 5 us to encode a frame); the hot path cannot pay that, so
`Codec` reads cantools' model of `sea.dbc` once and generates, for every message, a small
Python encoder and decoder (one `int.from_bytes`, shifts, masks, scaling). Nothing here restates
an id, scale or layout: all come from the DBC. Tests prove the generated codecs byte-identical
to cantools over the full signal ranges.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools

from sea_daemon.errors import FrameLengthError, ProtocolError, SignalRangeError, UnknownFrameError
from sea_daemon.protocol.messages import MESSAGE_TYPES, Message, Node

#: Frame id = function code (bits 10..4) | node id (bits 3..0).
NODE_ID_MASK = 0x00F
FUNCTION_MASK = 0x7F0

PACKAGE_DBC = Path(__file__).with_name("sea.dbc")


def default_dbc_path() -> Path:
    """The DBC shipped with the package (a link to firmware_protocol/sea.dbc in a checkout)."""
    return PACKAGE_DBC


def snake(name: str) -> str:
    """DBC CamelCase signal name -> the snake_case field name of the typed message."""
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """Where one signal sits in its frame and how raw maps to physical (from the DBC)."""

    name: str
    field: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    unit: str

    @property
    def is_integer(self) -> bool:
        """True when raw and physical are the same integer (scale 1, offset 0)."""
        return self.scale == 1 and self.offset == 0 and float(self.scale).is_integer()

    @property
    def raw_bounds(self) -> tuple[int, int]:
        """Raw range the bit width allows."""
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1

    @property
    def allowed_raw(self) -> tuple[int, int]:
        """Raw range the DBC's [min|max] allows (within the bit width)."""
        lo, hi = self.raw_bounds
        if self.minimum is not None:
            lo = max(lo, _ceil_raw(self.minimum, self))
        if self.maximum is not None:
            hi = min(hi, _floor_raw(self.maximum, self))
        return lo, hi


def _ceil_raw(phys: float, sig: SignalLayout) -> int:
    raw = (phys - sig.offset) / sig.scale
    r = round(raw)
    return r if r >= raw - 1e-9 else r + 1


def _floor_raw(phys: float, sig: SignalLayout) -> int:
    raw = (phys - sig.offset) / sig.scale
    r = round(raw)
    return r if r <= raw + 1e-9 else r - 1


@dataclass(frozen=True, slots=True)
class MessageLayout:
    """One DBC message: its name, default id, length, node and signals."""

    name: str
    dbc_frame_id: int
    length: int
    node: int
    signals: tuple[SignalLayout, ...]
    cycle_time_ms: int | None


class FrameCodec:
    """Encoder and decoder of one message, generated from its layout."""

    __slots__ = ("decode", "encode", "frame_id", "layout", "message_type")

    def __init__(
        self,
        layout: MessageLayout,
        frame_id: int,
        message_type: type[Message],
        encode: Callable[[Any], bytes],
        decode: Callable[[bytes], Message],
    ) -> None:
        self.layout = layout
        self.frame_id = frame_id
        self.message_type = message_type
        self.encode = encode
        self.decode = decode


def _read_layouts(db: Any) -> list[MessageLayout]:
    node_ids = {n.name: int(n.dbc.attributes["NodeId"].value) for n in db.nodes}
    layouts = []
    for msg in db.messages:
        sigs = []
        for s in msg.signals:
            if s.byte_order != "little_endian" or s.is_float or s.is_multiplexer:
                raise ProtocolError(f"{msg.name}.{s.name}: only little-endian integer signals")
            sigs.append(
                SignalLayout(
                    name=s.name,
                    field=snake(s.name),
                    start=s.start,
                    length=s.length,
                    signed=s.is_signed,
                    scale=float(s.scale),
                    offset=float(s.offset),
                    minimum=None if s.minimum is None else float(s.minimum),
                    maximum=None if s.maximum is None else float(s.maximum),
                    unit=s.unit or "",
                )
            )
        node = msg.frame_id & NODE_ID_MASK
        if node and node not in node_ids.values():
            raise ProtocolError(f"{msg.name}: id 0x{msg.frame_id:03X} names no DBC node")
        layouts.append(
            MessageLayout(
                name=msg.name,
                dbc_frame_id=msg.frame_id,
                length=msg.length,
                node=node,
                signals=tuple(sigs),
                cycle_time_ms=msg.cycle_time,
            )
        )
    return layouts


def _fmt(x: float) -> str:
    return repr(float(x))


def _gen_decoder(layout: MessageLayout, per_node: bool) -> str:
    """Python source of `decode(data) -> Message` for one layout."""
    lines = [
        "def decode(data):",
        f"    if len(data) != {layout.length}:",
        f"        raise FrameLengthError(f'{layout.name}: expected {layout.length} bytes, "
        "got {len(data)}')",
        "    r = from_bytes(data, 'little')",
    ]
    args = [str(layout.node)] if per_node else []
    for i, s in enumerate(layout.signals):
        mask = (1 << s.length) - 1
        shift = f"(r >> {s.start})" if s.start else "r"
        lines.append(f"    v{i} = {shift} & {mask:#x}")
        if s.signed:
            lines.append(f"    if v{i} & {1 << (s.length - 1):#x}:")
            lines.append(f"        v{i} -= {1 << s.length:#x}")
        lo, hi = s.allowed_raw
        if (lo, hi) != s.raw_bounds:
            lines.append(f"    if v{i} < {lo} or v{i} > {hi}:")
            lines.append(
                f"        raise SignalRangeError(f'{layout.name}.{s.name}: raw value {{v{i}}} "
                f"outside [{lo}, {hi}]')"
            )
        if s.is_integer:
            args.append(f"v{i}")
        elif s.offset:
            args.append(f"v{i} * {_fmt(s.scale)} + {_fmt(s.offset)}")
        else:
            args.append(f"v{i} * {_fmt(s.scale)}")
    lines.append(f"    return T({', '.join(args)})")
    return "\n".join(lines)


def _gen_encoder(layout: MessageLayout, per_node: bool) -> str:
    """Python source of `encode(msg) -> bytes`: range-checked like cantools' strict mode."""
    names = [f"v{i}" for i in range(len(layout.signals))]
    unpack = ", ".join((["_node"] if per_node else []) + names)
    lines = ["def encode(msg):", f"    {unpack}{',' if len(names) + per_node == 1 else ''} = msg"]
    parts = []
    for i, s in enumerate(layout.signals):
        lo, hi = s.allowed_raw
        if s.is_integer:
            lines.append(f"    r{i} = v{i}")
            lines.append(f"    if r{i}.__class__ is not int:")
            lines.append(f"        r{i} = as_int(r{i}, '{layout.name}.{s.name}')")
        else:
            expr = f"v{i} - {_fmt(s.offset)}" if s.offset else f"v{i}"
            lines.append(f"    r{i} = round(({expr}) / {_fmt(s.scale)})")
        lines.append(f"    if r{i} < {lo} or r{i} > {hi}:")
        lines.append(
            f"        raise SignalRangeError(f'{layout.name}.{s.name}: {{v{i}!r}} {s.unit} "
            f"outside [{s.minimum}, {s.maximum}]')"
        )
        mask = (1 << s.length) - 1
        term = f"(r{i} & {mask:#x})" if s.signed else f"r{i}"
        parts.append(f"({term} << {s.start})" if s.start else term)
    lines.append(f"    return ({' | '.join(parts) or '0'}).to_bytes({layout.length}, 'little')")
    return "\n".join(lines)


def _as_int(value: Any, where: str) -> int:
    """Accept bools and integral floats for integer signals; anything else is a range error."""
    if isinstance(value, bool | int):
        return int(value)
    if isinstance(value, float) and value.is_integer():
        return int(value)
    raise SignalRangeError(f"{where}: {value!r} is not an integer")


class Codec:
    """All messages of the DBC, compiled; frame ids remapped to the configured node ids."""

    def __init__(self, db: Any, node_ids: Mapping[str, int] | None = None) -> None:
        self.db = db
        self.layouts = _read_layouts(db)
        dbc_nodes = {int(n.dbc.attributes["NodeId"].value): n.name for n in db.nodes}
        wanted = {name: nid for nid, name in dbc_nodes.items()}
        for name, nid in (node_ids or {}).items():
            key = name.upper()
            if key not in wanted:
                raise ProtocolError(f"node_ids: {name!r} is not a DBC node ({sorted(wanted)})")
            wanted[key] = int(nid)
        self.node_ids: dict[str, int] = wanted
        self.protocol_version = (
            int(db.dbc.attributes["ProtocolVersionMajor"].value),
            int(db.dbc.attributes["ProtocolVersionMinor"].value),
        )
        self._by_id: dict[int, FrameCodec] = {}
        self._by_name: dict[str, FrameCodec] = {}
        self._encode_by_type: dict[type[Message], FrameCodec] = {}
        self._encode_by_node: dict[tuple[type[Message], int], FrameCodec] = {}
        for layout in self.layouts:
            self._compile(layout, dbc_nodes)

    def _compile(self, layout: MessageLayout, dbc_nodes: Mapping[int, str]) -> None:
        mtype = MESSAGE_TYPES.get(layout.name)
        if mtype is None:
            raise ProtocolError(f"{layout.name}: no typed message in protocol.messages")
        per_node = mtype._fields[0] == "node"
        node = self.node_ids[dbc_nodes[layout.node]] if layout.node else 0
        frame_id = (layout.dbc_frame_id & FUNCTION_MASK) | node if layout.node else layout.dbc_frame_id
        if frame_id in self._by_id:
            raise ProtocolError(f"node-id map gives two messages the id 0x{frame_id:03X}")
        env: dict[str, Any] = {
            "T": mtype,
            "from_bytes": int.from_bytes,
            "FrameLengthError": FrameLengthError,
            "SignalRangeError": SignalRangeError,
            "as_int": _as_int,
        }
        exec(_gen_decoder(layout, per_node), env)  # noqa: S102 - source generated from the DBC
        exec(_gen_encoder(layout, per_node), env)  # noqa: S102
        fc = FrameCodec(layout, frame_id, mtype, env["encode"], env["decode"])
        self._by_id[frame_id] = fc
        self._by_name[layout.name] = fc
        if per_node:
            self._encode_by_node[(mtype, layout.node)] = fc
        else:
            self._encode_by_type[mtype] = fc

    # -- the hot-path API ------------------------------------------------------------------

    def encode(self, msg: Message) -> tuple[int, bytes]:
        """Typed message -> (frame id, data bytes); raises SignalRangeError when out of range.

        The `node` field of per-node messages (Version, Heartbeat) is the logical node (DBC
        default id, `Node`), not the configured bus id."""
        fc = self._encode_by_type.get(type(msg))
        if fc is None:
            fc = self._encode_by_node.get((type(msg), msg[0]))
            if fc is None:
                raise ProtocolError(f"no DBC message for {msg!r}")
        try:
            return fc.frame_id, fc.encode(msg)
        except ProtocolError:
            raise
        except (ValueError, OverflowError, TypeError) as exc:  # NaN, inf, a str, ...
            raise SignalRangeError(f"{fc.layout.name}: cannot encode {msg!r}: {exc}") from None

    def decode(self, frame_id: int, data: bytes | bytearray) -> Message:
        """(frame id, data) -> typed message; raises UnknownFrameError, FrameLengthError, ..."""
        fc = self._by_id.get(frame_id)
        if fc is None:
            raise UnknownFrameError(f"unknown frame id 0x{frame_id:03X}")
        return fc.decode(data)

    # -- introspection ---------------------------------------------------------------------

    def codec_for(self, name: str) -> FrameCodec:
        """The compiled codec of DBC message `name`."""
        try:
            return self._by_name[name]
        except KeyError:
            raise ProtocolError(f"no DBC message named {name!r}") from None

    def frame_id_of(self, name: str) -> int:
        """Frame id of DBC message `name` under this node-id map."""
        return self.codec_for(name).frame_id

    def known_ids(self) -> frozenset[int]:
        """Every frame id this codec decodes."""
        return frozenset(self._by_id)

    def name_of(self, frame_id: int) -> str:
        """DBC name of the message with this frame id."""
        fc = self._by_id.get(frame_id)
        if fc is None:
            raise UnknownFrameError(f"unknown frame id 0x{frame_id:03X}")
        return fc.layout.name

    def to_cantools_id(self, frame_id: int) -> int:
        """The DBC's own id of a (possibly remapped) frame id, to cross-check with cantools."""
        return self._by_id[frame_id].layout.dbc_frame_id

    def node_of_name(self, name: str) -> int:
        """Configured node id of a DBC node name."""
        return self.node_ids[name.upper()]


def load_dbc(path: str | Path | None = None) -> Any:
    """Load the DBC with cantools (strict: overlapping signals are errors)."""
    p = Path(path) if path is not None else default_dbc_path()
    try:
        return cantools.database.load_file(str(p), strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ProtocolError(f"cannot load DBC {p}: {exc}") from exc


def load_codec(path: str | Path | None = None, node_ids: Mapping[str, int] | None = None) -> Codec:
    """Load the DBC and compile its codecs."""
    return Codec(load_dbc(path), node_ids)


def node_name(node: int) -> str:
    """Name of a default node id (for messages)."""
    try:
        return Node(node).name
    except ValueError:
        return f"node {node}"
