"""The C bench's protocol state machine against the Python BenchEndpoint, frame by frame.

Both benches get the same frames at the same (simulated) times and must send the same bytes:
the scripted conversation of tests/hil/protocol_vectors.py (every frame and error code of
PROTOCOL.md) and 20,000 seeded random frames. Experiments are not advanced here (no samples
run), so both record nothing and the replies do not depend on the plant. Further tests run the
C bench's experiments on its sim plant: RESULT/UPLOAD_INFO, the selective-repeat upload
through hil.protocol.upload.UploadReceiver with dropped frames, limits, FAULT and reset.
"""

from __future__ import annotations

import zlib

import can
import numpy as np
import pytest

from hil.bench.emulator import make_engine
from hil.bench.endpoint import BenchEndpoint
from hil.config.emulator import load_emulator_config
from hil.config.ident import ident_config_hash
from hil.protocol.codec import BenchState, Codec, ErrorCode, Limit, Offset, Outcome
from hil.protocol.record import decode_record
from hil.protocol.upload import UploadReceiver
from tests.hil import protocol_vectors as pv
from tests.hil.firmware_lib import DEFAULT_CONFIG, REPO, CBench, load


class ListBus:
    """What the Python endpoint sends, in order (its send_all calls bus.send)."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


@pytest.fixture(scope="module")
def lib():
    return load("pytest-double", "double")


@pytest.fixture(scope="module")
def engine():
    ecfg, tcfg = load_emulator_config(DEFAULT_CONFIG)
    return make_engine(tcfg, ecfg.settings), ident_config_hash(tcfg, ecfg.settings)


class Pair:
    """The Python endpoint and the C bench on one simulated clock."""

    def __init__(self, lib, engine) -> None:
        eng, chash = engine
        self.now_us = 1_000_000
        self.bus = ListBus()
        self.py = BenchEndpoint(self.bus, eng, config_hash=chash, clock=lambda: self.now_us / 1e6)
        self.c = CBench(lib)

    def feed(self, dt_us: int, msg: can.Message) -> tuple[list[tuple[int, bytes]], list[tuple[int, bytes]]]:
        self.now_us += dt_us
        self.c.now_us = self.now_us
        n = len(self.bus.sent)
        self.py.handle(msg)
        want = [(m.arbitration_id, bytes(m.data)) for m in self.bus.sent[n:]]
        got = [(m.arbitration_id, bytes(m.data)) for m in self.c.handle(msg)]
        return want, got

    def status(self) -> tuple[tuple, tuple]:
        py = (int(self.py.state), int(self.py.last_error), self.py.boot_counter, self.py.session_owner)
        return py, self.c.status()


def _names(frames: list[tuple[int, bytes]]) -> list[str]:
    out = []
    for fid, data in frames:
        off = Offset(fid - pv.BASE)
        extra = f"({ErrorCode(data[6]).name})" if off is Offset.ERROR else ""
        out.append(off.name + extra)
    return out


def test_scripted_conversation_byte_for_byte(lib, engine) -> None:
    pair = Pair(lib, engine)
    seen_errors = set()
    for dt, what, msg in pv.conversation():
        want, got = pair.feed(dt, msg)
        assert got == want, f"{what}: Python {_names(want)} {want}, C {_names(got)} {got}"
        assert pair.status()[1] == pair.status()[0], what
        seen_errors |= {ErrorCode(d[6]) for fid, d in want if fid - pv.BASE == Offset.ERROR}
    for name in ("frames", "foreign", "malformed", "unexpected", "refused", "duplicates", "experiments",
                 "watchdog_aborts", "host_aborts", "uploads"):
        assert getattr(pair.c.counters, name) == getattr(pair.py.counters, name), name
    # every refusal a host command can get without running the plant
    assert seen_errors == {ErrorCode.WRONG_SESSION, ErrorCode.NOT_TAKEN, ErrorCode.BAD_STATE, ErrorCode.BAD_VALUE,
                           ErrorCode.PARAMS_INCOMPLETE, ErrorCode.DIGEST_MISMATCH, ErrorCode.NO_RECORD}


def test_random_frames_byte_for_byte(lib, engine) -> None:
    pair = Pair(lib, engine)
    kinds = set()
    for i, (dt, msg) in enumerate(pv.random_frames(7, 20_000)):
        want, got = pair.feed(dt, msg)
        assert got == want, f"frame {i} {msg}: Python {_names(want)}, C {_names(got)}"
        kinds |= set(_names(want))
    assert pair.status()[1] == pair.status()[0]
    assert pair.c.counters.experiments == pair.py.counters.experiments >= 5
    # the random traffic reached the whole state machine
    assert {"CMD_ACK", "IDENT", "PARAM_ACK", "RESULT", "UPLOAD_INFO", "ERROR(DIGEST_MISMATCH)",
            "ERROR(WRONG_SESSION)", "ERROR(NO_RECORD)", "ERROR(BAD_VALUE)"} <= kinds


# ---------------------------------------------------------------------------- C experiments


def _take_and_arm(c: CBench, params: tuple = pv.GOOD, seq: int = 1) -> None:
    assert c.handle(pv.take(pv.S1, seq, 5000))
    for msg in pv.good_params(pv.S1, params):
        assert Offset(c.handle(msg)[0].arbitration_id - pv.BASE) is Offset.PARAM_ACK


def _decode(msgs: list[can.Message]):
    codec = Codec(pv.BASE)
    return [codec.decode(m) for m in msgs]


def _upload(c: CBench, loss: float = 0.0) -> UploadReceiver:
    """The finished experiment's record through the host's receiver, dropping a share *loss*
    of the bench's frames (seeded)."""
    rng = np.random.default_rng(1)
    rx = UploadReceiver(Codec(pv.BASE), pv.S1)
    out = rx.start(0.0)
    t = 0.0
    for _ in range(2000):
        sent = []
        for m in out:
            sent += c.handle(m)
        out = []
        sent += c.poll()
        for m in sent:
            if loss and rng.random() < loss:
                continue
            fr = Codec(pv.BASE).decode(m)
            if fr.offset in (Offset.UPLOAD_INFO, Offset.UPLOAD_DATA, Offset.UPLOAD_BLOCK_CRC):
                out += rx.feed(fr, t)
        t += 0.05
        c.now_us += 50_000
        out += rx.poll(t)
        if rx.done or rx.failed:
            break
    return rx


@pytest.fixture(scope="module")
def paper_lib(tmp_path_factory):
    """The C bench with the paper-faithful controller (configs/valve_sim_paper.toml): GOOD
    follows the -5 -> 5 % step on the sim plant with it. (With the shipped default, GOOD's short
    horizon stalls about 1.9 % above the target on the linear sim plant - in the C bench and,
    sample for sample, in Python's per-sample pieces alike.)"""
    cfg = tmp_path_factory.mktemp("paper") / "bench_paper.toml"
    cfg.write_text(f'extends = "{REPO / "configs" / "valve_sim_paper.toml"}"\n\n[bench]\n', encoding="utf-8")
    return load("pytest-paper", "double", cfg)


def test_experiment_heartbeat_result_and_lossy_upload(paper_lib) -> None:
    c = CBench(paper_lib)
    hb = _decode(c.poll())[0]
    assert hb.offset is Offset.BENCH_HEARTBEAT and hb["state"] == BenchState.IDLE and hb["boot_counter"] == 1
    _take_and_arm(c)
    from hil.protocol.params import BenchParams

    digest = BenchParams(*pv.GOOD).as_float32().digest()
    assert _decode(c.handle(pv.start(pv.S1, 2, digest)))[0]["state"] == BenchState.RUNNING
    end = _decode(c.run())
    assert [f.offset for f in end] == [Offset.RESULT, Offset.UPLOAD_INFO]
    res, info = end
    assert res["outcome"] == Outcome.COMPLETE and res["duration_ms"] == 200 and info["n_samples"] == 2000
    # the upload through the host's receiver, with 1 % of the bench's frames lost
    rx = _upload(c, loss=0.01)
    assert rx.done, rx.error
    rec = rx.record()
    assert zlib.crc32(rec) == info["record_crc"] and rx.stats.timeouts > 0
    ch = decode_record(rec, 2000)
    assert np.all(ch["x_ref"] == 5.0) and abs(ch["x1"][-1] - 5.0) < 0.2  # the step is followed
    assert np.max(ch["x1"]) < 5.0 * 1.1 and np.all(np.abs(ch["u"]) <= 100.0)
    ack = _decode(c.handle(pv.upload_done(pv.S1, 3)))[0]
    assert ack["state"] == BenchState.IDLE and c.counters.uploads == 1


def test_upload_waits_for_a_full_tx_queue(lib) -> None:
    """can_send refusing (full TX queue): upload frames are retried later, never dropped."""
    c = CBench(lib)
    _take_and_arm(c)
    from hil.protocol.params import BenchParams

    c.handle(pv.start(pv.S1, 2, BenchParams(*pv.GOOD).as_float32().digest()))
    c.run()
    c.handle(pv.upload_request(pv.S1, 0, 0b1))
    c.busy = True
    c.poll()
    c.busy = False
    frames = _decode(c.poll())
    assert [f["frame_no"] for f in frames[:-1]] == list(range(32)) and frames[-1].offset is Offset.UPLOAD_BLOCK_CRC


def test_position_limit_aborts_to_safe_state(lib, tmp_path) -> None:
    """A bench config with a 50 % position limit: the 0 -> 80 % step hits it."""
    cfg = tmp_path / "bench.toml"
    tuning = DEFAULT_CONFIG.parent / "valve_sim_one_model.toml"
    cfg.write_text(f'[bench]\ntuning_config = "{tuning}"\n[bench.settings]\nposition_limit_percent = 50.0\n'
                   "sensor_noise = false\n", encoding="utf-8")
    c = CBench(load("pytest-limit", "double", cfg))
    params = pv.GOOD[:5] + (2,)
    _take_and_arm(c, params)
    from hil.protocol.params import BenchParams

    c.handle(pv.start(pv.S1, 2, BenchParams(*params).as_float32().digest()))
    err, res, info = _decode(c.run())
    assert err.offset is Offset.ERROR and err["error_code"] == ErrorCode.LIMIT and err["command"] == Offset.START
    assert err["seq"] == 2 and res["outcome"] == Outcome.LIMIT_ABORT and res["limit"] == Limit.POSITION
    assert 0 < info["n_samples"] < 2000
    assert c.status()[:2] == (BenchState.UPLOADING, ErrorCode.LIMIT) and c.counters.limit_aborts == 1


def test_reset_forgets_everything_and_counts_the_boot(lib) -> None:
    c = CBench(lib, boot_counter=7)
    _take_and_arm(c)
    c.reset()
    assert c.status() == (BenchState.IDLE, ErrorCode.NONE, 8, 0)
    assert _decode(c.handle(pv.cmd(0x04, pv.S1, 1)))[0]["error_code"] == ErrorCode.NOT_TAKEN


def _python_record(config, params: tuple, scenario_id: int) -> tuple[dict[str, np.ndarray], set[int]]:
    """The experiment the C bench's sim port runs (the identified linear model 0, ZOH, noise off),
    computed with tuning's one compiled MPTSC loop on the linear plant in deviation form and
    quantised as the record is; with the local models that served its samples (the loop's record
    of what the controller saw)."""
    from numba.typed import List

    from hil.protocol.params import BenchParams
    from tuning.sim.closed_loop import loop_constants
    from tuning.sim.loop_state import RunSlot, new_record, start_state
    from tuning.sim.mptsc_loop import run_mptsc
    from tuning.sim.plant_steps import PLANT_LINEAR, linear_params
    from tuning.sim.sim_model import SimModel

    ecfg, tcfg = load_emulator_config(config)
    sim = SimModel(tcfg, sensor_noise=False, run_seed=tcfg.algorithm.seed)
    s = sim.setup
    sc = sim.scenario_table()[scenario_id]
    prep = sim.prepare(BenchParams(*params).as_float32().as_params(), sc, 0)
    plant = linear_params(s.model_A, s.model_B, s.dt, 0.0, x_off=s.x_op, u_off=s.u_op)
    d = sc.start - s.x_op
    x = d * s.eq1[None, : s.model_A.shape[0]]
    u = s.u_op + float(s.eq1[-1]) * d if s.input_rate else s.u_op
    const = loop_constants(s)
    n_pre, n = sim.pre_roll_steps(), sim.n_steps(sc)
    run = RunSlot(0, 0, float(sc.start), float(sc.target), 0.0, 0.0, n_pre, n)
    state = start_state(PLANT_LINEAR, plant, np.ascontiguousarray(x), const, run, np.array([u]))
    rec = new_record(1, 1, n, s.obs_Phi.shape[0], s.eq1.shape[0], controller=True)
    run_mptsc(PLANT_LINEAR, plant, np.zeros((1, 0)), const, List([prep.tables]), prep.work, state, run, rec, 0,
              n_pre + n)
    rows = {"x_ref": np.full(n, sc.target), "x1": rec.y[0, 0], "u": rec.u[0, 0], "i_coil": np.zeros(n)}
    models = {int(m) for m in rec.model[0, 0]}
    return {k: np.rint(v / (1e-4 if k == "i_coil" else 0.005)).astype(np.int16) for k, v in rows.items()}, models


@pytest.mark.parametrize("shipped", ["valve_sim_one_model.toml", "valve_sim_paper.toml", "valve_sim.toml"])
def test_c_bench_in_double_records_the_python_loop_bit_for_bit(tmp_path, shipped) -> None:
    """Noise off, the double build: the C bench's int16 record equals tuning's per-sample pieces
    run on the same linear plant - every option of the shipped controllers (Kalman gain, adaptive
    input set, bounds on the applied input; the paper's Luenberger set-up; the default's two
    scheduled local models, both serving samples of the large step)."""
    from hil.protocol.params import BenchParams

    cfg = tmp_path / "bench.toml"
    cfg.write_text(f'extends = "{REPO / "configs" / shipped}"\n\n[bench.settings]\nsensor_noise = false\n',
                   encoding="utf-8")
    lib = load(f"pytest-equal-{shipped}", "double", cfg)
    for scenario_id in (0, 3):
        params = (*pv.GOOD[:5], scenario_id)
        c = CBench(lib)
        _take_and_arm(c, params)
        c.handle(pv.start(pv.S1, 2, BenchParams(*params).as_float32().digest()))
        end = _decode(c.run())
        assert end[0]["outcome"] == Outcome.COMPLETE
        rx = _upload(c)
        assert rx.done, rx.error
        raw = np.frombuffer(rx.record(), dtype="<i2").reshape(-1, 4)
        want, models = _python_record(cfg, params, scenario_id)
        if shipped == "valve_sim.toml":  # small step: model 0 only; large step (80 -> 0 %): both
            assert models == ({0} if scenario_id == 0 else {0, 1}), models
        for i, name in enumerate(("x_ref", "x1", "u", "i_coil")):
            np.testing.assert_array_equal(raw[:, i], want[name], err_msg=f"{shipped} scenario {scenario_id} {name}")


# ---------------------------------------------------------------------------- lease by arrival time


def test_lease_judged_at_arrival_time(lib) -> None:
    """A heartbeat that arrived before the lease ran out but is processed after it (the bench
    was busy) renews the lease; one whose arrival is unknown (t_us = 0) or after expiry does not."""
    for arrival, kept in ((1_900_000, True), (0, False), (2_100_000, False)):
        c = CBench(lib)
        assert c.handle(pv.take(pv.S1, 1, 1000))  # at 1.0 s: the lease runs to 2.0 s
        c.now_us = 2_500_000
        reply = _decode(c.handle(pv.cmd(0x04, pv.S1, 2), t_us=arrival))
        if kept:
            assert reply == [] and c.status() == (BenchState.IDLE, ErrorCode.NONE, 1, pv.S1)
            c.now_us = 2_850_000  # renewed at arrival: runs to 2.9 s
            c.poll()
            assert c.status()[3] == pv.S1
            c.now_us = 2_950_000
            c.poll()
        else:
            assert reply[0]["error_code"] == ErrorCode.NOT_TAKEN
        assert c.status() == (BenchState.IDLE, ErrorCode.LEASE_EXPIRED, 1, 0)


def test_poll_with_a_backlog_keeps_a_lease_a_queued_heartbeat_renews(lib) -> None:
    """More frames queued than one poll reads (foreign traffic, then the owner's heartbeat):
    the first poll must not expire the lease at its own time, the second reads the heartbeat."""
    for with_times in (True, False):
        c = CBench(lib)
        assert c.handle(pv.take(pv.S1, 1, 1000))
        foreign = [pv.raw(0x04, bytes(8), base=0x300) for _ in range(24)]  # another bench's ids
        c.rx = [(m, 1_800_000 + 1000 * k) if with_times else m for k, m in enumerate(foreign)]
        hb = pv.cmd(0x04, pv.S1, 2)
        c.rx.append((hb, 1_850_000) if with_times else hb)
        c.now_us = 2_300_000  # the bench was busy 0.3 s past the lease
        c.poll()
        c.poll()
        assert not c.rx
        if with_times:
            assert c.status()[1:] == (ErrorCode.NONE, 1, pv.S1)  # renewed at 1.85 s: to 2.85 s
        else:
            assert c.status()[1:] == (ErrorCode.LEASE_EXPIRED, 1, 0)
