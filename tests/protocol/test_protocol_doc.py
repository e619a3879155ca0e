"""PROTOCOL.md's generated tables are current with sea.dbc."""

from __future__ import annotations

import subprocess
import sys

from protocol_helpers import ROOT

from sea_daemon.protocol.codec import Codec
from sea_daemon.protocol.doc import GENERATORS, generated_blocks, render_document

PROTOCOL_MD = ROOT / "firmware_protocol" / "PROTOCOL.md"


def test_every_generated_block_is_present() -> None:
    """The id plan, the message tables and the bus load are generated blocks."""
    blocks = generated_blocks(PROTOCOL_MD.read_text(encoding="utf-8"))
    assert set(blocks) == set(GENERATORS)
    assert all(body.strip() for body in blocks.values())


def test_generated_blocks_match_the_dbc(codec: Codec) -> None:
    """Regenerating from the DBC changes nothing (run update_protocol_md.py if this fails)."""
    text = PROTOCOL_MD.read_text(encoding="utf-8")
    assert render_document(text, codec) == text


def test_generated_block_detects_drift(codec: Codec) -> None:
    """A hand edit inside a block is undone by regeneration (so the check above can fail)."""
    text = PROTOCOL_MD.read_text(encoding="utf-8")
    edited = text.replace("| 0x102 | 0x10 | 2 | DRIVE_CMD", "| 0x103 | 0x10 | 3 | DRIVE_CMD")
    assert edited != text
    assert render_document(edited, codec) == text


def test_every_message_is_documented(codec: Codec) -> None:
    """Each DBC message has its own section in the message tables."""
    body = generated_blocks(PROTOCOL_MD.read_text(encoding="utf-8"))["messages"]
    for lay in codec.layouts:
        assert f"#### {lay.name} (0x{lay.dbc_frame_id:03X}," in body


def test_update_script_check_mode_passes() -> None:
    """`update_protocol_md.py --check` exits 0 on the committed file."""
    script = ROOT / "firmware_protocol" / "update_protocol_md.py"
    done = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
