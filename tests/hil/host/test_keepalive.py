"""The keep-alive thread: heartbeats on time while the campaign thread makes progress (marks or
CPU time), none once it is stuck, statistics of what it did."""

from __future__ import annotations

import threading
import time

import pytest

from hil.host.keepalive import KeepAlive, KeepAliveStats

PERIOD = 0.02
STALL = 0.15


class Recorder:
    """A heartbeat sink that stamps every call (monotonic s)."""

    def __init__(self, fail_first: int = 0) -> None:
        self.t: list[float] = []
        self.fail_first = fail_first
        self.lock = threading.Lock()

    def __call__(self) -> None:
        with self.lock:
            if self.fail_first > 0:
                self.fail_first -= 1
                raise OSError("tx queue full")
            self.t.append(time.monotonic())


def run_in_thread(body) -> threading.Thread:
    th = threading.Thread(target=body, daemon=True)
    th.start()
    return th


def test_heartbeats_on_period_while_marked() -> None:
    rec = Recorder()
    ka = KeepAlive(rec, period_s=PERIOD, stall_s=STALL)
    done = threading.Event()

    def campaign() -> None:
        ka.hold()
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:  # sleeps (no CPU) but marks progress, as pump() does
            ka.progress()
            time.sleep(0.01)
        ka.release()
        done.set()

    run_in_thread(campaign).join(5.0)
    assert done.is_set() and not ka.active
    # about 25 heartbeats in 0.5 s; a loaded machine may lose a few, never send more
    assert 10 <= len(rec.t) <= 26
    assert ka.stats.sent == len(rec.t) and ka.stats.stalls == 0
    assert len(ka.stats.gaps_s) == ka.stats.sent
    assert ka.stats.max_gap_s == pytest.approx(max(ka.stats.gaps_s))
    n = len(rec.t)
    time.sleep(3 * PERIOD)
    assert len(rec.t) == n  # released: no more heartbeats


def test_cpu_bound_thread_counts_as_progress() -> None:
    """A thread that computes (writes a record, checks it) without calling the client keeps
    the bench: its CPU clock advances."""
    rec = Recorder()
    ka = KeepAlive(rec, period_s=PERIOD, stall_s=STALL)

    def campaign() -> None:
        ka.hold()
        t_end = time.monotonic() + 0.6
        x = 0
        while time.monotonic() < t_end:
            x += sum(range(1000))
        ka.release()

    run_in_thread(campaign).join(5.0)
    assert ka.stats.stalls == 0
    assert ka.stats.sent >= 0.6 / PERIOD / 3  # on time most of the time even on one busy core


def test_blocked_thread_stops_heartbeats_after_stall() -> None:
    rec = Recorder()
    ka = KeepAlive(rec, period_s=PERIOD, stall_s=STALL)
    held, stuck_at, hang = threading.Event(), [], threading.Event()

    def campaign() -> None:
        ka.hold()
        held.set()
        stuck_at.append(time.monotonic())
        hang.wait(2.0)  # blocked: no marks, no CPU

    th = run_in_thread(campaign)
    assert held.wait(2.0)
    time.sleep(STALL + 0.4)
    last = rec.t[-1]
    assert last - stuck_at[0] <= STALL + 2 * PERIOD + 0.05  # heartbeats stopped within stall_s
    assert ka.stats.stalls == 1 and ka.stats.longest_stall_s > STALL
    n = len(rec.t)
    time.sleep(0.1)
    assert len(rec.t) == n
    # progress again: heartbeats resume, a second stall would count again
    ka.progress()
    time.sleep(4 * PERIOD)
    assert len(rec.t) > n
    hang.set()
    th.join(2.0)
    ka.release()


def test_send_errors_counted_and_retried() -> None:
    rec = Recorder(fail_first=3)
    ka = KeepAlive(rec, period_s=PERIOD, stall_s=STALL)

    def campaign() -> None:
        ka.hold()
        for _ in range(30):
            ka.progress()
            time.sleep(0.01)
        ka.release()

    run_in_thread(campaign).join(5.0)
    assert ka.stats.send_errors == 3
    assert ka.stats.sent == len(rec.t) >= 3


def test_hold_resets_statistics() -> None:
    ka = KeepAlive(Recorder(), period_s=PERIOD, stall_s=STALL)
    ka.hold()
    ka.stats.stalls = 7
    ka.hold()
    assert ka.stats.stalls == 0 and ka.active
    ka.release()
    assert not ka.active


def test_period_must_be_below_stall() -> None:
    with pytest.raises(ValueError, match="period_s"):
        KeepAlive(Recorder(), period_s=0.2, stall_s=0.1)


def test_percentile_gap() -> None:
    st = KeepAliveStats(gaps_s=[0.1] * 98 + [0.5, 2.0])
    assert st.percentile_gap_s(50) == 0.1
    assert st.percentile_gap_s(99) == 0.5
    assert st.percentile_gap_s(100) == 2.0
    assert KeepAliveStats().percentile_gap_s(99) == 0.0
