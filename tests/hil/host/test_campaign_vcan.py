"""HIL campaigns on real SocketCAN (vcan0 + vcan1, inside UML in CI): emulators as
``mptsc bench serve`` subprocesses, the tuner as ``mptsc bench tune`` (ray actor per bench).

* a small full HIL tuning run over vcan0,
* a campaign over two benches on vcan0 and vcan1 with foreign garbage on the bus,
* the tuner SIGKILLed mid-campaign and resumed: no experiment lost or silently duplicated.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from hil.host.journal import Journal
from tests.hil.hil_helpers import REPO, write_campaign

pytestmark = [pytest.mark.vcan, pytest.mark.slow, pytest.mark.ray]

IN_UML = os.environ.get("MPTSC_IN_UML") == "1"
SLACK = 3.0 if IN_UML else 1.0
ENV = dict(os.environ, PYTHONPATH=str(REPO), RAY_USAGE_STATS_ENABLED="0")
RETRY = {"reply_timeout_s": 0.25 * SLACK, "result_margin_s": 5.0 * SLACK, "lease_s": 1.0 * SLACK}


def _spawn(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mptsc", *args], cwd=REPO, env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True, **kw)


def _session_pids(sid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid:  # field 6 of /proc/PID/stat: session id
                out.append(int(d.name))
    return out


def _kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL the process and everything it started in its session (ray's processes), by pid."""
    for pid in _session_pids(proc.pid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait(timeout=30)


class Emulators:
    """``mptsc bench serve`` subprocesses, one per channel."""

    def __init__(self, camp: Path, channels: list[str]) -> None:
        self.procs = [_spawn(["bench", "serve", "-i", "socketcan", "-c", ch, "--config", str(camp)])
                      for ch in channels]
        self.lines: list[list[str]] = [[] for _ in channels]
        for i, p in enumerate(self.procs):
            t_end = time.monotonic() + 60 * SLACK
            while time.monotonic() < t_end:
                line = p.stdout.readline()
                self.lines[i].append(line)
                if "bench serving on" in line:
                    break
                if not line and p.poll() is not None:
                    raise AssertionError(f"emulator exited: {''.join(self.lines[i])}")
            else:
                raise AssertionError("emulator did not start")

    def stop(self) -> list[int]:
        """Terminate; returns the experiments each emulator ran (from its summary line)."""
        counts = []
        for p, lines in zip(self.procs, self.lines, strict=True):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            rest = p.communicate(timeout=60)[0]
            lines.append(rest)
            summary = [ln for ln in rest.splitlines() if ln.startswith("bench stopped:")]
            counts.append(int(summary[-1].split()[2]) if summary else -1)
        return counts

    def kill(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                _kill_session(p)


def _tune(camp: Path, out: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mptsc", "bench", "tune", str(camp), "--out", str(out), "--quiet",
                           *extra], cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout * SLACK)


def _evaluations(out: Path) -> list[tuple[str, str, str]]:
    con = sqlite3.connect(out / "evaluations.sqlite")
    try:
        return con.execute("SELECT id, status, worker FROM evaluations ORDER BY gen, idx").fetchall()
    finally:
        con.close()


def _check_journal(out: Path) -> tuple[int, int]:
    """Each (candidate, scenario) has exactly one final attempt; others are recorded failures.
    Returns (physical attempts, final ones)."""
    j = Journal(out)
    try:
        att = [a for a in j.attempts() if a.scenario_index >= 0]
        final: dict[tuple[str, int], int] = {}
        for a in att:
            assert a.status in ("COMPLETE", "RETRIED", "CANDIDATE_FAULT", "INTERRUPTED", "TIMEOUT"), a
            if a.status in ("COMPLETE", "RETRIED", "CANDIDATE_FAULT"):
                final[a.candidate_id, a.scenario_index] = final.get((a.candidate_id, a.scenario_index), 0) + 1
                assert (out / a.npz).is_file()
        assert all(v == 1 for v in final.values()), final
        return len(att), len(final)
    finally:
        j.close()


def test_small_hil_tuning_run_vcan0(vcan_channel, tmp_path: Path) -> None:
    camp = write_campaign(tmp_path, [{"name": "b0", "interface": "socketcan", "channel": vcan_channel}],
                          backend="ray", pop=4, n_gen=2, retry=RETRY, name="one")
    emu = Emulators(camp, [vcan_channel])
    out = tmp_path / "run"
    try:
        t0 = time.monotonic()
        res = _tune(camp, out)
        print(f"\nsmall HIL tuning run over vcan0: {time.monotonic() - t0:.1f} s\n{res.stdout[-1500:]}")
        assert res.returncode == 0, res.stdout + res.stderr
    finally:
        counts = emu.stop()
    rows = _evaluations(out)
    assert len(rows) == 8
    physical, final = _check_journal(out)
    assert counts[0] == physical  # the bench ran exactly the journaled experiments
    assert sorted((out / "can").glob("*.blf"))
    assert (out / "front.csv").is_file() and (out / "summary.json").is_file()


def test_two_bench_campaign_with_garbage(tmp_path: Path, bus_factory) -> None:
    camp = write_campaign(tmp_path, [
        {"name": "b0", "interface": "socketcan", "channel": "vcan0", "base_id": 0x100},
        {"name": "b1", "interface": "socketcan", "channel": "vcan1", "base_id": 0x100},
    ], backend="ray", pop=6, n_gen=2, retry=RETRY, name="two")
    emu = Emulators(camp, ["vcan0", "vcan1"])
    noise = bus_factory(interface="socketcan", channel="vcan0")
    stop = threading.Event()

    def spam() -> None:
        k = 0
        while not stop.is_set():
            for m in (can.Message(arbitration_id=0x7FF, data=b"\xff" * 8, is_extended_id=False),
                      can.Message(arbitration_id=0x100 + 0x1E, data=bytes(8), is_extended_id=False),
                      can.Message(arbitration_id=0x100 + 0x08, data=b"\x01", is_extended_id=False),
                      can.Message(arbitration_id=0x1ABCDEF0, data=bytes([k & 0xFF] * 8), is_extended_id=True)):
                try:
                    noise.send(m)
                except can.CanError:
                    pass
            k += 1
            time.sleep(0.01)

    t = threading.Thread(target=spam, daemon=True)
    t.start()
    out = tmp_path / "run"
    try:
        res = _tune(camp, out)
        assert res.returncode == 0, res.stdout + res.stderr
    finally:
        stop.set()
        t.join()
        noise.shutdown()
        counts = emu.stop()
    rows = _evaluations(out)
    assert len(rows) == 12
    assert {w for _, s, w in rows if s not in ("SCREENED_OUT",)} == {"b0", "b1"}
    physical, _ = _check_journal(out)
    assert sum(counts) == physical
    blf = sorted((out / "can").glob("*.blf"))
    assert {p.name.split("-")[1] for p in blf} == {"vcan0", "vcan1"}
    ids = {m.arbitration_id for p in blf for m in can.BLFReader(p)}
    # the logger listens through the benches' window filters (issue 14): garbage inside a window
    # and the upload data are logged, a frame outside every window (0x7FF) is not
    assert 0x100 + 0x1E in ids and 0x118 in ids and 0x7FF not in ids


def test_tuner_killed_and_resumed(tmp_path: Path) -> None:
    camp = write_campaign(tmp_path, [
        {"name": "b0", "interface": "socketcan", "channel": "vcan0", "base_id": 0x100},
        {"name": "b1", "interface": "socketcan", "channel": "vcan1", "base_id": 0x100},
    ], backend="ray", pop=6, n_gen=3, retry=RETRY, name="kill")
    emu = Emulators(camp, ["vcan0", "vcan1"])
    out = tmp_path / "run"
    try:
        proc = _spawn(["bench", "tune", str(camp), "--out", str(out), "--quiet"])
        # kill once several experiments of generation 1 are in the journal (mid-campaign)
        t_end = time.monotonic() + 300 * SLACK
        killed_after = None
        while time.monotonic() < t_end and proc.poll() is None:
            time.sleep(0.05)
            db = out / "experiments.sqlite"
            if not db.exists():
                continue
            try:
                con = sqlite3.connect(db, timeout=5)
                n = con.execute("SELECT COUNT(*) FROM attempts WHERE candidate_id LIKE 'g1-%' "
                                "AND scenario_index >= 0").fetchone()[0]
                con.close()
            except sqlite3.Error:
                continue
            if n >= 3:
                _kill_session(proc)
                killed_after = n
                break
        assert killed_after is not None, f"tuner finished or never got there: {proc.poll()}"
        before = _evaluations(out)
        assert 6 <= len(before) < 18
        # resume at once: the pre-flight waits until the dead tuner's leases ran out
        res = _tune(camp, out, "--resume")
        assert res.returncode == 0, res.stdout + res.stderr
    finally:
        counts = emu.stop()
    rows = _evaluations(out)
    assert len(rows) == 18 and len({r[0] for r in rows}) == 18
    assert [r for r in before if r not in rows] == []  # nothing stored before the kill changed
    physical, final = _check_journal(out)
    assert sum(counts) <= physical  # every experiment a bench ran is in the journal
    j = Journal(out)
    att = [a for a in j.attempts() if a.scenario_index >= 0]
    reruns = [a for a in att if a.attempt > 1]
    for a in reruns:  # a repeated experiment is visible: its earlier attempt is a recorded failure
        prev = [b for b in att if (b.candidate_id, b.scenario_index) == (a.candidate_id, a.scenario_index)
                and b.attempt < a.attempt]
        assert prev and all(b.status in ("INTERRUPTED", "TIMEOUT") for b in prev)
    j.close()
    print(f"\nkilled after {killed_after} gen-1 experiments; {len(before)} evaluations stored before; "
          f"physical attempts {physical}, final {final}, re-runs {len(reruns)}, bench counts {counts}")
