"""Decode/encode timings of the project's codec against cantools (run by hand, not by pytest).

    .venv/bin/python tests/protocol/bench_codec.py

Prints the best of several timeit repeats per call, in microseconds; nothing is asserted
because timings on shared CI machines are not stable enough to gate on.
"""

from __future__ import annotations

import timeit
from typing import Any

from sea_daemon.protocol.codec import load_codec
from sea_daemon.protocol.messages import DriveCmd, Message, MotorFb, SpringFb

SAMPLES: dict[str, Message] = {
    "DRIVE_CMD": DriveCmd(0.1234, -1.5, 0, 1, 0, 7, 20),
    "MOTOR_FB": MotorFb(-123456, -3.55, 9),
    "SPRING_FB": SpringFb(-0.0021, 0, 200),
}


def best_us(stmt: str, env: dict[str, Any], number: int = 100_000, repeat: int = 7) -> float:
    """Best per-call time of `stmt` over `repeat` runs of `number` calls, in microseconds."""
    times = timeit.Timer(stmt, globals=env).repeat(repeat=repeat, number=number)
    return min(times) / number * 1e6


def main() -> None:
    """Measure and print one line per message."""
    codec = load_codec()
    db = codec.db
    decoders = codec.decoders()
    print(
        f"{'message':<10} {'cantools':>9} {'codec':>8} {'hot':>8} {'x':>6} {'x hot':>6}"
        f" {'ct enc':>8} {'enc':>7}   (us per call)"
    )
    for name, msg in SAMPLES.items():
        fid, data = codec.encode(msg)
        values = db.decode_message(fid, data, decode_choices=False)
        env = {
            "db": db,
            "codec": codec,
            "dec": decoders[fid],
            "fid": fid,
            "data": data,
            "msg": msg,
            "values": values,
            "cm": db.get_message_by_frame_id(fid),
        }
        ct = best_us("db.decode_message(fid, data, decode_choices=False)", env, 20_000)
        ours = best_us("codec.decode(fid, data)", env)
        hot = best_us("dec(data)", env)
        ct_enc = best_us("cm.encode(values, strict=True)", env, 20_000)
        enc = best_us("codec.encode(msg)", env)
        print(
            f"{name:<10} {ct:9.3f} {ours:8.3f} {hot:8.3f} {ct / ours:6.1f} {ct / hot:6.1f}"
            f" {ct_enc:8.3f} {enc:7.3f}"
        )


if __name__ == "__main__":
    main()
