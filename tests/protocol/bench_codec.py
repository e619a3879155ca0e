"""Decode/encode timings of the project's codec against cantools (run by hand, not by pytest).

    .venv/bin/python tests/protocol/bench_codec.py

Prints the best of several timeit repeats per call, in microseconds, per message; nothing is
asserted because timings on shared CI machines are not stable enough to gate on. The
measurement is `sea_daemon.bench.codec` (the `codec` figure of `sea bench`).
"""

from __future__ import annotations

from sea_daemon.bench.codec import per_message
from sea_daemon.protocol.codec import load_codec


def main() -> None:
    """Measure and print one line per message."""
    rows = per_message(load_codec(), number=30_000, repeat=7)
    print(
        f"{'message':<10} {'ct enc':>8} {'enc':>7} {'x':>5}  {'ct dec':>8} {'dec':>7} {'x':>5}"
        f"  {'ct by id':>8} {'by id':>7} {'x':>5}   (us per call)"
    )
    for name, r in rows.items():
        print(
            f"{name:<10} {r['cantools_encode_us']:8.3f} {r['encode_us']:7.3f} "
            f"{r['cantools_encode_us'] / r['encode_us']:5.1f}  {r['cantools_decode_us']:8.3f} "
            f"{r['decode_us']:7.3f} {r['cantools_decode_us'] / r['decode_us']:5.1f}  "
            f"{r['cantools_decode_by_id_us']:8.3f} {r['decode_by_id_us']:7.3f} "
            f"{r['cantools_decode_by_id_us'] / r['decode_by_id_us']:5.1f}"
        )


if __name__ == "__main__":
    main()
