"""Codec figure: the project's DBC-compiled codec against cantools on the same messages.

Per message, timed round-robin: cantools' strict `Message.encode(values)` against
`Codec.encode(msg)` (type lookup included, as the loop calls it); cantools' `Message.decode(data,
decode_choices=False)` against the compiled per-message decoder (what `Actuator.ingest` calls);
and, as extra keys, both decodes by frame id (`Database.decode_message`, `Codec.decode`). The
figure is the mean over the five messages that cross the bus every control cycle.
"""

from __future__ import annotations

from typing import Any

from sea_daemon.bench.common import Mode, interleaved_best_us
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.protocol.messages import DriveCmd, Message, MotorFb, SpringFb, Sync, TorqueFb

#: One sample of every message that crosses the bus once per control cycle.
SAMPLES: dict[str, Message] = {
    "DRIVE_CMD": DriveCmd(0.1234, -1.5, 0, 1, 0, 7, 20),
    "SYNC": Sync(1234),
    "MOTOR_FB": MotorFb(-123456, -3.55, 9),
    "SPRING_FB": SpringFb(-0.0021, 0, 200),
    "TORQUE_FB": TorqueFb(1.25, 0, 17),
}


def per_message(codec: Codec, number: int, repeat: int) -> dict[str, dict[str, float]]:
    """Best us per call of cantools and the codec, encode and decode, for each sample message."""
    db = codec.db
    out: dict[str, dict[str, float]] = {}
    for name, msg in SAMPLES.items():
        fid, data = codec.encode(msg)
        values = db.decode_message(codec.to_cantools_id(fid), data, decode_choices=False)
        cm = db.get_message_by_frame_id(codec.to_cantools_id(fid))
        ct_id = codec.to_cantools_id(fid)
        if cm.encode(values) != data:
            raise AssertionError(f"{name}: cantools and the codec disagree on the bytes")
        encode, decode_by_id = codec.encode, codec.decode
        decode = codec.codec_for(name).decode
        if codec.decode(fid, data) != decode(data):
            raise AssertionError(f"{name}: decoders disagree")
        fns: list[Any] = [
            lambda cm=cm, values=values: cm.encode(values),
            lambda msg=msg, encode=encode: encode(msg),
            lambda cm=cm, data=data: cm.decode(data, decode_choices=False),
            lambda decode=decode, data=data: decode(data),
            lambda ct_id=ct_id, data=data: db.decode_message(ct_id, data, decode_choices=False),
            lambda fid=fid, data=data, dec=decode_by_id: dec(fid, data),
        ]
        ct_enc, enc, ct_dec, dec, ct_dec_id, dec_id = interleaved_best_us(fns, number, repeat)
        out[name] = {
            "encode_us": enc,
            "decode_us": dec,
            "cantools_encode_us": ct_enc,
            "cantools_decode_us": ct_dec,
            "decode_by_id_us": dec_id,
            "cantools_decode_by_id_us": ct_dec_id,
        }
    return out


def measure(mode: Mode, codec: Codec | None = None) -> dict[str, Any]:
    """The `codec` section: mean per-frame times over SAMPLES, plus the per-message table."""
    codec = codec or load_codec()
    # cantools is 5-10x slower: fewer calls keep its share of the run time reasonable
    rows = per_message(codec, max(100, mode.timeit_number // 3), mode.timeit_repeat)
    n = len(rows)
    section: dict[str, Any] = {
        key: sum(r[key] for r in rows.values()) / n for key in next(iter(rows.values()))
    }
    section["encode_speedup"] = section["cantools_encode_us"] / section["encode_us"]
    section["decode_speedup"] = section["cantools_decode_us"] / section["decode_us"]
    section["decode_by_id_speedup"] = section["cantools_decode_by_id_us"] / section["decode_by_id_us"]
    section["messages"] = rows
    return section
