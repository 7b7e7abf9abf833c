"""The C bench (hil/firmware) and the exported controller on Cortex-M cores: step time beside numba, counts on a target.

Host (default): the C step (float32 and double, gcc -O2) and the numba kernel timed in the same run on
the states the step saw along a closed loop of the config (the shipped default candidate), then the upload
throughput on vcan. ``--target cortex-m7|cortex-m4``: the exported float32 controller's loop sample on the
core's QEMU board - instructions per sample (SysTick around K calls), cycles by the fixed per-class model
of hil.bench.cycle_model, the share of a 100 us sample, every choice checked against the host float32
reference. Builds the C sources of ``hil/firmware`` with make and gcc (and arm-none-eabi-gcc, QEMU for a
target), so it needs a source checkout: an installed wheel has no C sources (the command says so and stops).
"""

from __future__ import annotations

import argparse
import json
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
    parser.add_argument("--config", action="append", default=None,
                        help="config (file or shipped name; repeat for several): for the host figures a bench or "
                             "tuning config the C bench is built for (default bench_emulator; the step is timed with "
                             "local model 0's tables), for --target a tuning config the export carries (default "
                             "valve_sim, the default job)")
    parser.add_argument("--states", type=int, default=2000,
                        help="closed-loop states the host figures time (default 2000)")
    parser.add_argument("--target", choices=["cortex-m7", "cortex-m4"], action="append", default=None,
                        help="count on this core under QEMU instead of timing on the host (repeat for both)")
    parser.add_argument("--every", type=int, default=20,
                        help="--target: every N-th sample of the replay is timed and profiled (default 20)")
    parser.add_argument("--march", default=None,
                        help="host: an extra C float32 build with -march=ARCH (e.g. x86-64-v3, the ISA numba uses)")
    parser.add_argument("--json", action="store_true", help="one JSON object per line instead of the text")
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


def _build(build: str, step: str, target: str, config: str, cflags: str = "") -> Path:
    out = FIRMWARE / "build" / build
    root = str(FIRMWARE.parents[1])
    env = {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={out}", f"STEP={step}", f"BENCH_CONFIG={config}",
                    f"MPTSC={sys.executable} -m mptsc", f"CFLAGS={cflags}", target], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    return out


def run(args: argparse.Namespace) -> int:
    _require_sources()
    if args.target:
        return _run_targets(args)
    for config in args.config or ["bench_emulator"]:
        _run_host(args, config)
    return 0


def _run_targets(args: argparse.Namespace) -> int:
    import numpy as np

    from hil.bench import measure_target, replay_case
    from mptsc.cli import CliError
    from mptsc.shipped_configs import resolve_config

    for config in args.config or ["valve_sim"]:
        path = resolve_config(config, what="--config")
        try:
            case = replay_case(path)
        except ValueError as exc:
            raise CliError(f"--config {config}: {exc}") from exc
        for target in args.target:
            try:
                fig = measure_target(case, target, every=args.every)
            except RuntimeError as exc:  # a tool missing, a build or run failing: one line
                raise CliError(f"benchmark firmware --target {target}: {exc}") from exc
            if args.json:
                print(json.dumps(fig.as_json()))
                continue
            n = fig.instructions.size
            print(f"{case.name} on {target} (QEMU, -O2, float32 loop and step; n_u {case.n_inputs}, "
                  f"{case.tables.n_models} model(s)): {n} of {case.rows.shape[0]} samples timed")
            print(f"  instructions per loop sample  median {np.median(fig.instructions):8.0f}   max "
                  f"{fig.instructions.max():8d}")
            print(f"  model cycles per loop sample  median {np.median(fig.cycles):8.0f}   max {fig.cycles.max():8d}"
                  f"   (Cortex-M4 TRM classes, zero wait states; hil.bench.cycle_model)")
            print(f"  share of a 100 us sample at {fig.clock_mhz:.0f} MHz: {100 * fig.share_high:.1f} % (max cycles)")
            mix = ", ".join(f"{k} {v / n:.0f}" for k, v in fig.mix.most_common())
            print(f"  executed per sample by class: {mix}")
            print(f"  choices checked against the float32 reference: {fig.choices_equal} of "
                  f"{fig.choices_checked} equal")
    return 0


def _time_numba(tables, z, x_f) -> float:
    """µs per select_index over the rows of z, x_f (compiled loop, repeated for >= 0.3 s)."""
    from numba import njit

    from mptsc.kernel import make_workspace, select_index

    @njit(cache=False)
    def loop(tables, z, x_f, work, reps):  # pragma: no cover - compiled
        s = 0
        for _ in range(reps):
            for k in range(z.shape[0]):
                s += select_index(tables, z[k], x_f[k], work)
        return s

    work = make_workspace(tables)
    loop(tables, z, x_f, work, 1)
    reps, t = 1, 0.0
    while t < 0.3:
        reps *= 2
        t0 = time.perf_counter()
        loop(tables, z, x_f, work, reps)
        t = time.perf_counter() - t0
    return 1e6 * t / (reps * z.shape[0])


def _run_host(args: argparse.Namespace, config: str) -> None:
    import numpy as np

    from hil.bench import DEFAULT_PARAMS, load_bench_config, step_states
    from hil.protocol import BenchParams
    from mptsc.shipped_configs import resolve_config
    from tuning.sim import SimModel, candidate_tables

    config = str(resolve_config(config, what="--config").resolve())  # make runs in hil/firmware
    ecfg, tcfg = load_bench_config(config)  # a plain tuning config too (default [bench])
    setup = SimModel(tcfg, sensor_noise=False, run_seed=tcfg.algorithm.seed).setup
    p = BenchParams(3.0, 1e-5, 20.0, 0.8, 0.002, 0).as_float32()
    params = {"q11": p.q11, "q22": p.q22, "zeta": p.zeta, "lambda": p.lam, "t_p": p.t_p}
    tables = candidate_tables(setup, params)
    # the states the step saw along the closed loop (the shipped default candidate, as the target replay)
    z, x_f = step_states(tcfg, {**DEFAULT_PARAMS, **params})
    n = min(args.states, z.shape[0])
    z, x_f = np.ascontiguousarray(z[:n]), np.ascontiguousarray(x_f[:n])
    text = " ".join(repr(float(v)) for v in np.concatenate([z.ravel(), x_f.ravel()]))
    numba_us = _time_numba(tables, z, x_f)
    builds = [("float", "float", ""), ("double", "double", "")]
    if args.march:
        builds.append((f"float -march={args.march}", "float", f"-march={args.march}"))
    figures = {}
    for label, step, cflags in builds:
        name = f"benchmark-{step}" + (f"-{args.march}" if cflags else "")
        exe = _build(name, step, "step-bench", config, cflags) / "step-bench"
        out = subprocess.run([str(exe), str(n)], input=text, capture_output=True, text=True, check=True).stdout
        figures[label] = float(out.split()[0]) / 1000.0
    name = Path(config).stem
    if args.json:
        line = {"config": name, "numba_step_us": round(numba_us, 4), "c_float32_step_us": round(figures["float"], 4),
                "c_double_step_us": round(figures["double"], 4)}
        if args.march:
            line[f"c_float32_{args.march}_step_us"] = round(figures[f"float -march={args.march}"], 4)
        print(json.dumps(line))
        return
    print(f"MPTSC step per sample ({name}: {n} closed-loop states, n_u {setup.inputs.size}, n_p {setup.n_points}):")
    print(f"  numba kernel (select_index)  {numba_us:8.3f} us")
    for label, us in figures.items():
        print(f"  C step, {label:<6} (gcc -O2)   {us:8.3f} us   ({us / numba_us:.2f} x numba)")
    print("  budget per 10 kHz sample       100.000 us")
    _upload(args, ecfg, tcfg)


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
