"""The XCP backend (hil.host.xcp_backend, pyxcp as the master) against the C bench's XCP slave
on UDP over loopback (``mptsc-bench-c --xcp-udp``, no CAN): one experiment gives the record the
PROTOCOL.md experiment path gives on the same build for the same parameters (ctypes, no bus,
noise off, STEP=double); the runner's seam and journal; refusals (EPK, CRC, writes outside the
calibration, ranges), exclusivity, an unknown command, the lease watchdog."""

from __future__ import annotations

import socket
import struct
import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip("pyxcp")

from hil.bench.a2l_export import write_a2l
from hil.config.emulator import load_emulator_config
from hil.config.ident import ident_config_hash
from hil.errors import BenchBusy, BenchRefused, HashMismatch
from hil.host.runner import BenchRunner, RetryPolicy, ScenarioJob
from hil.host.xcp_backend import XcpBench, XcpError, XcpTarget
from hil.protocol.codec import BenchState, Codec, ErrorCode, Offset, Outcome
from hil.protocol.params import BenchParams
from hil.protocol.upload import UploadReceiver
from hil.protocol.xcp_map import SEG_CAL, SEG_STATUS
from tests.hil import protocol_vectors as pv
from tests.hil.firmware_lib import DEFAULT_CONFIG, FIRMWARE, CBench, load, make

BUILD = "pytest-xcp"
PARAMS = BenchParams(*pv.GOOD)
LEASE_MS = 500


@pytest.fixture(scope="module")
def config() -> Path:
    """The default bench with the sensor noise off (so both paths record the same)."""
    cfg = FIRMWARE / "build" / "pytest-xcp.toml"
    cfg.parent.mkdir(parents=True, exist_ok=True)
    text = f'extends = "{DEFAULT_CONFIG}"\n\n[bench.settings]\nsensor_noise = false\n'
    if not cfg.is_file() or cfg.read_text() != text:
        cfg.write_text(text, encoding="utf-8")
    return cfg


@pytest.fixture(scope="module")
def chash(config) -> int:
    ecfg, tcfg = load_emulator_config(config)
    return ident_config_hash(tcfg, ecfg.settings)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def bench(config, tmp_path_factory):
    """(port, A2L path) of a running ``mptsc-bench-c --xcp-udp`` of this build."""
    out = make(BUILD, "all", "shared", step="double", config=config)
    port = _free_port()
    proc = subprocess.Popen([str(out / "mptsc-bench-c"), "--xcp-udp", f"127.0.0.1:{port}", "--xcp-lease-ms",
                             str(LEASE_MS)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = [proc.stdout.readline() for _ in range(2)]
    assert any("bench serving" in ln for ln in lines), "".join(lines)
    a2l = write_a2l(config, tmp_path_factory.mktemp("a2l"), udp_port=port)
    yield port, a2l
    proc.terminate()
    proc.communicate(timeout=10)


def _xcp(bench, chash: int, **kw) -> XcpBench:
    port, a2l = bench
    return XcpBench("xcp-c", a2l, XcpTarget("udp", port=port), config_hash=chash, lease_s=LEASE_MS / 1000, **kw)


def _protocol_record(config: Path, params: BenchParams, build: str = BUILD) -> bytes:
    """The same experiment through PROTOCOL.md on the same build, in process (ctypes, no bus)."""
    c = CBench(load(build, "double", config))
    p = params.as_float32()
    assert c.handle(pv.take(pv.S1, 1, 5000))
    for msg in pv.good_params(pv.S1, p.values()):
        c.handle(msg)
    c.handle(pv.start(pv.S1, 2, p.digest()))
    c.run()
    rx = UploadReceiver(Codec(pv.BASE), pv.S1)
    out, t = rx.start(0.0), 0.0
    for _ in range(2000):
        sent = [r for m in out for r in c.handle(m)] + c.poll()
        out = []
        for m in sent:
            fr = Codec(pv.BASE).decode(m)
            if fr.offset in (Offset.UPLOAD_INFO, Offset.UPLOAD_DATA, Offset.UPLOAD_BLOCK_CRC):
                out += rx.feed(fr, t)
        t += 0.05
        c.now_us += 50_000
        out += rx.poll(t)
        if rx.done or rx.failed:
            break
    assert rx.done
    return rx.record()


def test_experiment_over_xcp_records_what_protocol_md_records(bench, chash, config) -> None:
    x = _xcp(bench, chash)
    try:
        info = x.preflight()
        assert info["epk"] == f"MPTSC-{chash:08X}" and info["state"] == "IDLE"
        m = x.run_experiment(PARAMS, 2000, result_timeout_s=10.0)
    finally:
        x.close()
    assert m.outcome is Outcome.COMPLETE and m.n_samples == 2000
    assert m.record == _protocol_record(config, PARAMS)


def test_runner_over_xcp_journals_the_experiment(bench, chash, tmp_path) -> None:
    runner = BenchRunner("xcp-c", base_id=0x100, config_hash=chash, run_dir=tmp_path,
                         policy=RetryPolicy(lease_s=LEASE_MS / 1000), backend=_xcp(bench, chash))
    try:
        assert runner.preflight()["protocol"] == "xcp"
        params = dict(zip(("q11", "q22", "zeta", "lambda", "t_p"), pv.GOOD[:5], strict=True))
        runs = runner.run_candidate("c0", params, [ScenarioJob(0, 0, 2000, 0.2)])
    finally:
        runner.close()
    assert runs[0].status == "COMPLETE" and runs[0].channels is not None and len(runs[0].channels["x1"]) == 2000
    assert (tmp_path / "experiments.sqlite").is_file()


def test_wrong_epk_is_refused_before_any_experiment(bench, chash, tmp_path) -> None:
    with pytest.raises(HashMismatch, match="another configuration"):
        _xcp(bench, chash ^ 1).connect()
    port, a2l = bench
    other = tmp_path / "other.a2l"
    other.write_text(a2l.read_text().replace(f"MPTSC-{chash:08X}", "MPTSC-00000000"))
    with pytest.raises(HashMismatch, match="other.a2l"):
        XcpBench("xcp-c", other, XcpTarget("udp", port=port), config_hash=chash).connect()


def test_crc_mismatch_refuses_start(bench, chash) -> None:
    x = _xcp(bench, chash)
    try:
        x.connect()
        written = x.write_params(PARAMS)
        with pytest.raises(BenchRefused, match="CRC differs") as err:
            x.start(bytes([written[0] ^ 1]) + written[1:])  # what a foreign write would leave
        assert err.value.code == ErrorCode.DIGEST_MISMATCH
        assert x.status()["last_error"] == ErrorCode.DIGEST_MISMATCH
    finally:
        x.close()


def test_writes_outside_the_calibration_and_out_of_range_are_refused(bench, chash) -> None:
    x = _xcp(bench, chash)
    try:
        x.connect()
        m = x.master
        for ext, code in ((SEG_STATUS, "ERR_ACCESS_DENIED"), (7, "ERR_OUT_OF_RANGE")):
            with pytest.raises(XcpError, match=code):
                x.command("DOWNLOAD", lambda ext=ext: (m.setMta(0, ext), m.download(b"\0\0\0\0")))
        with pytest.raises(XcpError, match="ERR_OUT_OF_RANGE"):  # lambda = 0 (the bench takes 1e-6 .. 1000)
            x.command("DOWNLOAD", lambda: (m.setMta(12, SEG_CAL), m.download(struct.pack("<f", 0.0))))
        with pytest.raises(XcpError, match="ERR_OUT_OF_RANGE"):  # past the calibration's 40 bytes
            x.command("DOWNLOAD", lambda: (m.setMta(38, SEG_CAL), m.download(b"\0\0\0\0")))
        with pytest.raises(XcpError, match="ERR_CMD_UNKNOWN"):
            x.command("GET_VERSION", m.getVersion)
    finally:
        x.close()


def test_connect_is_exclusive_and_the_lease_frees_the_bench(bench, chash) -> None:
    first = _xcp(bench, chash)
    first.connect()
    try:
        with pytest.raises(BenchBusy, match="held by another host"):
            _xcp(bench, chash).connect()
        first.keepalive.release()  # the first host goes silent: its lease runs out on the bench
        time.sleep(3 * LEASE_MS / 1000)
        second = _xcp(bench, chash)
        second.connect()
        assert second.status()["last_error"] == ErrorCode.LEASE_EXPIRED
        second.close()
    finally:
        first.close()


def test_experiment_over_xcp_on_can_records_what_protocol_md_records(tmp_path) -> None:
    """pyxcp's CAN transport on a python-can virtual bus (opened by open_bus) against the C
    slave answering in this process (ctypes bridge, the generated ids): the same record as the
    PROTOCOL.md path of the same build."""
    import can

    from tests.hil.xcp_lib import MASTER, SLAVE, CanBridge, XcpOnCan, load_xcp

    ecfg, tcfg = load_emulator_config(DEFAULT_CONFIG)
    a2l = write_a2l(DEFAULT_CONFIG, tmp_path)
    lib = load_xcp()
    bus_cfg = {"interface": "virtual", "channel": "pytest-xcp-can"}
    bench_bus = can.Bus(**bus_cfg)
    x = XcpBench("xcp-can", a2l, XcpTarget("can", bus_config=bus_cfg, master_id=MASTER, slave_id=SLAVE),
                 config_hash=ident_config_hash(tcfg, ecfg.settings), lease_s=1.0)
    try:
        with CanBridge(XcpOnCan(lib, lease_us=1_000_000), bench_bus):
            m = x.run_experiment(PARAMS, 2000, result_timeout_s=20.0)
            x.close()
    finally:
        x.close()
        bench_bus.shutdown()
    assert m.outcome is Outcome.COMPLETE
    assert m.record == _protocol_record(DEFAULT_CONFIG, PARAMS, build="pytest-double")


def test_conformance_over_udp_passes_and_an_epk_mismatch_fails(bench, tmp_path, capsys) -> None:
    """``mptsc bench conformance --protocol xcp`` against the C slave: every rule passes, one line
    each, the bench left IDLE and free; an A2L of another build fails the check at CONNECT."""
    from mptsc.cli import main

    port, a2l = bench
    assert main(["bench", "conformance", "--protocol", "xcp", "--a2l", str(a2l), "--port", str(port),
                 "--lease", str(LEASE_MS / 1000)]) == 0
    out = capsys.readouterr().out
    rules = ("connect", "epk", "read-back", "range", "write-protect", "checksum", "start-crc", "experiment",
             "unknown-command", "exclusive", "lease")
    assert [r for r in rules if f"PASS  {r}:" not in out] == [], out
    assert f"{len(rules)} of {len(rules)} rules passed" in out
    free = XcpBench("after", a2l, XcpTarget("udp", port=port), config_hash=None, lease_s=LEASE_MS / 1000)
    free.connect()  # the check released the bench
    try:
        assert free.status()["state"] == BenchState.IDLE
    finally:
        free.close()
    text = Path(a2l).read_text(encoding="utf-8")
    epk = text.split("EPK ", 1)[1].split()[0].strip('"')
    other = tmp_path / "other.a2l"
    other.write_text(text.replace(epk, epk[:-1] + ("0" if epk[-1] != "0" else "1")), encoding="utf-8")
    assert main(["bench", "conformance", "--protocol", "xcp", "--a2l", str(other), "--port", str(port)]) == 1
    out = capsys.readouterr().out
    assert "EPK" in out and "0 of 1 rules passed" in out
