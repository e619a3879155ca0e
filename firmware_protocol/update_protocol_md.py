"""Refill the generated tables of PROTOCOL.md from sea.dbc (run after changing the DBC).

    .venv/bin/python firmware_protocol/update_protocol_md.py [--check]

`--check` changes nothing and exits 1 when PROTOCOL.md is out of date.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sea_daemon.protocol.codec import load_codec
from sea_daemon.protocol.doc import render_document

HERE = Path(__file__).resolve().parent
DOC = HERE / "PROTOCOL.md"
DBC = HERE / "sea.dbc"


def main(argv: list[str] | None = None) -> int:
    """Rewrite PROTOCOL.md's generated blocks, or check that they are current."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if PROTOCOL.md is stale")
    args = parser.parse_args(argv)
    old = DOC.read_text(encoding="utf-8")
    new = render_document(old, load_codec(DBC))
    if args.check:
        if new != old:
            print(f"{DOC} is out of date: run {Path(__file__).name}", file=sys.stderr)
            return 1
        print(f"{DOC.name} is up to date")
        return 0
    if new != old:
        DOC.write_text(new, encoding="utf-8")
        print(f"updated {DOC}")
    else:
        print(f"{DOC.name} already up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
