"""A campaign's buses (issue 14): each bench's bus from the command line, its [[hil.benches]]
keys, the environment or python-can's config file (named contexts); every bus filtered to its
bench's window, so a flood of other frames reaches neither the emulator nor the host while the
campaign completes. Threads backend on python-can's virtual bus (python-can applies the filters
in software there: what the handlers count is what passed); the same flood on vcan0, where the
kernel filters, in the vcan suite."""

from __future__ import annotations

import threading
import uuid
from pathlib import Path

import can
import pytest

from hil.bench.serve import open_endpoint
from hil.errors import BenchUnreachable
from hil.host.campaign import Campaign, make_evaluator
from hil.protocol.bus import open_bus
from mptsc.errors import ConfigError
from tests.hil.hil_helpers import write_campaign
from tuning.search.driver import run_tune


def _ch(tag: str) -> str:
    return f"{tag}-{uuid.uuid4().hex[:8]}"


def _bench(camp: Path, channel: str, base_id: int, interface: str = "virtual"):
    """``bench serve``'s library side: the emulator on *channel*, filtered to its window."""
    bus, ep = open_endpoint(camp, bus_overrides={"interface": interface, "channel": channel}, base_id=base_id)
    return bus, ep.start()


def _preflight(camp: Path, overrides: dict | None = None) -> list[dict]:
    ev = make_evaluator(camp, bus_overrides=overrides)
    try:
        return ev.preflight()
    finally:
        ev.close()


def test_benches_resolve_from_environment_contexts_and_flags(tmp_path: Path, can_config) -> None:
    a, b, c = _ch("ca"), _ch("cb"), _ch("cc")
    can_config.env(INTERFACE="virtual")
    can_config.file({"default": {"interface": "virtual", "channel": "nobody"},
                     "left": {"channel": a}, "right": {"channel": b}})
    benches = [{"name": "env", "channel": c},            # interface from CAN_INTERFACE
               {"name": "left", "context": "left"},     # channel from ~/.canrc [left]
               {"name": "right", "context": "right"}]   # channel from ~/.canrc [right]
    camp = write_campaign(tmp_path, benches, name="res")
    # all three at base id 0x100: only their own channels tell them apart
    served = [_bench(camp, ch, 0x100) for ch in (c, a, b)]
    try:
        assert len(_preflight(camp)) == 3
        # explicit flags win over every bench's keys: all three now look for a bench on one channel
        with pytest.raises(ConfigError, match="share interface 'virtual', channel '.*' and base_id 0x100"):
            _preflight(camp, {"channel": a})
        one = write_campaign(tmp_path, [{"name": "x", "interface": "virtual", "channel": "nobody"}], name="flag")
        assert len(_preflight(one, {"channel": b})) == 1
        with pytest.raises(BenchUnreachable):
            _preflight(one)
    finally:
        for bus, ep in served:
            ep.stop()
            bus.shutdown()


def test_bench_tune_cli_flags_open_the_expected_bus(tmp_path: Path, can_config, capsys) -> None:
    """``mptsc bench tune CAMPAIGN -c CH --context rig``: the flags win over the bench's table."""
    from mptsc.cli import main

    ch = _ch("cli")
    can_config.file({"rig": {"interface": "virtual"}})
    camp = write_campaign(tmp_path, [{"name": "a", "channel": "nobody", "context": "elsewhere", "base_id": 0x120}],
                          pop=4, n_gen=1, name="cli")
    bus, ep = _bench(camp, ch, 0x120)
    try:
        rc = main(["bench", "tune", str(camp), "--out", str(tmp_path / "run"), "--quiet", "-c", ch,
                   "--context", "rig"])
    finally:
        ep.stop()
        bus.shutdown()
    assert rc == 0, capsys.readouterr().err
    assert ep.counters.experiments > 0 and (tmp_path / "run" / "front.csv").exists()
    assert [p.name for p in (tmp_path / "run" / "can").glob("*.blf")] == [f"virtual-{ch}-1.blf"]


def test_unconfigured_bench_names_itself(tmp_path: Path, can_config) -> None:
    camp = write_campaign(tmp_path, [{"name": "lost", "channel": "x"}], name="lost")
    with pytest.raises(ConfigError, match=r"hil.benches.0 \(lost\): no CAN interface configured"):
        make_evaluator(camp)


def test_bus_kwargs_cannot_set_what_the_table_sets(tmp_path: Path) -> None:
    camp = write_campaign(tmp_path, [{"name": "a", "interface": "virtual", "channel": "x"}], name="kw")
    camp.write_text(camp.read_text() + "bus_kwargs = { can_filters = [] }\n")
    with pytest.raises(ConfigError, match=r"hil.benches.0: .*can_filters.*set by mptsc"):
        Campaign.load(camp)


class Flood:
    """Frames outside the bench window at ~2,000 frames/s (other windows' ids and extended ids
    inside the window's range) until stopped; an unfiltered listener counts what reached the bus."""

    def __init__(self, bus_config: dict, base_id: int) -> None:
        self.tx = can.Bus(**bus_config)
        self.listener = can.Bus(**bus_config)
        self.ids = [i for i in range(0, 0x800, 7) if not base_id <= i < base_id + 0x20]
        self.ext = list(range(base_id, base_id + 0x20))
        self.sent = 0
        self.heard = 0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._send), threading.Thread(target=self._listen)]

    def _send(self) -> None:
        k = 0
        while not self._stop.wait(0.01):
            for _ in range(20):
                ext = k % 5 == 0
                i = self.ext[k % len(self.ext)] if ext else self.ids[k % len(self.ids)]
                self.tx.send(can.Message(arbitration_id=i, is_extended_id=ext, data=bytes([k & 0xFF] * 8)))
                self.sent += 1
                k += 1

    def _listen(self) -> None:
        while not self._stop.is_set():
            m = self.listener.recv(timeout=0.05)
            if m is not None and (m.is_extended_id or not 0x120 <= m.arbitration_id < 0x140):
                self.heard += 1

    def __enter__(self) -> Flood:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        self.tx.shutdown()
        self.listener.shutdown()


def flood_campaign(camp: Path, out: Path, bench_bus: dict, overrides: dict | None = None) -> tuple:
    """Run *camp* (one bench at 0x120) under a flood; (summary, emulator counters, host counters,
    flood)."""
    bus, ep = _bench(camp, bench_bus["channel"], 0x120, bench_bus["interface"])
    try:
        with Flood(bench_bus, 0x120) as flood:
            ev = make_evaluator(camp, out, bus_overrides=overrides)
            try:
                ev.preflight()
                summary = run_tune(Campaign.load(camp).tuning, out, evaluator=ev)
                host = ev.pool.runners[0].client.counters
            finally:
                ev.close()
    finally:
        ep.stop()
        bus.shutdown()
    return summary, ep.counters, host, flood


def test_flood_outside_the_window_reaches_no_handler(tmp_path: Path, can_config) -> None:
    ch = _ch("flood")
    can_config.file({"default": {"interface": "virtual"}, "rig": {"channel": ch}})
    camp = write_campaign(tmp_path, [{"name": "a", "context": "rig", "base_id": 0x120}], pop=4, n_gen=1,
                          name="flood")
    out = tmp_path / "run"
    summary, emu, host, flood = flood_campaign(camp, out, {"interface": "virtual", "channel": ch})
    assert summary.n_evals == 4
    assert flood.sent > 1000 and flood.heard > 1000, (flood.sent, flood.heard)  # the flood was on the bus
    assert emu.experiments > 0 and emu.frames > 0 and host.frames > 0
    assert (emu.foreign, emu.malformed, host.foreign, host.malformed) == (0, 0, 0, 0)
    # the campaign's bus log holds the bench's window only
    blf = sorted((out / "can").glob("*.blf"))
    assert len(blf) == 1
    ids = {(m.arbitration_id, m.is_extended_id) for m in can.BLFReader(blf[0])}
    assert ids and all(not ext and 0x120 <= i < 0x140 for i, ext in ids)


def test_without_filters_the_flood_would_reach_the_handlers(can_config) -> None:
    """The check above can fail: the same flood on an unfiltered bus is counted as foreign."""
    from hil.host.client import BenchClient

    ch = _ch("nofilter")
    host_bus = can.Bus(interface="virtual", channel=ch)
    filtered = open_bus({"interface": "virtual", "channel": ch}, windows=[0x120])
    try:
        plain, ours = BenchClient(host_bus, base_id=0x120, config_hash=0), BenchClient(filtered, base_id=0x120,
                                                                                       config_hash=0)
        with Flood({"interface": "virtual", "channel": ch}, 0x120):
            for _ in range(10):
                plain.pump(0.03)
                ours.pump(0.03)
        assert plain.counters.foreign > 100 and ours.counters.foreign == 0
    finally:
        host_bus.shutdown()
        filtered.shutdown()


@pytest.mark.vcan
@pytest.mark.slow
def test_flood_on_vcan_is_filtered_by_the_kernel(vcan_channel, tmp_path: Path, can_config) -> None:
    """The flood test on SocketCAN: the kernel's filter, not python-can's, keeps the frames out."""
    can_config.env(INTERFACE="socketcan")
    camp = write_campaign(tmp_path, [{"name": "a", "channel": vcan_channel, "base_id": 0x120}], pop=4, n_gen=1,
                          retry={"reply_timeout_s": 0.75, "result_margin_s": 15.0, "lease_s": 3.0}, name="vflood")
    summary, emu, host, flood = flood_campaign(camp, tmp_path / "run",
                                               {"interface": "socketcan", "channel": vcan_channel})
    assert summary.n_evals == 4 and flood.heard > 1000
    assert (emu.foreign, host.foreign) == (0, 0) and emu.experiments > 0
