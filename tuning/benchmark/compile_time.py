"""What numba compiles on a first run of a command, and what the run costs against a second one.

:func:`measure_compile` runs a command (default: ``mptsc tune`` of the shipped default config into a
temporary folder, see :func:`default_commands`) twice in a subprocess: first with every numba cache
empty, then again with the cache the first run wrote (warm). Nothing of the user's caches is read,
written or deleted: every numba cache the run could use is *redirected* to one fresh temporary
folder, which is removed afterwards.

* ``NUMBA_CACHE_DIR`` is set to that folder. numba's first cache locator is the user-provided
  directory: with it set, the caches next to the sources (``__pycache__/*.nbi``, ``*.nbc``) are
  neither read nor written.
* The other place the project points numba at is the ray ``runtime_env`` of a cluster job
  (``tuning.search.parallel.cluster_runtime_env``: ``NUMBA_CACHE_DIR=/tmp/mptsc-numba-cache``, only with
  ``--ray-address``). A local ray instance (the default job) starts its workers as children of the
  run with the run's environment, PYTHONPATH included. The measurement's ``sitecustomize`` (below)
  sets ``NUMBA_CACHE_DIR`` again in every Python process of the run before numba is imported, so a
  worker whose environment names another folder (a runtime_env on a local ``ray start`` instance)
  still uses the fresh one. Workers on other machines of a cluster are not measured.

How compiles are recorded: a temporary folder holding a ``sitecustomize.py`` is put first on the
child's ``PYTHONPATH``; every Python process of the run (the command, ray's workers) imports it at
start. It loads this file by path (stdlib only at import) and calls :func:`_install_in_child`, which
registers an import hook; numba's ``numba.core.event`` module, once executed, gets a listener of the
``"numba:compile"`` event. numba broadcasts that event around each compile of a dispatcher for a
signature that was in neither memory nor the disk cache (a cache load is no event), nested when
compiling one function compiles a callee (not one inlined with ``inline="always"``: that one's IR
becomes part of the caller's, so its time is in the caller's). Each finished compile is one JSON line
in a file per process (written at once, so a worker that ray kills at shutdown loses nothing):
function, signature, start and end, the time of nested compiles, and the ``inline="always"`` callees
the function names (found by name in its code and globals, transitively). Processes that never
import numba (ray's helpers) record nothing and pay only the hook.

The child's stdout and stderr are read with time stamps: the longest stretch without output is
reported (a first run must not sit silent while it compiles).

A process already running with an unrelated ``sitecustomize`` on its path gets it too: ours imports
the next one found after its own folder.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import types
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "TARGET_COMPILE_SECONDS",
    "TARGET_FIRST_RUN_SECONDS",
    "TARGET_FIRST_SECOND_RATIO",
    "CompileEvent",
    "CompileMeasurement",
    "FunctionCompiles",
    "ProcessCompiles",
    "RunMeasurement",
    "aggregate",
    "compile_wall_seconds",
    "default_commands",
    "measure_compile",
    "measure_run",
    "read_events",
]

#: issue 25's targets for a first ``mptsc tune`` of the default config on a 2-core machine
TARGET_COMPILE_SECONDS = 15.0
TARGET_FIRST_RUN_SECONDS = 30.0
TARGET_FIRST_SECOND_RATIO = 2.5

#: environment of the child: the folder the per-process event files go to, the cache folder
_EVENTS_ENV = "MPTSC_COMPILE_TIME_EVENTS"
_CACHE_ENV = "MPTSC_COMPILE_TIME_CACHE"
_HOOK_MODULE = "_mptsc_compile_time_hook"

_SITECUSTOMIZE = '''\
# written by tuning.benchmark.compile_time: records numba's compile events of this process
import importlib.util as _u
import os as _os
import sys as _sys

_here = _os.path.dirname(_os.path.abspath(__file__))
_spec = _u.spec_from_file_location({module!r}, {path!r})
_mod = _u.module_from_spec(_spec)
_sys.modules[_spec.name] = _mod
_spec.loader.exec_module(_mod)
_mod._install_in_child()
_mod._chain_sitecustomize(_here)
'''


@dataclass(frozen=True)
class CompileEvent:
    """One finished compile of one function for one signature in one process (seconds)."""

    pid: int
    function: str  #: ``module.qualname``
    signature: str
    start: float  #: ``time.time()``
    end: float
    nested: float  #: seconds of compiles started inside this one
    depth: int  #: 0: not inside another compile
    cpu: float = 0.0  #: CPU seconds of the process during the compile (``time.process_time``)
    nested_cpu: float = 0.0  #: of which in nested compiles
    inlined: tuple[str, ...] = ()  #: ``inline="always"`` callees named by the function
    inlined_bytecode: int = 0  #: bytes of bytecode of the function and those callees
    failed: bool = False  #: the compile raised (numba tries again, e.g. with literal types)

    @property
    def inclusive(self) -> float:
        return self.end - self.start

    @property
    def exclusive(self) -> float:
        return max(self.inclusive - self.nested, 0.0)

    @property
    def exclusive_cpu(self) -> float:
        return max(self.cpu - self.nested_cpu, 0.0)


@dataclass(frozen=True)
class FunctionCompiles:
    """All compiles of one function in one run."""

    function: str
    signatures: tuple[str, ...]  #: distinct, in order of the first compile
    seconds: tuple[float, ...]  #: exclusive seconds per signature (all processes)
    cpu: float  #: exclusive CPU seconds, all signatures and processes (less than seconds on a loaded machine)
    compiles: int  #: compile events (a signature compiled in two processes counts twice)
    pids: tuple[int, ...]
    inclusive: float
    inlined: tuple[str, ...]
    inlined_bytecode: int

    @property
    def specialisations(self) -> int:
        return len(self.signatures)

    @property
    def total(self) -> float:
        return sum(self.seconds)


@dataclass(frozen=True)
class ProcessCompiles:
    pid: int
    role: str  #: ``"main"`` (the command's process) or ``"other"`` (a ray worker, ...)
    argv: str
    compiles: int
    seconds: float  #: exclusive seconds summed (= its top-level compiles' seconds)
    cpu: float  #: CPU seconds of those compiles


@dataclass(frozen=True)
class RunMeasurement:
    command: tuple[str, ...]
    returncode: int
    wall: float  #: seconds from start to exit of the command
    functions: tuple[FunctionCompiles, ...]  #: most seconds first
    processes: tuple[ProcessCompiles, ...]
    compile_seconds: float  #: summed over every compile of every process (exclusive)
    compile_cpu: float  #: CPU seconds of the same
    compile_wall: float  #: seconds of the run during which at least one process compiled
    longest_silence: float  #: longest stretch without output (start and exit count as output)
    output_tail: str = ""

    @property
    def compiles(self) -> int:
        return sum(f.compiles for f in self.functions)


@dataclass(frozen=True)
class CompileMeasurement:
    """The first run (every numba cache empty) and the second (the cache the first one wrote)."""

    name: str
    first: RunMeasurement
    second: RunMeasurement
    cache_dir_was: str = field(default="")  #: the fresh cache folder (removed afterwards)

    @property
    def ratio(self) -> float:
        return self.first.wall / self.second.wall if self.second.wall > 0 else float("inf")

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "ratio": self.ratio, **asdict(self)}


# --- the child side (loaded by path from the injected sitecustomize; stdlib only) ---------------


class _Recorder:
    """Writes one JSON line per finished numba compile to ``<events dir>/events-<pid>.jsonl``."""

    def __init__(self, folder: str) -> None:
        self.folder = folder
        self.local = threading.local()
        self.lock = threading.Lock()
        self.file: Any = None
        self.file_pid = 0
        self.inlined_cache: dict[int, tuple[tuple[str, ...], int]] = {}

    def _stack(self) -> list[list[Any]]:
        stack = getattr(self.local, "stack", None)
        if stack is None:
            stack = self.local.stack = []
        return stack

    def on_start(self, event: Any) -> None:
        data = event.data or {}
        func = _py_func(data.get("dispatcher"))
        name = _qualified(func, data.get("dispatcher"))
        sig = ", ".join(str(a) for a in data.get("args", ()))
        inlined, size = self._inlined(func)
        self._stack().append([time.time(), name, sig, 0.0, inlined, size, time.process_time(), 0.0])

    def on_end(self, event: Any) -> None:
        end, end_cpu = time.time(), time.process_time()
        stack = self._stack()
        if not stack:
            return
        start, name, sig, nested, inlined, size, start_cpu, nested_cpu = stack.pop()
        if stack:
            stack[-1][3] += end - start
            stack[-1][7] += end_cpu - start_cpu
        failed = getattr(event, "_exc_details", None) is not None  # numba's is_failed is inverted (0.68)
        self._write({"pid": os.getpid(), "function": name, "signature": sig, "start": start, "end": end,
                     "nested": nested, "depth": len(stack), "inlined": list(inlined),
                     "inlined_bytecode": size, "failed": failed, "cpu": end_cpu - start_cpu,
                     "nested_cpu": nested_cpu})

    def _write(self, record: dict[str, Any]) -> None:
        with self.lock:
            pid = os.getpid()
            if self.file is None or self.file_pid != pid:  # first event, or a forked child
                self.file = open(os.path.join(self.folder, f"events-{pid}.jsonl"), "a", encoding="utf-8")
                self.file_pid = pid
                self.file.write(json.dumps({"pid": pid, "argv": " ".join(sys.argv)[:300]}) + "\n")
            self.file.write(json.dumps(record) + "\n")
            self.file.flush()

    def _inlined(self, func: Any) -> tuple[tuple[str, ...], int]:
        """(``inline="always"`` callees named by *func*, transitively; bytecode bytes of *func* and them)."""
        code = getattr(func, "__code__", None)
        if code is None:
            return (), 0
        hit = self.inlined_cache.get(id(code))
        if hit is not None:
            return hit
        found: dict[str, int] = {}
        _inline_callees(func, found, set())
        own = _bytecode_size(code)
        result = (tuple(sorted(found)), own + sum(found.values()))
        self.inlined_cache[id(code)] = result
        return result


def _py_func(dispatcher: Any) -> Any:
    return getattr(dispatcher, "py_func", None)


def _qualified(func: Any, dispatcher: Any) -> str:
    if func is None:
        return repr(dispatcher)
    return f"{getattr(func, '__module__', '?')}.{getattr(func, '__qualname__', repr(func))}"


def _bytecode_size(code: types.CodeType) -> int:
    size = len(code.co_code)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            size += _bytecode_size(const)
    return size


def _names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


def _inline_callees(func: Any, found: dict[str, int], seen: set[int]) -> None:
    """Add every dispatcher with ``inline="always"`` that *func* names (a global, or an attribute of
    a global module) to *found* (qualified name -> bytecode bytes), recursing into them."""
    code = getattr(func, "__code__", None)
    if code is None or id(code) in seen:
        return
    seen.add(id(code))
    names = _names(code)
    env = getattr(func, "__globals__", {})
    candidates = []
    for name in names:
        obj = env.get(name)
        if isinstance(obj, types.ModuleType):
            candidates += [getattr(obj, other, None) for other in names]
        else:
            candidates.append(obj)
    for obj in candidates:
        options = getattr(obj, "targetoptions", None)
        callee = getattr(obj, "py_func", None)
        if not isinstance(options, dict) or callee is None or options.get("inline") != "always":
            continue
        qual = _qualified(callee, obj)
        if qual not in found:
            found[qual] = _bytecode_size(callee.__code__)
            _inline_callees(callee, found, seen)


class _AfterEventModule(importlib.abc.MetaPathFinder):
    """Import hook: registers *recorder* once ``numba.core.event`` has been executed."""

    def __init__(self, recorder: _Recorder) -> None:
        self.recorder = recorder

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != "numba.core.event":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        recorder = self.recorder

        class _Loader(importlib.abc.Loader):
            def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType | None:
                return loader.create_module(spec)

            def exec_module(self, module: types.ModuleType) -> None:
                loader.exec_module(module)
                _register(module, recorder)

        spec.loader = _Loader()
        return spec


def _register(event_module: Any, recorder: _Recorder) -> None:
    class _Listener(event_module.Listener):  # numba's class, known only here
        def on_start(self, event: Any) -> None:
            recorder.on_start(event)

        def on_end(self, event: Any) -> None:
            recorder.on_end(event)

    event_module.register("numba:compile", _Listener())


def _install_in_child() -> None:
    """Called by the injected sitecustomize of every Python process of a measured run."""
    folder = os.environ.get(_EVENTS_ENV)
    if not folder:
        return
    cache = os.environ.get(_CACHE_ENV)
    if cache:
        os.environ["NUMBA_CACHE_DIR"] = cache  # over anything the process was started with
    recorder = _Recorder(folder)
    if "numba.core.event" in sys.modules:
        _register(sys.modules["numba.core.event"], recorder)
    else:
        sys.meta_path.insert(0, _AfterEventModule(recorder))


def _chain_sitecustomize(here: str) -> None:
    """Import the ``sitecustomize`` that ours hides (the next one on ``sys.path``), if any."""
    rest = [p for p in sys.path if os.path.abspath(p or ".") != here]
    spec = importlib.machinery.PathFinder.find_spec("sitecustomize", rest)
    if spec is None or spec.loader is None:
        return
    module = importlib.util.module_from_spec(spec)
    sys.modules["sitecustomize"] = module
    spec.loader.exec_module(module)


# --- the parent side ---------------------------------------------------------------------------


def read_events(folder: str | Path) -> tuple[list[CompileEvent], dict[int, str]]:
    """The compile events of every process of a run (files ``events-<pid>.jsonl`` in *folder*), and
    each process's command line. A line cut short by a killed process is skipped."""
    events: list[CompileEvent] = []
    argv: dict[int, str] = {}
    for path in sorted(Path(folder).glob("events-*.jsonl")):
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "function" not in rec:
                argv[int(rec["pid"])] = str(rec.get("argv", ""))
                continue
            events.append(CompileEvent(
                pid=int(rec["pid"]), function=str(rec["function"]), signature=str(rec["signature"]),
                start=float(rec["start"]), end=float(rec["end"]), nested=float(rec["nested"]),
                depth=int(rec["depth"]), inlined=tuple(rec.get("inlined", ())),
                inlined_bytecode=int(rec.get("inlined_bytecode", 0)), failed=bool(rec.get("failed", False)),
                cpu=float(rec.get("cpu", 0.0)), nested_cpu=float(rec.get("nested_cpu", 0.0)),
            ))
    return events, argv


def aggregate(events: Iterable[CompileEvent]) -> list[FunctionCompiles]:
    """Per function: its distinct signatures with the exclusive seconds of each (summed over the
    processes that compiled it), the number of compiles; most seconds first."""
    by_function: dict[str, list[CompileEvent]] = defaultdict(list)
    for ev in sorted(events, key=lambda e: e.start):
        by_function[ev.function].append(ev)
    out = []
    for name, evs in by_function.items():
        seconds: dict[str, float] = {}
        for ev in evs:
            seconds[ev.signature] = seconds.get(ev.signature, 0.0) + ev.exclusive
        out.append(FunctionCompiles(
            function=name, signatures=tuple(seconds), seconds=tuple(seconds.values()),
            cpu=sum(ev.exclusive_cpu for ev in evs), compiles=len(evs),
            pids=tuple(sorted({ev.pid for ev in evs})), inclusive=sum(ev.inclusive for ev in evs),
            inlined=max((ev.inlined for ev in evs), key=len), inlined_bytecode=max(ev.inlined_bytecode for ev in evs),
        ))
    return sorted(out, key=lambda f: (-f.total, f.function))


def compile_wall_seconds(events: Iterable[CompileEvent]) -> float:
    """Seconds during which at least one process was compiling (union of the top-level compiles)."""
    spans = sorted((ev.start, ev.end) for ev in events if ev.depth == 0)
    total = 0.0
    cur_start = cur_end = None
    for start, end in spans:
        if cur_end is None or start > cur_end:
            if cur_end is not None and cur_start is not None:
                total += cur_end - cur_start
            cur_start, cur_end = start, end
        else:
            cur_end = max(cur_end, end)
    if cur_end is not None and cur_start is not None:
        total += cur_end - cur_start
    return total


def _processes(events: Sequence[CompileEvent], argv: Mapping[int, str], main_pid: int) -> list[ProcessCompiles]:
    per: dict[int, list[CompileEvent]] = defaultdict(list)
    for ev in events:
        per[ev.pid].append(ev)
    return sorted(
        (ProcessCompiles(pid=pid, role="main" if pid == main_pid else "other", argv=argv.get(pid, ""),
                         compiles=len(evs), seconds=sum(ev.exclusive for ev in evs),
                         cpu=sum(ev.exclusive_cpu for ev in evs))
         for pid, evs in per.items()),
        key=lambda p: (p.role != "main", -p.seconds),
    )


class _OutputClock:
    """Reads a pipe to its end, keeping the longest gap between two reads and the output's tail."""

    def __init__(self, stream: Any, start: float, echo: Any = None) -> None:
        self.stream = stream
        self.last = start
        self.longest = 0.0
        self.tail = b""
        self.echo = echo
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        fd = self.stream.fileno()
        while True:
            chunk = os.read(fd, 65536)
            now = time.perf_counter()
            if not chunk:
                return
            self.longest = max(self.longest, now - self.last)
            self.last = now
            self.tail = (self.tail + chunk)[-4000:]
            if self.echo is not None:
                self.echo.write(chunk.decode("utf-8", "replace"))
                self.echo.flush()

    def finish(self, end: float) -> float:
        self.thread.join()
        return max(self.longest, end - self.last)


def measure_run(command: Sequence[str], cache_dir: str | Path, *, env: Mapping[str, str] | None = None,
                cwd: str | Path | None = None, timeout: float | None = None, echo: Any = None) -> RunMeasurement:
    """Run *command* once with numba's cache in *cache_dir* (every process of the run), recording
    its compiles. *env*: the child's environment (default this process's); *echo*: a text stream the
    child's output is copied to (default: kept, only its tail is returned)."""
    with tempfile.TemporaryDirectory(prefix="mptsc-compile-events-") as events_dir:
        hook_dir = os.path.join(events_dir, "site")
        os.mkdir(hook_dir)
        Path(hook_dir, "sitecustomize.py").write_text(
            _SITECUSTOMIZE.format(module=_HOOK_MODULE, path=os.path.abspath(__file__)), encoding="utf-8")
        child_env = dict(os.environ if env is None else env)
        child_env["NUMBA_CACHE_DIR"] = str(cache_dir)
        child_env[_CACHE_ENV] = str(cache_dir)
        child_env[_EVENTS_ENV] = events_dir
        child_env["PYTHONPATH"] = os.pathsep.join(p for p in (hook_dir, child_env.get("PYTHONPATH", "")) if p)
        child_env.setdefault("PYTHONUNBUFFERED", "1")
        start = time.perf_counter()
        proc = subprocess.Popen(list(command), env=child_env, cwd=cwd, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        clock = _OutputClock(proc.stdout, start, echo)
        try:
            returncode = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            returncode = proc.wait()
        end = time.perf_counter()
        silence = clock.finish(end)
        assert proc.stdout is not None
        proc.stdout.close()
        events, argv = read_events(events_dir)
    return RunMeasurement(
        command=tuple(command), returncode=returncode, wall=end - start, functions=tuple(aggregate(events)),
        processes=tuple(_processes(events, argv, proc.pid)),
        compile_seconds=sum(ev.exclusive for ev in events), compile_cpu=sum(ev.exclusive_cpu for ev in events),
        compile_wall=compile_wall_seconds(events),
        longest_silence=silence, output_tail=clock.tail.decode("utf-8", "replace"),
    )


def default_commands(out_dir: str | Path, *, overrides: Sequence[str] = ()) -> dict[str, list[str]]:
    """The default measured commands: ``mptsc tune`` and ``mptsc simulate`` of the shipped default
    config (the CLI's own default, so no config is named here), writing below *out_dir*; each
    *overrides* item ``KEY=VALUE`` goes to ``mptsc tune --override``."""
    mptsc = [sys.executable, "-m", "mptsc"]
    tune = [*mptsc, "tune", "--out", str(Path(out_dir, "tune")), "--force"]
    for item in overrides:
        tune += ["--override", item]
    return {"tune": tune, "simulate": [*mptsc, "simulate", "--out", str(Path(out_dir, "simulate"))]}


def measure_compile(command: Sequence[str], name: str = "", *, env: Mapping[str, str] | None = None,
                    cwd: str | Path | None = None, timeout: float | None = None, echo: Any = None,
                    cache_dir: str | Path | None = None) -> CompileMeasurement:
    """Run *command* twice: first with every numba cache empty (a fresh folder, see the module
    docstring), then with the cache the first run wrote. *cache_dir*: an empty folder to use (kept);
    default a temporary one, removed afterwards."""
    made = cache_dir is None
    folder = Path(tempfile.mkdtemp(prefix="mptsc-numba-cache-")) if cache_dir is None else Path(cache_dir)
    if any(folder.iterdir()):
        raise ValueError(f"numba cache folder {folder} is not empty: the first run would not be a first run")
    try:
        first = measure_run(command, folder, env=env, cwd=cwd, timeout=timeout, echo=echo)
        second = measure_run(command, folder, env=env, cwd=cwd, timeout=timeout, echo=echo)
    finally:
        if made:
            with contextlib.suppress(OSError):
                shutil.rmtree(folder)
    return CompileMeasurement(name=name or " ".join(command), first=first, second=second, cache_dir_was=str(folder))
