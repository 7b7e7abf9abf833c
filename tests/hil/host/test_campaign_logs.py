"""A campaign's bus logs and measurements in the formats users' tools read: BLF, ASC and MF4 bus
logs that decode with the written ``can/<bench>.dbc`` (cantools), the bus DBC carried in the MF4
log (asammdf's bus-logging decode), MF4 measurements equal to the npz record. Threads backend on
python-can's virtual bus with the Python emulator; the same checks on vcan0 with ``mptsc bench
serve`` / ``mptsc bench tune`` (ray actors) in the vcan suite."""

from __future__ import annotations

import sqlite3
import time
import uuid
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from hil.host.campaign import run_campaign
from hil.host.journal import Journal
from hil.protocol.codec import ID_SPAN
from tests.hil.hil_helpers import write_campaign
from tests.hil.host.test_campaign import _emulators, _stop

asammdf = pytest.importorskip("asammdf")

FORMATS = {"log_format": ["blf", "asc", "mf4"], "measurement_format": ["npz", "mf4"]}
VIRTUAL_BENCHES = {"a": 0x100, "b": 0x120}


def _frames_mf4(path: Path) -> list[tuple[int, bytes]]:
    with asammdf.MDF(str(path)) as mdf:
        sig = mdf.get("CAN_DataFrame")
        ids = sig.samples["CAN_DataFrame.ID"].astype(np.int64) & 0x1FFFFFFF
        n = sig.samples["CAN_DataFrame.DataLength"].astype(int)
        data = sig.samples["CAN_DataFrame.DataBytes"]
        frames = [(int(i), bytes(d[:k])) for i, d, k in zip(ids, data, n, strict=True)]
        for other in ("CAN_ErrorFrame", "CAN_RemoteFrame"):
            assert mdf.get(other).samples.size == 0
    return frames


def check_logs(out: Path, benches: dict[str, int]) -> None:
    """One log per format; the three agree frame for frame; every frame in a bench's window
    decodes with that bench's DBC (no unknown id), none outside the windows."""
    can_dir = out / "can"
    logs = {fmt: sorted(can_dir.glob(f"*.{fmt}")) for fmt in ("blf", "asc", "mf4")}
    assert all(len(v) == 1 for v in logs.values()), logs
    frames = {
        "blf": [(m.arbitration_id, bytes(m.data)) for m in can.BLFReader(logs["blf"][0]) if not m.is_error_frame],
        "asc": [(m.arbitration_id, bytes(m.data)) for m in can.ASCReader(logs["asc"][0]) if not m.is_error_frame],
        "mf4": _frames_mf4(logs["mf4"][0]),
    }
    assert len(frames["blf"]) > 100
    assert len(frames["asc"]) == len(frames["blf"]) == len(frames["mf4"])
    assert frames["asc"] == frames["blf"] == frames["mf4"]  # same frames, same order
    for name, base in benches.items():
        db = cantools.database.load_file(can_dir / f"{name}.dbc", strict=True)
        mine = [(i, d) for i, d in frames["blf"] if base <= i < base + ID_SPAN]
        assert len(mine) > 10
        unknown = sorted({hex(i) for i, _ in mine if i not in {m.frame_id for m in db.messages}})
        assert not unknown, f"bench {name}: ids without a DBC frame: {unknown}"
        names = {db.get_message_by_frame_id(i).name for i, d in mine if db.decode_message(i, d) is not None}
        assert {"BENCH_HEARTBEAT", "IDENT", "START", "UPLOAD_DATA", "RESULT"} <= names
    outside = [i for i, _ in frames["blf"] if not any(b <= i < b + ID_SPAN for b in benches.values())]
    assert not outside


def check_mf4_dbc(out: Path, benches: dict[str, int]) -> None:
    """The MF4 bus log carries its bus's DBC; decoding with that attachment gives every heartbeat
    of the first bench."""
    (mf4,) = sorted((out / "can").glob("*.mf4"))
    joined = out / "can" / f"{mf4.name.rsplit('-', 1)[0]}.dbc"
    first = next(iter(benches))
    want = (joined if len(benches) > 1 else out / "can" / f"{first}.dbc").read_bytes()
    with asammdf.MDF(str(mf4)) as mdf:
        assert len(mdf.attachments) == 1
        data = bytes(mdf.extract_attachment(0)[0])
    assert data == want
    db_path = out / "attached.dbc"
    db_path.write_bytes(data)
    hb_id = benches[first] + 0x10
    n_hb = sum(1 for i, _ in _frames_mf4(mf4) if i == hb_id)
    suffix = "BENCH_HEARTBEAT.state"
    with asammdf.MDF(str(mf4)) as mdf:
        ext = mdf.extract_bus_logging({"CAN": [(str(db_path), 0)]})
        names = [n for n in ext.channels_db if n.endswith(suffix)]
        mine = [n for n in names if len(benches) == 1 or f"{first}_BENCH_HEARTBEAT" in n]
        assert mine, sorted(ext.channels_db)[:20]
        assert ext.get(mine[0]).samples.size == n_hb
        ext.close()


def check_measurements(out: Path) -> None:
    """Every measurement as npz and MF4, sample for sample equal, with units and ids."""
    from tuning.sim.measurement_mf4 import read_measurement

    j = Journal(out)
    ran = [a for a in j.attempts() if a.scenario_index >= 0 and a.npz is not None]
    j.close()
    assert ran
    for a in ran:
        assert a.npz.endswith(".npz")
        chans, units, meta = read_measurement(out / a.npz.replace(".npz", ".mf4"))
        with np.load(out / a.npz) as z:
            for c in ("x_ref", "x1", "u", "i_coil", "t"):
                assert chans[c].dtype == np.float64
                np.testing.assert_array_equal(chans[c], z[c])
        assert units == {"x_ref": "%", "x1": "%", "u": "%", "i_coil": "A"}
        assert meta["exp_id"] == a.exp_id and meta["candidate_id"] == a.candidate_id
        assert meta["scenario_index"] == str(a.scenario_index) and meta["bench"] == a.bench
    con = sqlite3.connect(out / "experiments.sqlite")
    assert con.execute("SELECT COUNT(*) FROM attempts WHERE npz LIKE '%.mf4'").fetchone()[0] == 0
    con.close()


@pytest.fixture(scope="module")
def virtual_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("logs")
    # a channel name ending in a number beyond 8 bits: python-can's BLF/MF4 writers store that
    # number and raised in the notifier thread (hil.host.can_log drops the channel for them)
    ch = f"logs-{uuid.uuid4().hex[:8]}-70000"
    camp = write_campaign(tmp, [{"name": n, "interface": "virtual", "channel": ch, "base_id": b}
                                for n, b in VIRTUAL_BENCHES.items()], pop=4, n_gen=1, hil=FORMATS)
    eps = _emulators(camp, ch, list(VIRTUAL_BENCHES.values()), lambda **kw: can.Bus(**kw))
    out = tmp / "run"
    try:
        run_campaign(camp, out)
    finally:
        _stop(eps)
    return out


def test_every_frame_decodes_with_its_bench_dbc(virtual_run: Path) -> None:
    check_logs(virtual_run, VIRTUAL_BENCHES)


def test_mf4_bus_log_carries_the_bus_dbc(virtual_run: Path) -> None:
    check_mf4_dbc(virtual_run, VIRTUAL_BENCHES)


def test_mf4_measurements_equal_the_npz(virtual_run: Path) -> None:
    check_measurements(virtual_run)


@pytest.mark.vcan
@pytest.mark.slow
@pytest.mark.ray
def test_vcan_campaign_logs_and_measurements(vcan_channel, tmp_path: Path) -> None:
    from tests.hil.host.test_campaign_vcan import RETRY, Emulators, _tune

    camp = write_campaign(tmp_path, [{"name": "b0", "interface": "socketcan", "channel": vcan_channel,
                                      "base_id": 0x120}],
                          backend="ray", pop=4, n_gen=1, retry=RETRY, name="logs", hil=FORMATS)
    emu = Emulators(camp, [vcan_channel])
    out = tmp_path / "run"
    try:
        res = _tune(camp, out)
        assert res.returncode == 0, res.stdout + res.stderr
    finally:
        emu.stop()
    check_logs(out, {"b0": 0x120})
    check_mf4_dbc(out, {"b0": 0x120})
    check_measurements(out)


@pytest.mark.parametrize("key, value", [("log_format", "csv"), ("log_format", ["blf", "blf"]),
                                        ("log_format", []), ("measurement_format", ["npz", "blf"])])
def test_format_config_errors(tmp_path: Path, key: str, value: object) -> None:
    from hil.config.campaign import load_campaign

    p = write_campaign(tmp_path, [{"name": "a", "interface": "virtual", "channel": "x"}], hil={key: value})
    with pytest.raises(ValueError, match=rf"hil\.{key}: expected one of .* or a list of distinct ones"):
        load_campaign(p)


def test_logger_drops_frames_the_kernel_filters_let_through(tmp_path: Path, monkeypatch) -> None:
    """python-can's SocketCAN bus binds before it sets its filters, so a foreign frame can reach
    the listener socket at the open; here the listener bus has no filter at all, and the logs
    still hold the bench windows' frames only (error frames included)."""
    import hil.host.can_log as can_log
    from hil.host.can_log import FrameLogger
    from hil.protocol.bus import EVERY_WINDOW, open_bus

    ch = f"leak-{uuid.uuid4().hex[:8]}"
    monkeypatch.setattr(can_log, "open_bus", lambda cfg, windows: open_bus(cfg, windows=EVERY_WINDOW))
    cfg = {"interface": "virtual", "channel": ch}
    tx = can.Bus(interface="virtual", channel=ch)
    logger = FrameLogger(tmp_path, [("a", 0x100, cfg), ("b", 0x140, cfg)], log_formats=("blf", "asc"))
    sent = [0x0FF, 0x100, 0x11F, 0x120, 0x13F, 0x140, 0x15F, 0x160, 0x7FF]
    with logger:
        for i in sent:
            tx.send(can.Message(arbitration_id=i, data=bytes([i & 0xFF]), is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x105, data=b"x", is_extended_id=True))
        tx.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, is_error_frame=True))
    tx.shutdown()  # the logger's stop wrote whatever its notifier had not
    want = [0x100, 0x11F, 0x140, 0x15F]
    for reader, suffix in ((can.BLFReader, "blf"), (can.ASCReader, "asc")):
        (path,) = sorted((tmp_path / "can").glob(f"*.{suffix}"))
        frames = list(reader(path))
        assert [m.arbitration_id for m in frames if not m.is_error_frame] == want
        assert sum(m.is_error_frame for m in frames) == 1


def test_logger_writes_the_frames_still_queued_at_stop(tmp_path: Path, monkeypatch) -> None:
    """A writer slower than the bus (MF4 on a loaded machine) leaves frames queued when the
    campaign ends; stopping the logger writes them all instead of dropping the backlog."""
    from hil.host.can_log import FrameLogger

    make_writer = can.Logger

    class SlowWriter(can.Listener):
        def __init__(self, path: Path, **kw: object) -> None:
            self.inner = make_writer(path, **kw)

        def on_message_received(self, msg: can.Message) -> None:
            time.sleep(0.002)
            self.inner.on_message_received(msg)

        def stop(self) -> None:
            self.inner.stop()

    monkeypatch.setattr(can, "Logger", SlowWriter)
    ch = f"backlog-{uuid.uuid4().hex[:8]}"
    cfg = {"interface": "virtual", "channel": ch}
    tx = can.Bus(interface="virtual", channel=ch)
    with FrameLogger(tmp_path, [("a", 0x100, cfg)], log_formats=("blf",)):
        for k in range(300):
            tx.send(can.Message(arbitration_id=0x100 + k % 32, data=k.to_bytes(2, "big"), is_extended_id=False))
    tx.shutdown()
    (path,) = sorted((tmp_path / "can").glob("*.blf"))
    assert [int.from_bytes(m.data, "big") for m in can.BLFReader(path)] == list(range(300))
