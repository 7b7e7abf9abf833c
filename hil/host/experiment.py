"""One experiment through a :class:`hil.host.client.BenchClient`: write and verify parameters,
start, wait, fetch and verify the record, check it against the RESULT, UPLOAD_DONE.

:func:`run_experiment` raises on anything the host cannot trust (timeouts, bench reset,
inconsistent RESULT) and returns a :class:`Measurement` otherwise; it never repeats the
physical run itself (the caller's recorded retry policy decides, :mod:`hil.host.runner`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from hil.errors import (
    BenchFault,
    BenchRefused,
    BenchTimeout,
    InconsistentResult,
    WatchdogAbort,
)
from hil.host.client import BenchClient
from hil.protocol.codec import ErrorCode, Limit, Outcome
from hil.protocol.params import BenchParams
from hil.protocol.record import SAMPLE_RATE_HZ, decode_record
from hil.protocol.upload import UploadOptions

#: START refusals that mean "parameters not (all) there": rewrite them, bounded
_REWRITE_CODES = (ErrorCode.PARAMS_INCOMPLETE, ErrorCode.DIGEST_MISMATCH)


@dataclass
class Measurement:
    """A verified experiment.

    Attributes:
        outcome: COMPLETE or LIMIT_ABORT.
        limit: which limit ended a LIMIT_ABORT.
        channels: x_ref, x1, u [%], i_coil [A] (n_samples,) decoded from the record.
        record: the verified record bytes.
        n_samples: recorded samples (10 kHz).
        timings: wall times [s] of the phases (params, run, upload, total).
    """

    outcome: Outcome
    limit: Limit
    channels: dict[str, np.ndarray]
    record: bytes
    n_samples: int
    timings: dict[str, float] = field(default_factory=dict)


def run_experiment(
    client: BenchClient, params: BenchParams, expected_samples: int, *, result_timeout_s: float,
    upload_timeout_s: float = 60.0, max_rewrites: int = 3, upload_kwargs: UploadOptions | None = None,
) -> Measurement:
    """Run one experiment on a bench *client* holds (TAKE done).

    Args:
        params: candidate parameters and scenario id (rounded to float32 on the way).
        expected_samples: samples of a complete run of the scenario.
        result_timeout_s: wall time allowed from START to RESULT [s].
        upload_timeout_s: wall time allowed for the upload [s].
        max_rewrites: parameter rewrites after PARAMS_INCOMPLETE / DIGEST_MISMATCH.
    """
    t0 = time.perf_counter()
    for attempt in range(max_rewrites + 1):
        p32 = client.write_params(params)
        t_params = time.perf_counter()
        try:
            client.start(p32)
            break
        except BenchRefused as exc:
            if exc.code not in _REWRITE_CODES or attempt == max_rewrites:
                raise
    client.wait_result(result_timeout_s, poll_after_s=expected_samples / SAMPLE_RATE_HZ + client.reply_timeout_s)
    t_run = time.perf_counter()
    record, n, res = client.fetch(upload_timeout_s, **(upload_kwargs or {}))
    t_up = time.perf_counter()
    if res.outcome is Outcome.FAULT:
        raise BenchFault("bench reported FAULT during the experiment")
    if res.outcome is Outcome.WATCHDOG_ABORT:
        raise WatchdogAbort("bench watchdog aborted the experiment (host heartbeats missing)")
    if res.outcome is Outcome.HOST_ABORT:
        raise InconsistentResult("RESULT says HOST_ABORT but this host did not abort")
    want_ms = int(round(n * 1000.0 / SAMPLE_RATE_HZ))
    if res.duration_ms != min(want_ms, 0xFFFF):
        raise InconsistentResult(f"RESULT duration {res.duration_ms} ms, record holds {n} samples")
    if res.outcome is Outcome.COMPLETE and (n != expected_samples or res.limit is not Limit.NONE):
        raise InconsistentResult(f"COMPLETE with {n} samples (expected {expected_samples}), limit {res.limit.name}")
    if res.outcome is Outcome.LIMIT_ABORT and (res.limit is Limit.NONE or n > expected_samples):
        raise InconsistentResult(f"LIMIT_ABORT with limit {res.limit.name} and {n} samples")
    client.upload_done()
    channels = decode_record(record, n)
    t_end = time.perf_counter()
    return Measurement(
        res.outcome, res.limit, channels, record, n,
        {"params_s": t_params - t0, "run_s": t_run - t_params, "upload_s": t_up - t_run, "total_s": t_end - t0},
    )


__all__ = ["BenchFault", "BenchTimeout", "InconsistentResult", "Measurement", "WatchdogAbort", "run_experiment"]
