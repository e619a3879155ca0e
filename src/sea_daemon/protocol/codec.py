"""Fast per-message codecs compiled from the DBC at load time.

cantools is the reference (about 5 us to encode a frame, 1.5 us to decode); the hot path cannot
pay that, so `Codec` reads cantools' model of `sea.dbc` once and generates, for every message, a
small Python encoder and decoder: one precompiled `struct.Struct` over the frame (byte-aligned
signals become struct fields, the other bytes are read as integers and split by shifts and
masks), scaling, and the range checks of cantools' strict encode. Nothing here restates an id,
scale or layout: all come from the DBC. Tests prove the generated codecs byte-identical to
cantools over the full signal ranges.

Range rule (both directions, the same as cantools' strict encode): a physical value is valid
when it lies in [minimum - |scale| * 1e-6, maximum + |scale| * 1e-6]. The decoder checks the
equivalent raw interval, computed exactly at load with cantools' own raw-to-physical conversion,
so every frame the encoder emits decodes and a raw value cantools maps outside the range raises.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cantools
from cantools.database.errors import UnsupportedDatabaseFormatError

from sea_daemon.errors import FrameLengthError, ProtocolError, SignalRangeError, UnknownFrameError
from sea_daemon.protocol.messages import MESSAGE_TYPES, Message, Node

#: Frame id = function code (bits 10..4) | node id (bits 3..0).
NODE_ID_MASK = 0x00F
FUNCTION_MASK = 0x7F0
#: Node ids a board may be given (0 means "all" in VERSION_REQ.TargetNode).
NODE_ID_MIN, NODE_ID_MAX = 1, 15
#: Message attribute (sea.dbc): 1 = the frame id is never remapped by the node-id map (ESTOP).
FIXED_ID_ATTRIBUTE = "FixedId"
#: cantools' strict-encode tolerance, in scale steps, around a signal's [minimum|maximum].
RANGE_TOLERANCE_STEPS = 1e-6

PACKAGE_DBC = Path(__file__).with_name("sea.dbc")

Decoder = Callable[[bytes | bytearray | memoryview], Message]
Encoder = Callable[[Any], bytes]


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
    #: Raw interval the decoder accepts (exact image of the tolerant physical range).
    raw_lo: int
    raw_hi: int
    #: Physical interval the encoder accepts (cantools' strict check, tolerance included).
    phys_lo: float
    phys_hi: float

    @property
    def is_integer(self) -> bool:
        """True when raw and physical are the same integer (scale 1, offset 0)."""
        return self.scale == 1 and self.offset == 0

    @property
    def raw_bounds(self) -> tuple[int, int]:
        """Raw range the bit width allows."""
        return _bit_bounds(self.length, self.signed)

    @property
    def allowed_raw(self) -> tuple[int, int]:
        """Raw range the DBC's [min|max] allows (within the bit width)."""
        return self.raw_lo, self.raw_hi

    @property
    def byte_aligned(self) -> bool:
        """True when the signal is a whole 1, 2, 4 or 8-byte field (a plain struct code)."""
        return self.start % 8 == 0 and self.length in (8, 16, 32, 64)


def _bit_bounds(length: int, signed: bool) -> tuple[int, int]:
    if signed:
        return -(1 << (length - 1)), (1 << (length - 1)) - 1
    return 0, (1 << length) - 1


def _first_true(pred: Callable[[int], bool], lo: int, hi: int) -> int:
    """Smallest r in [lo, hi] with pred(r) true, for a monotone pred; hi + 1 if none."""
    if not pred(hi):
        return hi + 1
    while lo < hi:
        mid = (lo + hi) // 2
        if pred(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo


def _raw_interval(
    to_phys: Callable[[int], float], bits: tuple[int, int], lo: float, hi: float, scale: float
) -> tuple[int, int]:
    """Exact raw interval whose physical image (by `to_phys`) lies in [lo, hi]."""
    b_lo, b_hi = bits
    if scale > 0:
        first = _first_true(lambda r: to_phys(r) >= lo, b_lo, b_hi)
        last = _first_true(lambda r: to_phys(r) > hi, b_lo, b_hi) - 1
    else:
        first = _first_true(lambda r: to_phys(r) <= hi, b_lo, b_hi)
        last = _first_true(lambda r: to_phys(r) < lo, b_lo, b_hi) - 1
    return first, last


def _signal_layout(msg_name: str, s: Any) -> SignalLayout:
    """Read one cantools signal, refusing what the codec does not support or cannot keep exact."""
    where = f"{msg_name}.{s.name}"
    if s.byte_order != "little_endian" or s.is_float or s.is_multiplexer or s.multiplexer_ids:
        raise ProtocolError(f"{where}: only little-endian, unmultiplexed integer signals")
    scale = float(s.scale)
    if scale == 0:
        raise ProtocolError(f"{where}: scale 0")
    tol = abs(s.conversion.scale) * RANGE_TOLERANCE_STEPS
    phys_lo = -float("inf") if s.minimum is None else s.minimum - tol
    phys_hi = float("inf") if s.maximum is None else s.maximum + tol
    bits = _bit_bounds(s.length, s.is_signed)

    def to_phys(raw: int) -> float:
        return float(s.conversion.raw_to_scaled(raw, decode_choices=False))

    raw_lo, raw_hi = _raw_interval(to_phys, bits, phys_lo, phys_hi, scale)
    if raw_lo > raw_hi:
        raise ProtocolError(f"{where}: no raw value maps into [{s.minimum}|{s.maximum}]")
    # Every physical value the encoder accepts must round to a raw value the decoder accepts,
    # i.e. the DBC's limits lie on the scale grid (within cantools' tolerance).
    for edge in (phys_lo, phys_hi):
        if abs(edge) != float("inf"):
            r = s.conversion.numeric_scaled_to_raw(edge)
            if not raw_lo <= r <= raw_hi:
                raise ProtocolError(
                    f"{where}: limit {edge!r} encodes to raw {r}, outside [{raw_lo}, {raw_hi}]: "
                    "the DBC range is not on the scale grid"
                )
    for raw in s.choices or {}:
        if not raw_lo <= int(raw) <= raw_hi:
            raise ProtocolError(f"{where}: value-table entry {raw} is outside [min|max]")
    return SignalLayout(
        name=s.name,
        field=snake(s.name),
        start=s.start,
        length=s.length,
        signed=s.is_signed,
        scale=scale,
        offset=float(s.offset),
        minimum=None if s.minimum is None else float(s.minimum),
        maximum=None if s.maximum is None else float(s.maximum),
        unit=s.unit or "",
        raw_lo=raw_lo,
        raw_hi=raw_hi,
        phys_lo=phys_lo,
        phys_hi=phys_hi,
    )


@dataclass(frozen=True, slots=True)
class MessageLayout:
    """One DBC message: its name, default id, length, node and signals."""

    name: str
    dbc_frame_id: int
    length: int
    node: int
    signals: tuple[SignalLayout, ...]
    cycle_time_ms: int | None
    send_type: str = "Cyclic"
    fixed_id: bool = False


class FrameCodec:
    """Encoder and decoder of one message, generated from its layout."""

    __slots__ = ("decode", "encode", "frame_id", "layout", "message_type")

    def __init__(
        self,
        layout: MessageLayout,
        frame_id: int,
        message_type: type[Message],
        encode: Encoder,
        decode: Decoder,
    ) -> None:
        self.layout = layout
        self.frame_id = frame_id
        self.message_type = message_type
        self.encode = encode
        self.decode = decode


def _read_layouts(db: Any) -> list[MessageLayout]:
    node_ids = {n.name: int(n.dbc.attributes["NodeId"].value) for n in db.nodes}
    msg_defaults = db.dbc.attribute_definitions if db.dbc is not None else {}
    layouts = []
    for msg in db.messages:
        if msg.is_extended_frame or msg.is_fd or msg.is_container:
            raise ProtocolError(f"{msg.name}: only classic CAN frames with 11-bit ids")
        sigs = tuple(_signal_layout(msg.name, s) for s in msg.signals)
        node = msg.frame_id & NODE_ID_MASK
        fixed = bool(int(_msg_attr(msg, FIXED_ID_ATTRIBUTE, msg_defaults, 0)))
        if node and not fixed and node not in node_ids.values():
            raise ProtocolError(f"{msg.name}: id 0x{msg.frame_id:03X} names no DBC node")
        layouts.append(
            MessageLayout(
                name=msg.name,
                dbc_frame_id=msg.frame_id,
                length=msg.length,
                node=node,
                signals=sigs,
                cycle_time_ms=msg.cycle_time,
                send_type=str(_msg_attr(msg, "GenMsgSendType", msg_defaults, "Cyclic")),
                fixed_id=fixed,
            )
        )
    return layouts


def _msg_attr(msg: Any, name: str, definitions: Mapping[str, Any], default: Any) -> Any:
    """Message attribute value, else the attribute's DBC default, else `default`."""
    attr = msg.dbc.attributes.get(name) if msg.dbc is not None else None
    if attr is not None:
        return attr.value
    definition = definitions.get(name)
    if definition is not None and definition.default_value is not None:
        return definition.default_value
    return default


# -- code generation ---------------------------------------------------------------------------

_STRUCT_CODES = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h"}
_STRUCT_CODES |= {(4, False): "I", (4, True): "i", (8, False): "Q", (8, True): "q"}


@dataclass(frozen=True, slots=True)
class _Run:
    """Contiguous bytes holding non-byte-aligned signals, read as one integer."""

    first_byte: int
    parts: tuple[tuple[str, int, int], ...]  # (struct variable, byte offset in run, size)


def _plan(layout: MessageLayout) -> tuple[str, list[str], dict[int, str], list[_Run]]:
    """Struct format of the frame; its variables; aligned signal -> variable; unaligned runs."""
    owner: list[int | None] = [None] * layout.length  # signal index of an aligned byte
    unaligned = [False] * layout.length
    for i, s in enumerate(layout.signals):
        lo, hi = s.start // 8, (s.start + s.length - 1) // 8
        for b in range(lo, hi + 1):
            if s.byte_aligned:
                owner[b] = i
            else:
                unaligned[b] = True
    fmt = "<"
    names: list[str] = []
    aligned: dict[int, str] = {}
    runs: list[_Run] = []
    b = 0
    while b < layout.length:
        owning = owner[b]
        if owning is not None:
            i = owning
            s = layout.signals[i]
            var = f"p{len(names)}"
            fmt += _STRUCT_CODES[(s.length // 8, s.signed)]
            names.append(var)
            aligned[i] = var
            b += s.length // 8
        elif unaligned[b]:
            end = b
            while end < layout.length and unaligned[end]:
                end += 1
            parts = []
            pos = b
            while pos < end:
                size = next(n for n in (8, 4, 2, 1) if pos + n <= end)
                var = f"p{len(names)}"
                fmt += _STRUCT_CODES[(size, False)]
                names.append(var)
                parts.append((var, pos - b, size))
                pos += size
            runs.append(_Run(b, tuple(parts)))
            b = end
        else:
            fmt += "x"
            b += 1
    return fmt, names, aligned, runs


def _run_of(s: SignalLayout, runs: list[_Run]) -> tuple[int, _Run]:
    byte = s.start // 8
    k = max(j for j, run in enumerate(runs) if run.first_byte <= byte)
    return k, runs[k]


def _fmt(x: float) -> str:
    return repr(float(x))


def _shown(s: SignalLayout) -> str:
    """The DBC range of a signal as written in error messages, with its unit."""

    def num(x: float | None) -> str:
        return "" if x is None else (str(int(x)) if float(x).is_integer() else repr(x))

    unit = f" {s.unit}" if s.unit else ""
    return f"outside [{num(s.minimum)}, {num(s.maximum)}]{unit}"


def _signal_parts(s: SignalLayout, runs: list[_Run]) -> list[tuple[str, int, int, int, int]]:
    """(struct variable, part bits, shift in part, width, position in signal) of each piece."""
    end = s.start + s.length
    pieces = []
    for run in runs:
        for var, off, size in run.parts:
            p_lo = 8 * (run.first_byte + off)
            p_hi = p_lo + 8 * size
            lo, hi = max(s.start, p_lo), min(end, p_hi)
            if lo < hi:
                pieces.append((var, 8 * size, lo - p_lo, hi - lo, lo - s.start))
    return pieces


def _piece_expr(var: str, bits: int, shift: int, width: int) -> str:
    """Expression of `width` bits at `shift` in a `bits`-wide part, with no needless mask."""
    expr = f"{var} >> {shift}" if shift else var
    if shift + width < bits:
        expr = f"({expr}) & {(1 << width) - 1:#x}" if shift else f"{expr} & {(1 << width) - 1:#x}"
    return expr


def _gen_decoder(layout: MessageLayout, per_node: bool) -> tuple[str, dict[str, Any]]:
    """Python source of `decode(data) -> Message` for one layout, and the tables it uses.

    An unaligned signal is summed from its pieces in the struct parts; when a signed signal's
    top piece lies in a one-byte part, a 256-entry table gives that piece already sign-extended
    (one index instead of a mask, a test and a subtraction)."""
    _, names, aligned, runs = _plan(layout)
    tables: dict[str, Any] = {}
    lines = ["def decode(data):", "    try:"]
    if names:
        lines.append(f"        {', '.join(names)}, = unpack(data)")
    else:
        lines.append("        unpack(data)")
    lines += [
        "    except struct_error:",
        f"        raise FrameLengthError(f'{layout.name}: expected {layout.length} bytes, "
        "got {len(data)}') from None",
    ]
    args = [str(layout.node)] if per_node else []
    for i, s in enumerate(layout.signals):
        v = f"v{i}"
        if i in aligned:
            raw = aligned[i]
        else:
            pieces = _signal_parts(s, runs)
            top = pieces[-1]
            sign_table = s.signed and top[1] == 8
            terms = []
            for piece in pieces:
                var, bits, shift, width, pos = piece
                if sign_table and piece == top:
                    name = f"S{i}"
                    sign = 1 << (width - 1)
                    tables[name] = tuple(
                        ((((x >> shift) & ((1 << width) - 1)) ^ sign) - sign) << pos for x in range(256)
                    )
                    terms.append(f"{name}[{var}]")
                    continue
                expr = _piece_expr(var, bits, shift, width)
                terms.append(f"(({expr}) << {pos})" if pos else expr)
            raw = " + ".join(terms)
            if s.signed and not sign_table:
                lines.append(f"    {v} = {raw}")
                lines.append(f"    if {v} & {1 << (s.length - 1):#x}:")
                lines.append(f"        {v} -= {1 << s.length:#x}")
                raw = v
        if (s.raw_lo, s.raw_hi) != s.raw_bounds:
            if not raw.isidentifier():
                lines.append(f"    {v} = {raw}")
                raw = v
            lines.append(f"    if not {s.raw_lo} <= {raw} <= {s.raw_hi}:")
            lines.append(
                f"        raise SignalRangeError(f'{layout.name}.{s.name}: raw value {{{raw}}} "
                f"outside [{s.raw_lo}, {s.raw_hi}]')"
            )
        if not raw.isidentifier():
            raw = f"({raw})"
        if s.is_integer:
            args.append(raw)
        elif s.offset:
            args.append(f"{raw} * {_fmt(s.scale)} + {_fmt(s.offset)}")
        else:
            args.append(f"{raw} * {_fmt(s.scale)}")
    tail = "," if len(args) == 1 else ""
    lines.append(f"    return new(T, ({', '.join(args)}{tail}))")
    return "\n".join(lines), tables


def _gen_encoder(layout: MessageLayout, per_node: bool) -> str:
    """Python source of `encode(msg) -> bytes`: range-checked like cantools' strict mode."""
    _, names, aligned, runs = _plan(layout)
    fields = [f"v{i}" for i in range(len(layout.signals))]
    unpack = ", ".join((["_node"] if per_node else []) + fields)
    lines = ["def encode(msg):", f"    {unpack}, = msg"]
    run_terms: list[list[str]] = [[] for _ in runs]
    values: dict[str, str] = {}
    for i, s in enumerate(layout.signals):
        v, r = f"v{i}", f"r{i}"
        shown = _shown(s)
        if s.is_integer:
            lines.append(f"    if {v}.__class__ is not int:")
            lines.append(f"        {v} = as_int({v}, '{layout.name}.{s.name}')")
            lines.append(f"    if not {s.raw_lo} <= {v} <= {s.raw_hi}:")
            lines.append(f"        raise SignalRangeError(f'{layout.name}.{s.name}: {{{v}!r}} {shown}')")
            lines.append(f"    {r} = {v}")
        else:
            lines.append(f"    if not {_fmt(s.phys_lo)} <= {v} <= {_fmt(s.phys_hi)}:")
            lines.append(f"        raise SignalRangeError(f'{layout.name}.{s.name}: {{{v}!r}} {shown}')")
            expr = f"{v} - {_fmt(s.offset)}" if s.offset else v
            lines.append(f"    {r} = round(({expr}) / {_fmt(s.scale)})")
        if i in aligned:
            values[aligned[i]] = r
        else:
            k, run = _run_of(s, runs)
            shift = s.start - 8 * run.first_byte
            term = f"({r} & {(1 << s.length) - 1:#x})" if s.signed else r
            run_terms[k].append(f"({term} << {shift})" if shift else term)
    for k, run in enumerate(runs):
        lines.append(f"    u{k} = {' | '.join(run_terms[k])}")
        for var, off, size in run.parts:
            src = f"(u{k} >> {8 * off})" if off else f"u{k}"
            values[var] = f"{src} & {(1 << (8 * size)) - 1:#x}"
    lines.append(f"    return pack({', '.join(values[n] for n in names)})")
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
            if isinstance(nid, bool) or not isinstance(nid, int):
                raise ProtocolError(f"node_ids: {name} = {nid!r} is not an integer")
            if not NODE_ID_MIN <= nid <= NODE_ID_MAX:
                raise ProtocolError(f"node_ids: {name} = {nid} is outside [{NODE_ID_MIN}, {NODE_ID_MAX}]")
            wanted[key] = nid
        by_id: dict[int, list[str]] = {}
        for name, nid in wanted.items():
            by_id.setdefault(nid, []).append(name)
        shared = {nid: names for nid, names in by_id.items() if len(names) > 1}
        if shared:
            text = "; ".join(f"{' and '.join(n)} both {nid}" for nid, n in sorted(shared.items()))
            raise ProtocolError(f"node_ids: node ids must be distinct ({text})")
        self.node_ids: dict[str, int] = wanted
        self.protocol_version = (
            int(db.dbc.attributes["ProtocolVersionMajor"].value),
            int(db.dbc.attributes["ProtocolVersionMinor"].value),
        )
        self._by_id: dict[int, FrameCodec] = {}
        self._by_name: dict[str, FrameCodec] = {}
        self._decoders: dict[int, Decoder] = {}
        self._encode_by_type: dict[type[Message], FrameCodec] = {}
        self._encode_by_node: dict[tuple[type[Message], int], FrameCodec] = {}
        for layout in self.layouts:
            self._compile(layout, dbc_nodes)

    def _compile(self, layout: MessageLayout, dbc_nodes: Mapping[int, str]) -> None:
        mtype = MESSAGE_TYPES.get(layout.name)
        if mtype is None:
            raise ProtocolError(f"{layout.name}: no typed message in protocol.messages")
        per_node = mtype._fields[0] == "node"
        if layout.node and not layout.fixed_id:
            frame_id = (layout.dbc_frame_id & FUNCTION_MASK) | self.node_ids[dbc_nodes[layout.node]]
        else:
            frame_id = layout.dbc_frame_id
        if frame_id in self._by_id:
            other = self._by_id[frame_id].layout.name
            raise ProtocolError(f"node-id map gives {other} and {layout.name} the same id 0x{frame_id:03X}")
        fmt = _plan(layout)[0]
        packer = struct.Struct(fmt)
        env: dict[str, Any] = {
            "T": mtype,
            "new": tuple.__new__,
            "unpack": packer.unpack,
            "pack": packer.pack,
            "struct_error": struct.error,
            "FrameLengthError": FrameLengthError,
            "SignalRangeError": SignalRangeError,
            "as_int": _as_int,
            "inf": float("inf"),
        }
        decoder_source, tables = _gen_decoder(layout, per_node)
        env.update(tables)
        exec(decoder_source, env)  # source generated from the DBC, not from input
        exec(_gen_encoder(layout, per_node), env)
        fc = FrameCodec(layout, frame_id, mtype, env["encode"], env["decode"])
        self._by_id[frame_id] = fc
        self._by_name[layout.name] = fc
        self._decoders[frame_id] = env["decode"]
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
            fc = self._encode_by_node.get((type(msg), cast(int, msg[0])))
            if fc is None:
                raise ProtocolError(f"no DBC message for {msg!r}")
        try:
            return fc.frame_id, fc.encode(msg)
        except ProtocolError:
            raise
        except (ValueError, OverflowError, TypeError, struct.error) as exc:  # a str, ...
            raise SignalRangeError(f"{fc.layout.name}: cannot encode {msg!r}: {exc}") from None

    def decode(self, frame_id: int, data: bytes | bytearray | memoryview) -> Message:
        """(frame id, data) -> typed message; raises UnknownFrameError, FrameLengthError, ..."""
        try:
            dec = self._decoders[frame_id]
        except KeyError:
            raise UnknownFrameError(f"unknown frame id 0x{frame_id:03X}") from None
        return dec(data)

    def decoders(self) -> dict[int, Decoder]:
        """Frame id -> decoder function, for a hot path that looks up and calls directly.

        Each decoder raises FrameLengthError and SignalRangeError like `decode`; a fresh dict,
        so the caller may filter it."""
        return dict(self._decoders)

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
    except (OSError, UnsupportedDatabaseFormatError) as exc:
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
