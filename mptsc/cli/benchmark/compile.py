"""numba compile time of a first run (every numba cache empty) against a second, per function.

Runs ``mptsc tune`` (the shipped default config, into a temporary folder) and ``mptsc simulate``
each twice in a subprocess through :func:`tuning.benchmark.compile_time.measure_compile`: first with
numba's cache redirected to a fresh folder (the user's caches are neither read nor touched), then
again with the cache that run wrote. Compiles are recorded in every Python process of the run (the
command and its local ray workers). Prints per command the functions by compile seconds (exclusive of
nested compiles) with their specialisations, the totals, the first and second wall times and their
ratio, and issue 25's targets for ``mptsc tune``: compile <= 15 s, first run <= 30 s and <= 2.5x the
second.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tuning.benchmark import CompileMeasurement, RunMeasurement

_COMMANDS = ("tune", "simulate")


def _command(value: str) -> str:
    if value not in _COMMANDS:
        raise argparse.ArgumentTypeError(f"{value!r} is not one of {', '.join(_COMMANDS)}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("commands", nargs="*", type=_command, metavar="COMMAND",
                        help="what to measure: tune, simulate (default both)")
    parser.add_argument("--override", metavar="KEY=VALUE", action="append", default=[],
                        help="passed to mptsc tune --override (e.g. algorithm.n_gen=2 for a quick look; "
                             "the targets are for the default job)")
    parser.add_argument("--top", type=int, default=25, help="functions listed per run (default 25)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per run before it is killed")
    parser.add_argument("--show-output", action="store_true", help="copy the commands' output to stderr")
    parser.add_argument("--json", metavar="FILE", help="also write every measurement as JSON to FILE")


def _short(name: str, width: int) -> str:
    return name if len(name) <= width else "..." + name[-(width - 3):]


def _print_run(label: str, run: RunMeasurement, top: int) -> None:
    others = [p for p in run.processes if p.role != "main"]
    main = [p for p in run.processes if p.role == "main"]
    print(f"  {label}: wall {run.wall:.1f} s (exit {run.returncode}); numba compiled {run.compiles} times, "
          f"{len(run.functions)} functions, {run.compile_seconds:.1f} s summed over processes "
          f"(CPU {run.compile_cpu:.1f} s), "
          f"{run.compile_wall:.1f} s of wall time with a process compiling; "
          f"longest silence {run.longest_silence:.1f} s")
    for p in main + others:
        role = "the command" if p.role == "main" else "ray worker" if "default_worker.py" in p.argv else p.argv[:60]
        print(f"    process {p.pid} ({role}): {p.compiles} compiles, {p.seconds:.1f} s (CPU {p.cpu:.1f} s)")
    if not run.functions:
        return
    print(f"    {'#':>3} {'function':<64} {'spec':>4} {'comp':>4} {'proc':>4} {'excl s':>7} {'cpu s':>6} "
          f"{'incl s':>7} {'inl':>3}  seconds per specialisation")
    for i, f in enumerate(run.functions[:top], 1):
        each = ", ".join(f"{s:.2f}" for s in f.seconds)
        print(f"    {i:>3} {_short(f.function, 64):<64} {f.specialisations:>4} {f.compiles:>4} {len(f.pids):>4} "
              f"{f.total:>7.2f} {f.cpu:>6.2f} {f.inclusive:>7.2f} {len(f.inlined):>3}  {each}")
    rest = run.functions[top:]
    if rest:
        print(f"    ... {len(rest)} more functions, {sum(f.total for f in rest):.2f} s")


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def _print(m: CompileMeasurement, name: str, top: int) -> None:
    from tuning.benchmark import (
        TARGET_COMPILE_SECONDS,
        TARGET_FIRST_RUN_SECONDS,
        TARGET_FIRST_SECOND_RATIO,
    )

    print(f"{name}: {' '.join(m.first.command)}")
    _print_run("first run (numba caches empty)", m.first, top)
    _print_run("second run (warm cache)", m.second, top)
    print(f"  first {m.first.wall:.1f} s / second {m.second.wall:.1f} s = {m.ratio:.2f}x")
    if name == "tune":
        print(f"  targets: compile {m.first.compile_seconds:.1f} s <= {TARGET_COMPILE_SECONDS:g} s "
              f"{_verdict(m.first.compile_seconds <= TARGET_COMPILE_SECONDS)}; "
              f"first run {m.first.wall:.1f} s <= {TARGET_FIRST_RUN_SECONDS:g} s "
              f"{_verdict(m.first.wall <= TARGET_FIRST_RUN_SECONDS)}; "
              f"first/second {m.ratio:.2f}x <= {TARGET_FIRST_SECOND_RATIO:g}x "
              f"{_verdict(m.ratio <= TARGET_FIRST_SECOND_RATIO)}")
    print()


def run(args: argparse.Namespace) -> int:
    from mptsc.cli import CliError
    from tuning.benchmark import default_commands, measure_compile

    names = list(dict.fromkeys(args.commands)) or list(_COMMANDS)
    results = {}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{os.cpu_count()} cores, load average {load:.2f} at the start "
          "(other work on the machine slows every figure)")
    print()
    with tempfile.TemporaryDirectory(prefix="mptsc-benchmark-compile-") as out:
        commands = default_commands(out, overrides=args.override)
        for name in names:
            print(f"measuring {name} (two runs) ...", file=sys.stderr, flush=True)
            m = measure_compile(commands[name], name, timeout=args.timeout,
                                echo=sys.stderr if args.show_output else None)
            results[name] = m
            _print(m, name, args.top)
            for label, r in (("first", m.first), ("second", m.second)):
                if r.returncode != 0:
                    raise CliError(f"{name}: the {label} run exited with {r.returncode}:\n{r.output_tail.strip()}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({name: m.as_dict() for name, m in results.items()}, fh, indent=1)
    return 0
