"""Upload state machines: lossless, lossy (seeded faults) and pathological channels."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from hil.errors import RecordError, UploadError
from hil.protocol.codec import Codec, Offset
from hil.protocol.record import CHANNELS, decode_record, encode_record, quantize
from hil.protocol.upload import BLOCK_BYTES, UploadReceiver, UploadSender, n_blocks_for
from tests.hil.faulty_bus import FaultInjector
from tests.hil.upload_harness import lossy_transfer, make_record

N = 3000


def no_faults(seed: int) -> FaultInjector:
    return FaultInjector(seed, 0.0, 0.0, 0.0, 0.0)


def test_record_resolution_and_round_trip() -> None:
    rng = np.random.default_rng(1)
    ch = {
        "x_ref": rng.uniform(-100, 100, 500), "x1": rng.uniform(-150, 150, 500),
        "u": rng.uniform(-100, 100, 500), "i_coil": rng.uniform(-3, 3, 500),
    }
    back = decode_record(encode_record(ch), 500)
    for name in ("x_ref", "x1", "u"):
        assert np.max(np.abs(back[name] - ch[name])) <= 0.0025 + 1e-12  # half LSB of 0.005 %
    assert np.max(np.abs(back["i_coil"] - ch["i_coil"])) <= 0.5e-4 + 1e-12


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"x1": [0.0, 170.0]}, "x1: 170.0 % at sample 1 outside int16"),
        ({"i_coil": [0.0, np.nan]}, "i_coil: non-finite value at sample 1"),
        ({"u": [0.0]}, "u: length 1 differs"),
    ],
)
def test_record_rejects_bad_values(bad: dict, match: str) -> None:
    ch = {name: [0.0, 0.0] for name in CHANNELS}
    ch.update(bad)
    with pytest.raises(RecordError, match=match):
        quantize(ch)


@pytest.mark.parametrize("n", [0, 1, 23, 24, 25, 3000])
def test_lossless_transfer(n: int) -> None:
    rec = make_record(n)
    rx = lossy_transfer(rec, n, no_faults(0), no_faults(1))
    assert rx.done and rx.record() == rec
    assert rx.stats.blocks_ok == n_blocks_for(len(rec)) and rx.stats.timeouts == 0


def _check_runs(runs: int, **faults: float) -> tuple[int, int]:
    rec = make_record(N, seed=3)
    ok = failed = 0
    for seed in range(runs):
        up = FaultInjector(2 * seed + 1, **faults)
        down = FaultInjector(2 * seed, **faults)
        rx = lossy_transfer(rec, N, up, down)
        if rx.done:
            assert rx.record() == rec, f"SILENT CORRUPTION in run {seed}: {rx.stats}"
            ok += 1
        else:
            assert rx.failed and isinstance(rx.error, UploadError) and str(rx.error)
            with pytest.raises(UploadError):
                rx.record()
            failed += 1
    return ok, failed


def test_faulty_channel_default_rates() -> None:
    ok, failed = _check_runs(40)
    assert ok == 40 and failed == 0


@pytest.mark.slow
def test_faulty_channel_default_rates_many_runs() -> None:
    ok, failed = _check_runs(300)
    assert ok == 300, f"{failed} transfers failed at nominal fault rates"


def test_harsh_channel_never_silently_corrupts() -> None:
    # 2x drops, 4x dups and swaps, 5x bit flips: failures allowed, corruption never
    ok, failed = _check_runs(25, p_drop=0.02, p_dup=0.02, p_swap=0.02, p_flip=0.005)
    assert ok > 0
    print(f"harsh channel: {ok} verified, {failed} failed with UploadError")


def test_dead_channel_fails_with_clear_error() -> None:
    rx = lossy_transfer(make_record(100), 100, FaultInjector(0, p_drop=1.0), no_faults(1))
    assert rx.failed and "UPLOAD_INFO" in str(rx.error)
    dead_down_after_info = lossy_transfer(
        make_record(100), 100, no_faults(0), FaultInjector(1, p_drop=0.0, p_flip=1.0)
    )
    assert dead_down_after_info.failed  # every frame corrupted: must fail, not pass


def test_corrupt_record_crc_detected() -> None:
    """A bench whose UPLOAD_INFO CRC does not match its blocks: fail, never accept."""
    c = Codec()
    rec = make_record(200)
    sender = UploadSender(c, rec, 200)
    sender.record_crc ^= 1
    rx = UploadReceiver(c, 1, max_record_restarts=1)
    out = rx.start(0.0)
    for _ in range(10_000):
        if rx.done or rx.failed:
            break
        reply = []
        for m in out:
            f = c.decode(m)
            reply += sender.handle_request(f["base_block"], f["block_mask"])
        out = []
        for m in reply:
            out += rx.feed(c.decode(m), 0.0)
    assert rx.failed and "record CRC mismatch" in str(rx.error)
    assert rx.stats.record_restarts == 1


def test_block_layout() -> None:
    c = Codec()
    rec = make_record(100)  # 800 bytes -> 5 blocks (4 x 192 + 32)
    s = UploadSender(c, rec, 100)
    assert s.n_blocks == 5 == -(-800 // BLOCK_BYTES)
    frames = s.block_frames(4)
    data = [c.decode(m) for m in frames]
    assert [f.offset for f in data] == [Offset.UPLOAD_DATA] * 6 + [Offset.UPLOAD_BLOCK_CRC]
    assert data[0]["frame_no"] == 128 and data[-1]["n_frames"] == 6
    assert data[-1]["crc"] == zlib.crc32(rec[768:800])
    assert data[5]["chunk"] == rec[798:800] + bytes(4)  # zero padded

    def as_bytes(ms):
        return [(m.arbitration_id, bytes(m.data)) for m in ms]

    assert as_bytes(s.handle_request(3, 0b1111)) == as_bytes(s.block_frames(3) + s.block_frames(4))
    assert c.decode(s.handle_request(0, 0)[0]).offset is Offset.UPLOAD_INFO
