"""Keep-alive of a held bench session: HOST_HEARTBEAT from a thread of its own, on time whatever
the campaign thread does - but only while that thread makes progress.

Why a thread: the campaign thread receives, uploads, checks and writes records (npz, MF4, the
journal); on a slow or loaded host any of these can take longer than a lease, and a heartbeat
sent between them comes too late. Why not the kernel (SocketCAN's broadcast manager, python-can
``send_periodic``): it goes on sending for a process that hangs or is stopped, and the bench's
watchdog would never take the valve of a dead host to its safe state.

Progress: the campaign thread (the one that calls :meth:`KeepAlive.hold`) counts as alive while

* it marks progress (:meth:`KeepAlive.progress`; :class:`hil.host.client.BenchClient` does at
  every receive and send), or
* its CPU time advances (the thread's CPU clock, ``time.pthread_getcpuclockid``): checking a
  record, writing it, computing metrics use the CPU even where they call no client method.

A thread that does neither for ``stall_s`` - blocked on a lock, in an I/O call that does not
return, waiting for an event that never comes - is stuck: the heartbeats stop, and the bench's
lease runs out one lease after the last one (so the bench is lost at most ``stall_s`` + lease
after the thread got stuck). ``stall_s`` must be below the lease. A stopped process (SIGSTOP)
stops this thread too.

The heartbeat thread measures on its own clock what it could not do: the longest gap between
two heartbeats it sent (:attr:`KeepAliveStats.max_gap_s`; a gap above the period means this
process was not scheduled, or the campaign thread was stuck), so a lost bench can be reported
as "the host stalled for X s" rather than as a bench fault.

Times in s, on the clock given (monotonic).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["KeepAlive", "KeepAliveStats"]

#: at most this many heartbeat gaps are kept per session for the percentiles (a 1 h session)
_MAX_GAPS = 36_000


@dataclass
class KeepAliveStats:
    """What the heartbeat thread did in one held session.

    Attributes:
        sent: heartbeats sent.
        max_gap_s: longest time between two heartbeats (the first measured from :meth:`KeepAlive.hold`) [s].
        gaps_s: the gaps, in order (at most ``_MAX_GAPS``) [s].
        stalls: times the campaign thread was found stuck (heartbeats stopped).
        longest_stall_s: the longest time the campaign thread made no progress, as seen by
            the heartbeat thread [s].
        send_errors: heartbeats the bus refused (the next one is tried on time).
    """

    sent: int = 0
    max_gap_s: float = 0.0
    gaps_s: list[float] = field(default_factory=list)
    stalls: int = 0
    longest_stall_s: float = 0.0
    send_errors: int = 0

    def percentile_gap_s(self, q: float) -> float:
        """The *q*-th percentile (0..100) of the gaps [s] (nearest rank; 0 without gaps)."""
        if not self.gaps_s:
            return 0.0
        g = sorted(self.gaps_s)
        k = min(len(g) - 1, max(0, math.ceil(q / 100.0 * len(g)) - 1))
        return g[k]


class KeepAlive:
    """Heartbeats of one client from a daemon thread (see module doc).

    Args:
        send_heartbeat: sends one HOST_HEARTBEAT (thread-safe; may raise, counted and retried
            at the next period).
        period_s: heartbeat period [s].
        stall_s: the campaign thread is stuck after this long without progress [s] (> period).
        clock: monotonic clock [s].
    """

    def __init__(self, send_heartbeat: Callable[[], None], *, period_s: float, stall_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not 0 < period_s < stall_s:
            raise ValueError(f"need 0 < period_s < stall_s, got period_s={period_s}, stall_s={stall_s}")
        self._send = send_heartbeat
        self.period_s = period_s
        self.stall_s = stall_s
        self.clock = clock
        self.stats = KeepAliveStats()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._last_mark = 0.0
        self._owner_clock: int | None = None

    @property
    def active(self) -> bool:
        """Whether the heartbeat thread runs (a session is held)."""
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def progress(self) -> None:
        """The campaign thread made progress (cheap: one clock read)."""
        self._last_mark = self.clock()

    def hold(self) -> None:
        """Start heartbeating for the calling thread (the campaign thread); new statistics."""
        self.release()
        self.stats = KeepAliveStats()
        try:
            self._owner_clock = time.pthread_getcpuclockid(threading.get_ident())
        except (AttributeError, OSError):  # not on this platform: explicit progress marks only
            self._owner_clock = None
        self._stop = threading.Event()
        self.progress()
        self._thread = threading.Thread(target=self._run, args=(self._stop,), name="bench-keepalive", daemon=True)
        self._thread.start()

    def release(self) -> None:
        """Stop heartbeating (returns at once; the thread sends no more heartbeats)."""
        self._stop.set()
        t, self._thread = self._thread, None
        if t is not None and t is not threading.current_thread():
            t.join(timeout=1.0)

    def _owner_cpu_s(self) -> float | None:
        if self._owner_clock is None:
            return None
        try:
            return time.clock_gettime(self._owner_clock)
        except OSError:  # the campaign thread has ended
            return None

    def _run(self, stop: threading.Event) -> None:
        st = self.stats
        last_sent = self.clock()
        cpu = self._owner_cpu_s()
        stalled_since: float | None = None
        next_t = last_sent + self.period_s
        while not stop.wait(max(0.0, next_t - self.clock())):
            now = self.clock()
            next_t = max(next_t + self.period_s, now + 0.5 * self.period_s)
            cpu_now = self._owner_cpu_s()
            if cpu_now is not None and cpu is not None and cpu_now != cpu:
                self._last_mark = max(self._last_mark, now)
            cpu = cpu_now
            idle = now - self._last_mark
            if idle > self.stall_s:
                if stalled_since is None:
                    stalled_since = self._last_mark
                    st.stalls += 1
                st.longest_stall_s = max(st.longest_stall_s, now - stalled_since)
                continue
            stalled_since = None
            try:
                self._send()
            except Exception:  # noqa: BLE001 - any bus error: counted, tried again next period
                st.send_errors += 1
                continue
            gap = now - last_sent
            last_sent = now
            st.sent += 1
            st.max_gap_s = max(st.max_gap_s, gap)
            if len(st.gaps_s) < _MAX_GAPS:
                st.gaps_s.append(gap)
