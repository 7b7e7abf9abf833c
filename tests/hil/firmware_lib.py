"""Test helpers for the C bench (hil/firmware): builds through its Makefile and a ctypes
wrapper of the shared library (no bus: frames in, frames out, a simulated microsecond clock)."""

from __future__ import annotations

import ctypes as C
import fcntl
import os
import subprocess
import sys
from functools import cache
from pathlib import Path

import can

REPO = Path(__file__).resolve().parents[2]
FIRMWARE = REPO / "hil" / "firmware"
DEFAULT_CONFIG = REPO / "configs" / "bench_emulator.toml"
#: a config with two scheduled local models (a plain tuning config: the default [bench])
TWO_MODEL_CONFIG = REPO / "configs" / "valve_sim.toml"
#: the default controller with one model (a plain tuning config: the default [bench])
ONE_MODEL_CONFIG = REPO / "configs" / "valve_sim_one_model.toml"


def make(build: str, *targets: str, step: str = "double", sanitize: bool = False,
         config: Path = DEFAULT_CONFIG) -> Path:
    """Run ``make -C hil/firmware`` into ``build/BUILD`` (this tree's mptsc generates the
    config header), holding a lock on that build; returns the build folder."""
    out = FIRMWARE / "build" / build
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = ["make", "-s", "-C", str(FIRMWARE), f"BUILD={out}", f"STEP={step}", f"BENCH_CONFIG={config}",
           f"MPTSC={sys.executable} -m mptsc", f"SANITIZE={int(sanitize)}", *targets]
    out.parent.mkdir(parents=True, exist_ok=True)
    # one build of a folder at a time: pytest-xdist workers (and the vcan suite in user-mode Linux
    # beside the host suite) may ask for the same build at once
    with open(out.parent / f".{build}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return out


class Frame(C.Structure):
    _fields_ = [("id", C.c_uint32), ("len", C.c_uint8), ("flags", C.c_uint8), ("data", C.c_uint8 * 8),
                ("t_us", C.c_uint64)]


P = C.c_void_p
SEND = C.CFUNCTYPE(C.c_int, P, C.POINTER(Frame))
RECV = C.CFUNCTYPE(C.c_int, P, C.POINTER(Frame))
CLOCK = C.CFUNCTYPE(C.c_uint64, P)


class Hal(C.Structure):
    _fields_ = [
        ("ctx", P),
        ("plant_begin", C.CFUNCTYPE(C.c_int, P, C.c_double, C.POINTER(C.c_double))),
        ("read_position", C.CFUNCTYPE(C.c_double, P)),
        ("read_current", C.CFUNCTYPE(C.c_double, P)),
        ("write_input", C.CFUNCTYPE(None, P, C.c_double)),
        ("safe_state", C.CFUNCTYPE(None, P)),
        ("clock_us", CLOCK),
        ("can_send", SEND),
        ("can_recv", RECV),
    ]


@cache
def load(build: str, step: str = "double", config: Path = DEFAULT_CONFIG) -> C.CDLL:
    """The shared library of build ``build`` (built once per session)."""
    lib = C.CDLL(str(make(build, "shared", step=step, config=config) / "libmptsc-bench.so"))
    lib.bench_sizeof.restype = C.c_size_t
    lib.sim_plant_sizeof.restype = C.c_size_t
    lib.crc32_update.restype = C.c_uint32
    lib.crc32_update.argtypes = [C.c_uint32, C.c_char_p, C.c_size_t]
    lib.bench_param_digest.restype = C.c_uint32
    lib.mptsc_expm.argtypes = [C.c_int, P, P]
    lib.mptsc_zoh.argtypes = [C.c_int, P, P, C.c_double, P, P]
    lib.mptsc_build_tables.argtypes = [P, C.c_int] + [C.c_double] * 5
    lib.mptsc_table_copy.argtypes = [P, C.c_int, P, C.c_int]
    # the shared controller unit (mptsc/c/mptsc_ctrl.h; the loop in double on the bench)
    lib.mptsc_select.argtypes = [P, P, P, P, P]
    lib.mptsc_schedule_index.argtypes = [P, C.c_int, C.c_double, C.c_double]
    lib.mptsc_bench_schedule.argtypes = [C.c_double, C.c_double]
    lib.mptsc_tables_load.argtypes = [P, P]
    lib.mptsc_candidates_init.argtypes = [P, P]
    lib.mptsc_loop_check.argtypes = [P]
    lib.mptsc_loop_begin.argtypes = [P, P, P, C.c_double, C.c_double, C.c_double]
    lib.mptsc_loop_step.argtypes = [P, P, P, C.c_double, C.c_double, C.c_double]
    lib.mptsc_loop_step.restype = C.c_double
    lib.mptsc_state_peek.argtypes = [P, P]
    lib.mptsc_bench_loop.restype = P
    lib.mptsc_bench_set.restype = P
    for name in ("mptsc_tables_sizeof", "mptsc_work_sizeof", "mptsc_loop_sizeof", "mptsc_loop_state_sizeof",
                 "mptsc_candidates_sizeof"):
        getattr(lib, name).restype = C.c_size_t
    lib.bench_counters.restype = C.POINTER(Counters)
    lib.bench_counters.argtypes = [P]
    lib.bench_status.argtypes = [P, P]
    lib.sim_plant_init.argtypes = [P, C.c_double, C.c_uint64]
    lib.bench_init.argtypes = [P, P, C.c_uint16, C.c_uint16]
    for name in ("bench_on_frame", "bench_poll", "bench_sample", "bench_running", "bench_reset",
                 "bench_tx_pending"):
        getattr(lib, name).argtypes = [P] if name != "bench_on_frame" else [P, C.POINTER(Frame)]
    return lib


def to_frame(msg: can.Message, t_us: int = 0) -> Frame:
    """*msg* as the HAL hands it to the bench; *t_us*: its arrival on the bench clock (0 = unknown)."""
    f = Frame()
    f.t_us = t_us
    f.id = msg.arbitration_id
    data = bytes(msg.data)[:8]
    f.len = len(data) if msg.dlc is None else min(msg.dlc, 8)
    f.flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_remote_frame else 0) | \
        (4 if msg.is_error_frame else 0) | (8 if msg.is_fd else 0)
    for i, b in enumerate(data):
        f.data[i] = b
    return f


def to_message(f: Frame) -> can.Message:
    return can.Message(arbitration_id=f.id, data=bytes(f.data[: f.len]), is_extended_id=False, dlc=f.len)


COUNTER_NAMES = ("frames", "foreign", "malformed", "unexpected", "refused", "duplicates", "experiments",
                 "limit_aborts", "watchdog_aborts", "host_aborts", "uploads", "send_errors", "faults")


class Counters(C.Structure):
    _fields_ = [(n, C.c_uint32) for n in COUNTER_NAMES] + [("errors", C.c_uint32 * 12)]


class CBench:
    """One C bench (core + sim plant) driven from Python.

    Args:
        lib: from :func:`load`.
        base_id, boot_counter: as the firmware's bench_init takes them.
        noise_std: sim plant sensor noise [%]; seed: its stream.
    Attributes: ``now_us`` (the bench's clock, set it to advance time), ``sent`` (frames the
    bench sent, as ``can.Message``), ``rx`` (frames can_recv hands out: ``can.Message`` or
    ``(can.Message, arrival_us)``), ``busy`` (make can_send report a full TX queue).
    """

    def __init__(self, lib: C.CDLL, *, base_id: int = 0x100, boot_counter: int = 1, noise_std: float = 0.0,
                 seed: int = 1) -> None:
        self.lib = lib
        self.now_us = 1_000_000
        self.sent: list[can.Message] = []
        self.rx: list[can.Message | tuple[can.Message, int]] = []
        self.busy = False
        self._bench = C.create_string_buffer(lib.bench_sizeof())
        self._plant = C.create_string_buffer(lib.sim_plant_sizeof())
        if lib.sim_plant_init(self._plant, noise_std, seed) != 0:
            raise RuntimeError("sim_plant_init failed")
        self.hal = Hal()
        lib.sim_plant_hal(C.byref(self.hal), self._plant)
        self._cb = (CLOCK(lambda ctx: self.now_us), SEND(self._send), RECV(self._recv))
        self.hal.clock_us, self.hal.can_send, self.hal.can_recv = self._cb
        lib.bench_init(self._bench, C.byref(self.hal), base_id, boot_counter)

    def _send(self, ctx: int, fp) -> int:
        if self.busy:
            return 1
        self.sent.append(to_message(fp.contents))
        return 0

    def _recv(self, ctx: int, fp) -> int:
        if not self.rx:
            return 0
        item = self.rx.pop(0)
        fp[0] = to_frame(*item) if isinstance(item, tuple) else to_frame(item)
        return 1

    def handle(self, msg: can.Message, t_us: int = 0) -> list[can.Message]:
        """Process one frame (bench_on_frame) that arrived at *t_us* (0 = unknown); returns what
        the bench sent in reply."""
        n = len(self.sent)
        self.lib.bench_on_frame(self._bench, C.byref(to_frame(msg, t_us)))
        return self.sent[n:]

    def poll(self) -> list[can.Message]:
        n = len(self.sent)
        self.lib.bench_poll(self._bench)
        return self.sent[n:]

    def sample(self) -> int:
        return self.lib.bench_sample(self._bench)

    @property
    def running(self) -> bool:
        return bool(self.lib.bench_running(self._bench))

    def run(self, max_samples: int = 100_000) -> list[can.Message]:
        """Samples until the experiment ends (1 sample = 100 us of clock)."""
        n = len(self.sent)
        for _ in range(max_samples):
            if not self.running:
                break
            self.sample()
            self.now_us += 100
        return self.sent[n:]

    @property
    def counters(self) -> Counters:
        return self.lib.bench_counters(self._bench).contents

    def status(self) -> tuple[int, int, int, int]:
        """(state, last_error, boot_counter, session owner) as BENCH_HEARTBEAT reports them."""
        out = (C.c_uint32 * 4)()
        self.lib.bench_status(self._bench, out)
        return tuple(out)

    def reset(self) -> None:
        self.lib.bench_reset(self._bench)
