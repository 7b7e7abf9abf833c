"""Helpers for upload tests: test records and a pure lossy-channel transfer loop."""

from __future__ import annotations

from typing import Unpack

import numpy as np

from hil.errors import ForeignFrame, FrameError
from hil.protocol.codec import Codec, Offset
from hil.protocol.record import SAMPLE_RATE_HZ, encode_record
from hil.protocol.upload import UploadOptions, UploadReceiver, UploadSender
from tests.hil.faulty_bus import FaultInjector


def make_record(n: int, seed: int = 0) -> bytes:
    """A step-response-like record of *n* samples with noise (bytes)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / SAMPLE_RATE_HZ
    x_ref = np.where(t > 0.02, 60.0, -20.0)
    x1 = x_ref * (1 - np.exp(-t / 0.01)) + rng.normal(0, 0.3, n)
    u = np.clip(100 * np.sin(40 * t) + rng.normal(0, 1, n), -100, 100)
    i = 1.2 + 0.8 * np.sin(7 * t) + rng.normal(0, 0.01, n)
    return encode_record({"x_ref": x_ref, "x1": x1, "u": u, "i_coil": i})


def lossy_transfer(
    record: bytes, n_samples: int, up: FaultInjector, down: FaultInjector, *,
    session_id: int = 0x1234_5678, codec: Codec | None = None, **rx_kwargs: Unpack[UploadOptions],
) -> UploadReceiver:
    """Run sender and receiver against each other through injectors (simulated
    time, no bus): *up* = host->bench channel, *down* = bench->host."""
    c = codec or Codec()
    sender = UploadSender(c, record, n_samples)
    rx = UploadReceiver(c, session_id, **rx_kwargs)
    now = 0.0
    to_bench = up.apply_all(rx.start(now))
    to_host: list = []
    steps = 0
    while not (rx.done or rx.failed):
        steps += 1
        if steps > 5_000_000:
            raise RuntimeError("transfer loop did not terminate")
        if to_bench:
            try:
                f = c.decode(to_bench.pop(0))
            except (ForeignFrame, FrameError):
                continue
            if f.offset is Offset.UPLOAD_REQUEST and f["session_id"] == session_id:
                to_host += down.apply_all(sender.handle_request(f["base_block"], f["block_mask"]))
        elif to_host:
            try:
                f = c.decode(to_host.pop(0))
            except (ForeignFrame, FrameError):
                continue
            to_bench += up.apply_all(rx.feed(f, now))
        else:
            to_host += down.flush()
            to_bench += up.flush()
            if not (to_host or to_bench):
                now += rx.timeout_s
                to_bench += up.apply_all(rx.poll(now))
    return rx
