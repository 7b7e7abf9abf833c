"""DBC / codec tests: round trips, length and range checks, ids with base offset."""

from __future__ import annotations

import math
import zlib

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import ForeignFrame, FrameError
from hil.protocol import codec as protocol
from hil.protocol.codec import Codec, Offset
from hil.protocol.params import BenchParams

codec = Codec()
u32 = st.integers(0, 0xFFFFFFFF)
u8 = st.integers(0, 255)


def test_dbc_loads_strict_and_matches_offsets() -> None:
    db = protocol.load_database()
    assert {m.frame_id for m in db.messages} == {int(o) for o in Offset}
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame and m.name == Offset(m.frame_id).name
        assert 0 <= m.frame_id < protocol.ID_SPAN


def test_dbc_hash_is_crc32_of_text() -> None:
    assert protocol.dbc_hash() == zlib.crc32(protocol.dbc_text().encode())
    assert protocol.dbc_hash() != 0


@pytest.mark.parametrize("base", [0x000, 0x100, 0x7E0])
def test_base_offset_ids(base: int) -> None:
    c = Codec(base)
    msg = c.encode(Offset.HOST_HEARTBEAT, session_id=1, seq=2)
    assert msg.arbitration_id == base + 4 and not msg.is_extended_id and msg.dlc == 8
    assert c.decode(msg).offset is Offset.HOST_HEARTBEAT


@pytest.mark.parametrize("base", [0x101, -0x20, 0x800, 0x7F0])
def test_bad_base_rejected(base: int) -> None:
    with pytest.raises(ValueError, match="base_id"):
        Codec(base)


def test_other_bench_is_foreign() -> None:
    other = Codec(0x120)
    msg = other.encode(Offset.TAKE, session_id=9, seq=0, lease_ms=1000)
    with pytest.raises(ForeignFrame):
        codec.decode(msg)


@settings(max_examples=200, deadline=None)
@given(sid=u32, seq=u8, lease=st.integers(100, 60000))
def test_take_round_trip(sid: int, seq: int, lease: int) -> None:
    if sid == 0:
        with pytest.raises(FrameError, match="TAKE"):
            codec.encode(Offset.TAKE, session_id=sid, seq=seq, lease_ms=lease)
        return
    f = codec.decode(codec.encode(Offset.TAKE, session_id=sid, seq=seq, lease_ms=lease))
    assert (f["session_id"], f["seq"], f["lease_ms"]) == (sid, seq, lease)


@settings(max_examples=200, deadline=None)
@given(state=st.integers(0, 4), err=u8, boot=st.integers(0, 0xFFFF), owner=u32)
def test_bench_heartbeat_round_trip(state: int, err: int, boot: int, owner: int) -> None:
    f = codec.decode(
        codec.encode(
            Offset.BENCH_HEARTBEAT, state=state, last_error=err, boot_counter=boot,
            session_owner=owner,
        )
    )
    assert f.signals == {
        "state": state, "last_error": err, "boot_counter": boot, "session_owner": owner,
    }


finite_pos = st.floats(0.0, 1e6, allow_nan=False, width=32)


@settings(max_examples=200, deadline=None)
@given(
    q11=finite_pos, q22=finite_pos, zeta=finite_pos,
    lam=st.floats(0.0010000000474974513, 1e3, width=32), t_p=st.floats(0.00009999999747378752, 10.0, width=32),
    scen=u32,
)
def test_param_frames_and_ack_round_trip(q11, q22, zeta, lam, t_p, scen) -> None:
    p = BenchParams(q11, q22, zeta, lam, t_p, scen).as_float32()
    for idx, (off, name, val) in enumerate(zip(protocol.PARAM_OFFSETS, protocol.PARAM_SIGNALS, p.values(),
                                               strict=True)):
        f = codec.decode(codec.encode(off, session_id=5, **{name: val}))
        assert f[name] == val
        ack = codec.decode(codec.encode(Offset.PARAM_ACK, param_index=idx, **{name: val}))
        assert ack["param_index"] == idx and ack[name] == val


@settings(max_examples=100, deadline=None)
@given(frame_no=st.integers(0, 0xFFFF), chunk=st.binary(min_size=6, max_size=6))
def test_upload_data_fast_path_matches_dbc(frame_no: int, chunk: bytes) -> None:
    msg = codec.encode_upload_data(frame_no, chunk)
    via_dbc = codec.db.get_message_by_name("UPLOAD_DATA").decode(bytes(msg.data))
    assert via_dbc == {"frame_no": frame_no, "payload": int.from_bytes(chunk, "little")}
    f = codec.decode(msg)
    assert (f["frame_no"], f["chunk"]) == (frame_no, chunk)


@pytest.mark.parametrize("offset", list(Offset))
@pytest.mark.parametrize("length", [0, 7])
def test_wrong_length_rejected_naming_frame(offset: Offset, length: int) -> None:
    msg = can.Message(arbitration_id=codec.can_id(offset), data=bytes(length), is_extended_id=False)
    with pytest.raises(FrameError, match=offset.name):
        codec.decode(msg)


def test_unknown_offset_in_window_rejected() -> None:
    msg = can.Message(arbitration_id=0x100 + 0x1F, data=bytes(8), is_extended_id=False)
    with pytest.raises(FrameError, match="0x1F"):
        codec.decode(msg)


def test_extended_and_error_frames_are_foreign() -> None:
    with pytest.raises(ForeignFrame):
        codec.decode(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=True))
    with pytest.raises(ForeignFrame):
        codec.decode(can.Message(arbitration_id=0x101, is_error_frame=True, is_extended_id=False))


@pytest.mark.parametrize(
    "offset, signals, match",
    [
        (Offset.TAKE, {"session_id": 1, "seq": 0, "lease_ms": 99}, "lease_ms"),
        (Offset.TAKE, {"session_id": 1, "seq": 256, "lease_ms": 1000}, "seq"),
        (Offset.PARAM_TP, {"session_id": 1, "t_p": 11.0}, "t_p"),
        (Offset.PARAM_Q11, {"session_id": 1, "q11": -1.0}, "q11"),
        (Offset.PARAM_Q11, {"session_id": 1, "q11": math.nan}, "q11"),
        (Offset.PARAM_LAMBDA, {"session_id": 1, "lambda": math.inf}, "lambda"),
        (Offset.BENCH_HEARTBEAT, {"state": 5, "last_error": 0, "boot_counter": 0, "session_owner": 0}, "state"),
        (Offset.UPLOAD_REQUEST, {"session_id": 1, "base_block": 2048, "block_mask": 1}, "base_block"),
        (Offset.START, {"session_id": 1, "seq": 0}, "START"),
    ],
)
def test_out_of_range_or_missing_rejected(offset: Offset, signals: dict, match: str) -> None:
    with pytest.raises(FrameError, match=match):
        codec.encode(offset, **signals)


def test_params_digest_and_validation() -> None:
    p = BenchParams(1.0, 0.5, 2.0, 0.95, 0.01, 3)
    assert p.as_float32().digest() == p.as_float32().digest()
    assert p.as_float32().digest() != BenchParams(1.0, 0.5, 2.0, 0.95, 0.02, 3).as_float32().digest()
    assert p.as_float32().t_p == float(np.float32(0.01))
    with pytest.raises(ValueError, match="zeta"):
        BenchParams(1.0, 0.5, math.nan, 0.95, 0.01, 3)
    with pytest.raises(ValueError, match="scenario_id"):
        BenchParams(1.0, 0.5, 1.0, 0.95, 0.01, -1)
