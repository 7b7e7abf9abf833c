"""tuning.benchmark.compile_time: what it records of a first and a second run, and how it adds up.

The subprocess test compiles tiny njit functions (a caller, a nested callee, an ``inline="always"``
helper, two signatures) in a command and in a child process the command starts with its own
``NUMBA_CACHE_DIR`` (as a ray worker would be); no timing is asserted, only what was compiled where.
The aggregation tests feed made-up events.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tuning.benchmark import compile_time as ct
from tuning.benchmark.compile_time import (
    CompileEvent,
    aggregate,
    compile_wall_seconds,
    measure_compile,
    read_events,
)

_KERNELS = """\
from numba import njit


@njit(inline="always", cache=True)
def square(x):
    return x * x


@njit(cache=True)
def callee(x):
    return x + 1


@njit(cache=True)
def caller(x):
    return callee(square(x))
"""

_MAIN = """\
import os
import subprocess
import sys

from kernels import caller

print("main", caller(2), caller(2.5), flush=True)
env = dict(os.environ, NUMBA_CACHE_DIR=sys.argv[1])  # a place of its own, as ray's runtime_env gives
subprocess.run([sys.executable, "worker.py"], env=env, check=True)
"""

_WORKER = """\
from numba import njit


@njit(cache=True)
def in_worker(x):
    return 2 * x


print("worker", in_worker(3), flush=True)
"""


@pytest.mark.slow  # four Python processes importing numba: 14 s on the loaded 2-core machine (8 s CPU)
def test_first_run_records_every_compile_in_every_process_second_run_none(tmp_path: Path) -> None:
    for name, text in (("kernels.py", _KERNELS), ("main.py", _MAIN), ("worker.py", _WORKER)):
        (tmp_path / name).write_text(text, encoding="utf-8")
    elsewhere = tmp_path / "worker-cache"
    m = measure_compile([sys.executable, "main.py", str(elsewhere)], "tiny", cwd=tmp_path, timeout=300)

    first, second = m.first, m.second
    assert first.returncode == 0, first.output_tail
    assert "main 5 7.25" in first.output_tail and "worker 6" in first.output_tail
    by_name = {f.function: f for f in first.functions}
    assert set(by_name) == {"kernels.caller", "kernels.callee", "__main__.in_worker"}, sorted(by_name)
    caller, callee = by_name["kernels.caller"], by_name["kernels.callee"]
    assert caller.signatures == ("int64", "float64") and caller.compiles == 2
    assert callee.signatures == ("int64", "float64")
    assert by_name["__main__.in_worker"].signatures == ("int64",)
    # the inline="always" helper has no compile of its own; the caller names it
    assert caller.inlined == ("kernels.square",) and callee.inlined == ()
    # exclusive seconds: the callee's compiles ran inside the caller's, and are not counted twice
    assert caller.total < caller.inclusive
    assert caller.total + callee.total == pytest.approx(caller.inclusive, rel=1e-9, abs=1e-9)
    assert first.compile_seconds == pytest.approx(sum(f.total for f in first.functions), abs=1e-9)
    assert 0 < first.compile_wall <= first.wall
    # two processes: the command and the child it started (its NUMBA_CACHE_DIR redirected as well)
    roles = sorted(p.role for p in first.processes)
    assert roles == ["main", "other"]
    worker = next(p for p in first.processes if p.role == "other")
    assert "worker.py" in worker.argv and worker.compiles == 1
    assert by_name["__main__.in_worker"].pids == (worker.pid,)

    # the second run loads everything from the cache the first one wrote: nothing compiles
    assert second.returncode == 0, second.output_tail
    assert second.functions == () and second.compile_seconds == 0
    assert m.ratio == pytest.approx(first.wall / second.wall)
    # the caches the processes would have used are untouched; the measurement's own is gone
    assert not list(tmp_path.rglob("*.nbi")) and not elsewhere.exists()
    assert not Path(m.cache_dir_was).exists()
    json.dumps(m.as_dict())  # the CLI's --json


def _event(pid: int, function: str, start: float, end: float, nested: float = 0.0, depth: int = 0,
           signature: str = "int64") -> CompileEvent:
    return CompileEvent(pid=pid, function=function, signature=signature, start=start, end=end, nested=nested,
                        depth=depth)


def test_aggregate_sums_exclusive_seconds_per_signature_over_processes() -> None:
    events = [
        _event(1, "m.outer", 0.0, 10.0, nested=4.0),
        _event(1, "m.inner", 2.0, 6.0, depth=1),
        _event(2, "m.outer", 1.0, 9.0, nested=3.0),  # the same signature in a second process
        _event(2, "m.inner", 3.0, 6.0, depth=1),
        _event(2, "m.outer", 12.0, 13.0, signature="float64"),
    ]
    funcs = aggregate(events)
    assert [f.function for f in funcs] == ["m.outer", "m.inner"]
    outer, inner = funcs
    assert outer.signatures == ("int64", "float64") and outer.seconds == pytest.approx((11.0, 1.0))
    assert outer.compiles == 3 and outer.pids == (1, 2) and outer.inclusive == pytest.approx(19.0)
    assert inner.specialisations == 1 and inner.total == pytest.approx(7.0)
    # wall time with a process compiling: [0, 10] and [12, 13] (nested and overlapping spans once)
    assert compile_wall_seconds(events) == pytest.approx(11.0)


def test_read_events_skips_a_line_cut_short(tmp_path: Path) -> None:
    rec = {"pid": 7, "function": "m.f", "signature": "int64", "start": 1.0, "end": 3.0, "nested": 0.5,
           "depth": 0, "inlined": ["m.g"], "inlined_bytecode": 40, "failed": False, "cpu": 1.5, "nested_cpu": 0.5}
    lines = [json.dumps({"pid": 7, "argv": "w.py"}), json.dumps(rec), json.dumps(rec)[:30]]
    (tmp_path / "events-7.jsonl").write_text("\n".join(lines), encoding="utf-8")
    events, argv = read_events(tmp_path)
    assert argv == {7: "w.py"}
    assert len(events) == 1
    ev = events[0]
    assert ev.exclusive == pytest.approx(1.5) and ev.exclusive_cpu == pytest.approx(1.0) and ev.inlined == ("m.g",)


def test_the_child_side_imports_only_the_stdlib() -> None:
    # the injected sitecustomize loads the module by path in every process of a run: no package of ours
    source = Path(ct.__file__).read_text(encoding="utf-8")
    imports = [line for line in source.splitlines() if line.startswith(("import ", "from "))]
    ours = [line for line in imports if line.split()[1].split(".")[0] in ("mptsc", "plant_models", "tuning", "hil")]
    assert ours == [], ours
    assert ct._SITECUSTOMIZE.count("_install_in_child()") == 1
