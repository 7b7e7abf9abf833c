"""The C bench (hil/firmware): MPTSC step time per sample beside the numba kernel, upload throughput on vcan.

Builds the C sources of ``hil/firmware`` with make and gcc, so it needs a source checkout: an installed
wheel has no C sources (the command says so and stops).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hil.config import EmulatorConfig
    from tuning.search import TuneConfig

#: the C bench's sources: hil/firmware of a source checkout (not part of a wheel)
FIRMWARE = Path(__file__).resolve().parents[3] / "hil" / "firmware"
#: bits of a classic 11-bit frame with 8 data bytes (without stuff bits) at 1 Mbit/s
FRAME_BITS = 111


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="bench_emulator",
                        help="bench config (file or shipped name) the C bench is built for (default "
                             "bench_emulator); the step is timed with local model 0's tables (one table set per step)")
    parser.add_argument("--states", type=int, default=2000, help="random controller states timed (default 2000)")
    parser.add_argument("--channel", default="vcan0", help="SocketCAN channel of the upload figure (default vcan0)")


def _require_sources() -> None:
    """Stop with one line when the C sources or the build tools are missing (e.g. a wheel install)."""
    import shutil

    from mptsc.cli import CliError

    if not (FIRMWARE / "Makefile").is_file():
        raise CliError(f"benchmark firmware needs a source checkout: it builds the C bench with make and gcc, "
                       f"and its sources ({FIRMWARE}) are not part of an installed wheel (git clone the project, "
                       "then pip install -e .)")
    missing = [tool for tool in ("make", (os.environ.get("CC") or "gcc").split()[0]) if shutil.which(tool) is None]
    if missing:
        raise CliError(f"benchmark firmware: {' and '.join(missing)} not found (needed to build hil/firmware)")


def _build(build: str, step: str, target: str, config: str) -> Path:
    out = FIRMWARE / "build" / build
    root = str(FIRMWARE.parents[1])
    env = {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={out}", f"STEP={step}", f"BENCH_CONFIG={config}",
                    f"MPTSC={sys.executable} -m mptsc", target], check=True, env=env, stdout=subprocess.DEVNULL)
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from numba import njit

    from hil.bench import load_bench_config
    from hil.protocol import BenchParams
    from mptsc.kernel import make_workspace, select_index
    from mptsc.shipped_configs import resolve_config
    from tuning.sim import SimModel, candidate_tables

    _require_sources()
    args.config = str(resolve_config(args.config, what="--config").resolve())  # make runs in hil/firmware
    ecfg, tcfg = load_bench_config(args.config)  # a plain tuning config too (default [bench])
    setup = SimModel(tcfg, sensor_noise=False, run_seed=tcfg.algorithm.seed).setup
    p = BenchParams(3.0, 1e-5, 20.0, 0.8, 0.002, 0).as_float32()
    tables = candidate_tables(setup, {"q11": p.q11, "q22": p.q22, "zeta": p.zeta, "lambda": p.lam, "t_p": p.t_p})
    rng = np.random.default_rng(1)
    n = args.states
    z = np.column_stack([rng.uniform(-100, 100, n), rng.normal(0, 3e3, n), rng.normal(0, 3e6, n),
                         rng.uniform(-100, 100, n)])[:, : setup.ctrl_A.shape[0]]
    x_f = (rng.uniform(-100, 100, n) - setup.x_op)[:, None] * setup.eq1[None, :]
    text = " ".join(repr(float(v)) for v in np.concatenate([z.ravel(), x_f.ravel()]))

    @njit(cache=False)
    def loop(tables, z, x_f, work, reps):  # pragma: no cover - compiled
        s = 0
        for _ in range(reps):
            for k in range(z.shape[0]):
                s += select_index(tables, z[k], x_f[k], work)
        return s

    work = make_workspace(tables)
    zc, xc = np.ascontiguousarray(z), np.ascontiguousarray(x_f)
    loop(tables, zc, xc, work, 1)
    reps, t = 1, 0.0
    while t < 0.3:
        reps *= 2
        t0 = time.perf_counter()
        loop(tables, zc, xc, work, reps)
        t = time.perf_counter() - t0
    numba_us = 1e6 * t / (reps * n)
    figures = {}
    for step in ("float", "double"):
        exe = _build(f"benchmark-{step}", step, "step-bench", args.config) / "step-bench"
        out = subprocess.run([str(exe), str(n)], input=text, capture_output=True, text=True, check=True).stdout
        figures[step] = float(out.split()[0]) / 1000.0
    print(f"MPTSC step per sample ({n} random states, n_u {setup.inputs.size}, n_p {setup.n_points}):")
    print(f"  numba kernel (select_index)  {numba_us:8.3f} us")
    for step, us in figures.items():
        print(f"  C step, {step:<6} (gcc -O2)   {us:8.3f} us   ({us / numba_us:.2f} x numba)")
    print("  budget per 10 kHz sample       100.000 us")
    _upload(args, ecfg, tcfg)
    return 0


def _upload(args: argparse.Namespace, ecfg: EmulatorConfig, tcfg: TuneConfig) -> None:
    from hil.protocol import open_bus

    bus_config = {"interface": "socketcan", "channel": args.channel}
    try:
        open_bus(bus_config, windows=[ecfg.base_id]).shutdown()
    except Exception as exc:  # noqa: BLE001 - no vcan: the figure is skipped
        print(f"upload throughput on {args.channel}: skipped (no SocketCAN: {type(exc).__name__}: {exc})")
        return
    from hil.config import ident_config_hash
    from hil.host import BenchClient
    from hil.protocol import BenchParams

    exe = _build("benchmark-vcan", "float", "all", args.config) / "mptsc-bench-c"
    proc = subprocess.Popen([str(exe), "--channel", args.channel], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None  # stdout=PIPE
    proc.stdout.readline()
    bus = open_bus(bus_config, windows=[ecfg.base_id])
    try:
        cl = BenchClient(bus, config_hash=ident_config_hash(tcfg, ecfg.settings))
        cl.preflight()
        cl.take()
        cl.start(cl.write_params(BenchParams(3.0, 1e-5, 20.0, 0.8, 0.002, 0)))
        cl.wait_result(10.0)
        t0 = time.perf_counter()
        rec, n, _ = cl.fetch(30.0)
        dt = time.perf_counter() - t0
        cl.upload_done()
        cl.release()
    finally:
        bus.shutdown()
        proc.terminate()
        proc.wait(10)
    frames = -(-len(rec) // 6) * 33 / 32
    ideal = frames * FRAME_BITS / 1e6
    print(f"upload of {n} samples ({len(rec)} bytes) on {args.channel}: {dt * 1000:.1f} ms, "
          f"{len(rec) / dt / 1000:.1f} kB/s; ideal 1 Mbit/s bus time {ideal * 1000:.1f} ms ({ideal / dt:.2f} of ideal)")
