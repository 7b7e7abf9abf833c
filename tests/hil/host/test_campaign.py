"""Campaigns: tuning's driver with the candidates on several benches (threads backend on the
virtual bus here; ray actors over vcan0 + vcan1 in tests/hil/host/test_campaign_vcan.py)."""

from __future__ import annotations

import sqlite3
import uuid
from pathlib import Path

import can
import pytest

from hil.bench.emulator import make_engine
from hil.bench.endpoint import BenchEndpoint
from hil.config.campaign import load_campaign
from hil.config.emulator import load_emulator_config
from hil.config.ident import ident_config_hash
from hil.errors import BenchUnreachable, HashMismatch
from hil.host.campaign import Campaign, run_campaign
from hil.host.journal import Journal
from tests.hil.hil_helpers import write_campaign
from tuning.errors import RunDirError


def _emulators(camp_path: Path, channel: str, bases: list[int], bus_factory, settings=None):
    tcfg, hil = load_campaign(camp_path)
    eps = []
    for base in bases:
        st = settings or hil.bench_settings
        bus = bus_factory(interface="virtual", channel=channel)
        ep = BenchEndpoint(bus, make_engine(tcfg, st), config_hash=ident_config_hash(tcfg, st), base_id=base)
        eps.append((ep.start(), bus))
    return eps


def _stop(eps) -> None:
    for ep, bus in eps:
        ep.stop()
        bus.shutdown()


def test_campaign_config_errors(tmp_path: Path) -> None:
    p = write_campaign(tmp_path, [{"name": "a", "interface": "virtual", "channel": "x", "base_id": 0x101}])
    with pytest.raises(ValueError, match=r"hil.benches.0: .*multiple of 0x20"):
        load_campaign(p)
    p = write_campaign(tmp_path, [{"name": "a", "interface": "virtual", "channel": "x"},
                                  {"name": "a", "interface": "virtual", "channel": "y"}])
    with pytest.raises(ValueError, match="names must be unique"):
        load_campaign(p)
    text = p.read_text().replace("[robustness]\nenabled = false", "[robustness]\nenabled = true")
    p.write_text(text.replace('name = "a"\ninterface = "virtual"\nchannel = "y"',
                              'name = "b"\ninterface = "virtual"\nchannel = "y"'))
    with pytest.raises(ValueError, match="robustness.enabled"):
        load_campaign(p)


def test_shipped_campaign_configs_load() -> None:
    root = Path(__file__).resolve().parents[3] / "configs"
    vc = Campaign.load(root / "hil_vcan.toml")
    assert [(b.channel, b.base_id) for b in vc.hil.benches] == [("vcan0", 0x100), ("vcan1", 0x100)]
    pc = Campaign.load(root / "hil_pcan_example.toml")
    assert {b.interface for b in pc.hil.benches} == {"pcan", "kvaser"}
    # the emulator serves a campaign file with the same hash the host computes
    ecfg, tcfg = load_emulator_config(root / "hil_vcan.toml")
    assert ident_config_hash(tcfg, ecfg.settings) == ident_config_hash(vc.tuning, vc.hil.bench_settings)


def test_two_bench_campaign_virtual(tmp_path: Path, bus_factory) -> None:
    ch = f"camp-{uuid.uuid4().hex[:8]}"
    camp = write_campaign(tmp_path, [
        {"name": "a", "interface": "virtual", "channel": ch, "base_id": 0x100},
        {"name": "b", "interface": "virtual", "channel": ch, "base_id": 0x120},
    ], pop=6, n_gen=2)
    eps = _emulators(camp, ch, [0x100, 0x120], bus_factory)
    out = tmp_path / "run"
    try:
        summary = run_campaign(camp, out)
    finally:
        _stop(eps)
    assert summary.n_evals == 12
    con = sqlite3.connect(out / "evaluations.sqlite")
    rows = con.execute("SELECT id, status, worker FROM evaluations").fetchall()
    con.close()
    assert len(rows) == 12
    workers = {w for _, s, w in rows if s != "SCREENED_OUT"}
    assert workers <= {"a", "b"} and len(workers) == 2  # both benches worked
    j = Journal(out)
    att = j.attempts()
    ran = [a for a in att if a.scenario_index >= 0]
    assert all(a.status in ("COMPLETE", "CANDIDATE_FAULT") for a in ran)  # nothing needed a retry
    # every physical experiment exactly once, each with its measurement
    keys = [(a.candidate_id, a.scenario_index) for a in ran]
    assert len(keys) == len(set(keys))
    assert all((out / a.npz).is_file() for a in ran)
    screened = {a.candidate_id for a in att if a.status == "SCREENED_OUT"}
    assert {r[0] for r in rows if r[1] == "SCREENED_OUT"} == screened
    j.close()
    assert sum(ep.counters.experiments for ep, _ in eps) == len(ran)
    # every frame of the campaign in the BLF file(s)
    blfs = sorted((out / "can").glob("*.blf"))
    assert blfs
    frames = [m for p in blfs for m in can.BLFReader(p)]
    ids = {m.arbitration_id for m in frames}
    assert {0x100 + 0x18, 0x120 + 0x18, 0x100 + 0x03, 0x120 + 0x10} <= ids
    n_data = sum(1 for m in frames if m.arbitration_id in (0x118, 0x138))
    assert n_data >= len(ran) * 200 * 8 // 6


def test_campaign_unreachable_and_mismatch_stop_before_tuning(tmp_path: Path, bus_factory) -> None:
    ch = f"camp-{uuid.uuid4().hex[:8]}"
    camp = write_campaign(tmp_path, [{"name": "a", "interface": "virtual", "channel": ch, "base_id": 0x100}])
    with pytest.raises(BenchUnreachable, match="not reachable within 5 s"):
        run_campaign(camp, tmp_path / "r1")
    assert not (tmp_path / "r1").exists()  # nothing written before the pre-flight passed
    from hil.config.ident import BenchSettings

    eps = _emulators(camp, ch, [0x100], bus_factory, settings=BenchSettings(sensor_noise=False, current_limit_A=1.9))
    try:
        with pytest.raises(HashMismatch, match="config hash"):
            run_campaign(camp, tmp_path / "r2")
    finally:
        _stop(eps)
    assert eps[0][0].counters.experiments == 0 and not (tmp_path / "r2").exists()


def test_campaign_resumes_by_replay_and_never_loads_a_pickle(tmp_path: Path, bus_factory) -> None:
    """A campaign killed in generation 1 resumes like ``mptsc tune``: generation 0 is replayed
    from the archive, the missing candidates of generation 1 are answered from the journal
    (experiments done before the kill are not run again), a pickle in the run directory is refused."""
    ch = f"camp-{uuid.uuid4().hex[:8]}"
    camp = write_campaign(tmp_path, [{"name": "a", "interface": "virtual", "channel": ch, "base_id": 0x100}],
                          pop=4, n_gen=2)
    eps = _emulators(camp, ch, [0x100], bus_factory)
    out = tmp_path / "run"
    cols = "id, x, f_rise_time_s, f_settling_time_s, f_overshoot_pct, status"
    try:
        run_campaign(camp, out)
        con = sqlite3.connect(out / "evaluations.sqlite")
        ref = con.execute(f"SELECT {cols} FROM evaluations ORDER BY id").fetchall()
        with con:  # as a kill after the first candidate of generation 1 leaves the archive
            con.execute("DELETE FROM evaluations WHERE gen = 1 AND idx >= 1")
            con.execute("DELETE FROM generations WHERE gen = 1")
        con.close()
        n_experiments = eps[0][0].counters.experiments
        marker = tmp_path / "PWNED"
        (out / "checkpoint.pkl").write_bytes(
            b"cbuiltins\nopen\n(S" + repr(str(marker)).encode() + b"\nS'w'\ntR.")  # open(marker, 'w')
        with pytest.raises(RunDirError, match="checkpoint.pkl: a pickle checkpoint"):
            run_campaign(camp, out, resume=True)
        (out / "checkpoint.pkl").unlink()
        summary = run_campaign(camp, out, resume=True)
    finally:
        _stop(eps)
    assert not marker.exists()
    con = sqlite3.connect(out / "evaluations.sqlite")
    rows = con.execute(f"SELECT {cols} FROM evaluations ORDER BY id").fetchall()
    con.close()
    assert rows == ref
    assert eps[0][0].counters.experiments == n_experiments  # every missing candidate from the journal
    assert summary.extra["replay"]["generations"] == 1 and summary.extra["replay"]["evaluations"] == 5


def test_journal_errors_name_the_file(tmp_path: Path) -> None:
    (tmp_path / "experiments.sqlite").write_bytes(b"\x80\x04garbage" * 64)
    with pytest.raises(RunDirError, match=rf"^{tmp_path}/experiments.sqlite: file is not a database$"):
        Journal(tmp_path)
    j = Journal(tmp_path / "ok")
    exp = j.begin("g0-i0", 0, "a", (1.0,))
    j.finish(exp, "COMPLETE", channels={k: [0.0, 1.0] for k in ("x_ref", "x1", "u", "i_coil")})
    (att,) = j.attempts()
    (tmp_path / "ok" / att.npz).write_bytes(b"\x80\x04not an npz")  # a pickle header: never unpickled
    with pytest.raises(RunDirError, match=rf"{tmp_path}/ok/experiments/g0-i0_s0_a1.npz: not a measurement"):
        j.load(att)
    j.close()
