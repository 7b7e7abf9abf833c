"""The bench DBC with absolute ids (hil.protocol.dbc_export, ``mptsc bench dbc``)."""

from __future__ import annotations

import subprocess
import sys

import cantools
import pytest

from hil.protocol.codec import ID_SPAN, dbc_hash, load_database
from hil.protocol.dbc_export import (
    absolute_database,
    absolute_dbc_text,
    bus_database,
    write_dbc,
)
from tests.hil.hil_helpers import REPO

#: payloads decoded by both databases (every bit pattern class: zeros, ones, mixed)
PAYLOADS = [bytes(8), bytes([0xFF] * 8), bytes(range(1, 9)), bytes([0, 0, 0, 0, 1, 0, 0, 0])]


def _decode(db, frame_id: int, data: bytes):
    try:
        return repr(db.decode_message(frame_id, data, scaling=False, decode_choices=False))  # repr: nan == nan
    except Exception as exc:  # noqa: BLE001 - both databases must fail alike
        return type(exc).__name__


@pytest.mark.parametrize("base_id", [0x000, 0x100, 0x120, 0x7E0])
def test_absolute_ids_decode_like_the_offset_dbc(base_id: int) -> None:
    off = load_database()
    db = cantools.database.load_string(absolute_dbc_text(base_id), database_format="dbc", strict=True)
    assert sorted(m.frame_id for m in db.messages) == sorted(base_id + m.frame_id for m in off.messages)
    for m in off.messages:
        for data in PAYLOADS:
            assert _decode(db, base_id + m.frame_id, data) == _decode(off, m.frame_id, data), m.name
        assert db.get_message_by_frame_id(base_id + m.frame_id).name == m.name
    for fid in range(base_id, base_id + ID_SPAN):  # ids outside the protocol stay unknown
        if fid - base_id not in {m.frame_id for m in off.messages}:
            with pytest.raises(KeyError):
                db.get_message_by_frame_id(fid)


def test_ident_hash_stays_on_the_offset_dbc(tmp_path) -> None:
    before = dbc_hash()
    p = write_dbc(tmp_path / "x" / "b.dbc", 0x120)
    assert p.is_file() and dbc_hash() == before
    import zlib

    assert zlib.crc32(p.read_text(encoding="utf-8").encode()) != before


def test_bad_base_id() -> None:
    with pytest.raises(ValueError, match="multiple of 0x20"):
        absolute_database(0x121)
    with pytest.raises(ValueError, match="multiple of 0x20"):
        absolute_database(0x800)


def test_bus_database_joins_benches() -> None:
    db = bus_database([("bench-a", 0x100), ("bench-b", 0x120)])
    off = load_database()
    assert len(db.messages) == 2 * len(off.messages)
    assert db.get_message_by_frame_id(0x110).name == "bench_a_BENCH_HEARTBEAT"
    assert db.get_message_by_frame_id(0x130).name == "bench_b_BENCH_HEARTBEAT"
    cantools.database.load_string(db.as_dbc_string(), database_format="dbc", strict=True)
    with pytest.raises(ValueError, match="share a base id"):
        bus_database([("a", 0x100), ("b", 0x100)])


def test_cli_writes_dbc_that_cantools_decode_reads(tmp_path) -> None:
    out = tmp_path / "bench.dbc"
    env = {"PYTHONPATH": str(REPO)}
    import os

    env = {**os.environ, **env}
    r = subprocess.run([sys.executable, "-m", "mptsc", "bench", "dbc", "--base-id", "0x120", "--out", str(out)],
                       capture_output=True, text=True, env=env, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == absolute_dbc_text(0x120).encode("utf-8")
    # cantools' own command line decodes a candump line with an absolute id (BENCH_HEARTBEAT of 0x120)
    data = bytes(8)
    line = f"  vcan0  130   [8]  {' '.join(f'{b:02X}' for b in data)}\n"
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(out)], input=line,
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert "BENCH_HEARTBEAT(" in r.stdout and "Unknown frame id" not in r.stdout
    r = subprocess.run([sys.executable, "-m", "mptsc", "bench", "dbc", "--base-id", "0x130"],
                       capture_output=True, text=True, env=env, cwd=REPO)
    assert r.returncode == 1 and "multiple of 0x20" in r.stderr
