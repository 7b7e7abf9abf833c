"""Ray evaluation: same front for 1 and 2 workers, a killed worker is retried (not penalised; the
dying worker comes from an injected evaluator, no hook in the library), and a real two-node
cluster joined through --ray-address."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from tests.tuning.tune_helpers import REPO, env, front_of, mptsc, rows_of, write_config
from tuning.search.callback import Callback
from tuning.search.parallel import evaluate_chunk

pytestmark = pytest.mark.ray

OVERRIDES = {"algorithm.pop_size": 8, "algorithm.n_gen": 2, "parallel.chunk_size": 3,
             "robustness.enabled": False}


@pytest.fixture(scope="module")
def serial_reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    cfg = write_config(d / "c.toml", **OVERRIDES)
    r = mptsc("tune", cfg, "--out", d / "run", "--serial", "--quiet")
    assert r.returncode == 0, r.stderr
    return cfg, d / "run"


def _same(a, b):
    assert rows_of(a) == rows_of(b)
    assert sorted(front_of(a)[0]) == sorted(front_of(b)[0])


@pytest.mark.slow
def test_one_and_two_workers_give_the_serial_front(serial_reference, tmp_path):
    cfg, ref = serial_reference
    for workers, chunk in ((1, 3), (2, 5)):
        out = tmp_path / f"w{workers}"
        r = mptsc("tune", cfg, "--out", out, "--workers", workers, "--chunk-size", chunk, "--quiet")
        assert r.returncode == 0, r.stderr
        _same(out, ref)


def dying_chunk_fn(flag: str, forever: bool = False):
    """A ray task function for :class:`RayEvaluator` (``chunk_fn``) whose worker process dies
    (``os._exit``) while *flag* exists (removing it first unless *forever*: one death per flag
    file), else the real :func:`tuning.search.parallel.evaluate_chunk`. Nested, so ray ships it
    by value; ``evaluate_chunk`` is imported by the workers (PYTHONPATH holds the repo)."""

    def chunk(cfg, key, candidates, which, pert):
        if os.path.exists(flag):
            if forever:
                os._exit(17)
            try:
                os.remove(flag)
            except FileNotFoundError:
                pass
            else:
                os._exit(17)
        return evaluate_chunk(cfg, key, candidates, which, pert)

    return chunk


class ArmAfterGeneration(Callback):
    """Creates *flag* once generation *gen* is recorded (every later chunk's worker dies)."""

    def __init__(self, flag: str, gen: int) -> None:
        super().__init__()
        self.flag, self.gen = flag, gen

    def on_generation(self, gen, n_evals, hypervolume, front_size):
        if gen == self.gen:
            open(self.flag, "w").write("1")


#: tuning.tune on local ray with an injected RayEvaluator whose workers die on the flag file;
#: exit code 3 (as ``mptsc tune``) if the run stopped on an InfrastructureError
CRASH_SCRIPT = """
import sys
import tuning
from tests.tuning.search.test_parallel_ray import ArmAfterGeneration, dying_chunk_fn
from tuning.errors import InfrastructureError
from tuning.search.api import resolve_config
from tuning.search.config import config_sha256
from tuning.search.parallel import RayEvaluator, start_ray, stop_ray
cfg_path, out, flag, workers, mode = sys.argv[1:6]
cfg = resolve_config(cfg_path, workers=int(workers))
start_ray(cfg.parallel.workers, "")
try:
    ev = RayEvaluator(cfg, config_sha256(cfg), cfg.parallel.chunk_size, cfg.parallel.max_retries,
                      chunk_fn=dying_chunk_fn(flag, forever=mode == "forever"))
    arm = ArmAfterGeneration(flag, 0) if mode == "forever" else None
    try:
        tuning.tune(cfg, out, evaluator=ev, callback=arm)
    except InfrastructureError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(3)
finally:
    stop_ray()
"""


def _crash_run(cfg, out, flag, workers, mode):
    return subprocess.run([sys.executable, "-c", CRASH_SCRIPT, str(cfg), str(out), str(flag), str(workers), mode],
                          cwd=REPO, env=env(), capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_worker_killed_mid_chunk_is_retried_and_recorded(serial_reference, tmp_path):
    cfg, ref = serial_reference
    flag = tmp_path / "crash"
    flag.write_text("1")
    out = tmp_path / "run"
    r = _crash_run(cfg, out, flag, 2, "once")
    assert r.returncode == 0, r.stderr
    assert not flag.exists()  # a worker died on it
    statuses = [row[5] for row in rows_of(out)]
    assert statuses.count("RETRIED") >= 1 and "CANDIDATE_FAULT" not in statuses
    # same values as the serial run: the crash became a retry, not a penalty
    assert [r_[:5] for r_ in rows_of(out)] == [r_[:5] for r_ in rows_of(ref)]


@pytest.mark.slow
def test_persistent_infrastructure_fault_stops_the_run_resumably(serial_reference, tmp_path):
    cfg, ref = serial_reference
    flag = tmp_path / "crash"
    out = tmp_path / "run"
    # after generation 0 every attempt of every chunk dies -> InfrastructureError after the retries
    r = _crash_run(cfg, out, flag, 1, "forever")
    assert r.returncode == 3, r.stderr
    assert "failed" in r.stderr and "InfrastructureError" not in r.stdout
    rows = rows_of(out)
    assert 0 < len(rows) < len(rows_of(ref))  # generation 0 was committed, the rest was not
    assert all(row[5] != "CANDIDATE_FAULT" for row in rows)
    r = mptsc("tune", cfg, "--out", out, "--resume", "--serial", "--quiet")
    assert r.returncode == 0, r.stderr
    _same(out, ref)


TWO_NODE = r'''
import subprocess, sys, json
from ray.cluster_utils import Cluster
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
cluster.add_node(num_cpus=1)
cluster.wait_for_nodes()
try:
    r = subprocess.run([sys.executable, "-m", "mptsc", "tune", sys.argv[1], "--out", sys.argv[2],
                        "--ray-address", cluster.address, "--quiet"], capture_output=True, text=True)
    print(json.dumps({"rc": r.returncode, "err": r.stderr[-2000:], "address": cluster.address}))
finally:
    cluster.shutdown()
'''


@pytest.mark.slow
def test_two_node_cluster_via_ray_address(serial_reference, tmp_path):
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs root, unshare and ip for a private loopback-only network namespace")
    cfg, ref = serial_reference
    script = tmp_path / "two_node.py"
    script.write_text(TWO_NODE)
    out = tmp_path / "run"
    cmd = f"ip link set lo up && {sys.executable} {script} {cfg} {out}"
    r = subprocess.run(["unshare", "-n", "sh", "-c", cmd], cwd=REPO, env=env(), capture_output=True,
                       text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    import json

    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["rc"] == 0, result["err"]
    _same(out, ref)
    workers = {row for row in __import__("sqlite3").connect(out / "evaluations.sqlite").execute(
        "SELECT DISTINCT worker FROM evaluations")}
    assert len(workers) >= 2  # both nodes' workers evaluated chunks


#: Runs as PID 1's child of a private PID + network namespace (loopback only): a head and a
#: worker node as separate ``ray start`` processes, the worker node in its own mount namespace
#: where the project's folders (the repository and wherever a plain ``import mptsc`` would
#: find an installed copy) are hidden under empty tmpfs mounts, so its Python path lacks the
#: project; then ``mptsc tune --ray-address`` from the repository. Leaving the PID namespace
#: ends every ray process it started.
RAY_START_CLUSTER = r'''
import json, os, subprocess, sys, tempfile, time
repo, cfg, out = sys.argv[1:4]
ray = os.path.join(os.path.dirname(sys.executable), "ray")
plain = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
plain["RAY_USAGE_STATS_ENABLED"] = "0"
tmp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
address = "127.0.0.1:6399"
installed = subprocess.run([sys.executable, "-c",
                            "import mptsc, os; print(os.path.dirname(os.path.dirname(mptsc.__file__)))"],
                           env=plain, cwd="/", capture_output=True, text=True).stdout.strip()
hidden = sorted({repo, installed} - {""})
run = lambda *a, **k: subprocess.run(*a, capture_output=True, text=True, cwd="/", **k)
head = run([ray, "start", "--head", "--node-ip-address=127.0.0.1", "--port=6399", "--num-cpus=1",
            "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={tmp}"], env=plain)
if head.returncode:
    print(json.dumps({"stage": "head", "err": head.stderr[-2000:]})); sys.exit(0)
mounts = " && ".join(f"mount -t tmpfs none {d}" for d in hidden)
check = f"! {sys.executable} -c 'import tuning' 2>/dev/null"
worker_cmd = (f"{mounts} && {check} && exec {ray} start --address={address} --node-ip-address=127.0.0.1 "
              f"--num-cpus=1 --disable-usage-stats")
worker = run(["unshare", "-m", "sh", "-c", worker_cmd], env=plain)
if worker.returncode:
    print(json.dumps({"stage": "worker", "rc": worker.returncode, "err": worker.stderr[-2000:]})); sys.exit(0)
poll = ("import ray, time, sys; ray.init(address=sys.argv[1], logging_level='ERROR');"
        "t = time.time()\n"
        "while sum(n['Alive'] for n in ray.nodes()) < 2 and time.time() - t < 120: time.sleep(0.5)\n"
        "print(sum(n['Alive'] for n in ray.nodes()))")
nodes = run([sys.executable, "-c", poll, address], env=plain)
r = subprocess.run([sys.executable, "-m", "mptsc", "tune", cfg, "--out", out, "--ray-address", address, "--quiet"],
                   cwd=repo, capture_output=True, text=True)
print(json.dumps({"stage": "tune", "rc": r.returncode, "err": r.stderr[-3000:], "nodes": nodes.stdout.strip(),
                  "hidden": hidden}))
'''


@pytest.mark.slow
def test_ray_start_cluster_without_the_project_on_the_worker_node(serial_reference, tmp_path):
    """A cluster of separate ``ray start`` processes whose worker node cannot import our
    packages: the job ships them through the runtime_env and reaches the local run's archive."""
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs root, unshare and ip for private PID, mount and network namespaces")
    import json
    import sqlite3

    cfg, ref = serial_reference
    script = tmp_path / "ray_start_cluster.py"
    script.write_text(RAY_START_CLUSTER)
    out = tmp_path / "run"
    cmd = f"ip link set lo up && {sys.executable} {script} {REPO} {cfg} {out}"
    r = subprocess.run(["unshare", "--net", "--pid", "--fork", "--mount-proc", "sh", "-c", cmd], cwd=REPO,
                       env=env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["stage"] == "tune", result
    assert result["nodes"] == "2", result
    assert result["rc"] == 0, result["err"]
    _same(out, ref)
    con = sqlite3.connect(out / "evaluations.sqlite")
    workers = {row[0] for row in con.execute("SELECT DISTINCT worker FROM evaluations")}
    con.close()
    assert len(workers) >= 2  # both nodes evaluated chunks, the project-less one included


@pytest.mark.slow
def test_tune_from_python_evaluates_on_ray_like_the_cli(serial_reference, tmp_path):
    """[parallel] backend = "ray" (the default): tuning.tune starts ray as mptsc tune does."""
    import json
    import sqlite3

    cfg, ref = serial_reference
    out = tmp_path / "run"
    code = ("import json, os, sys, tuning; r = tuning.tune(sys.argv[1], sys.argv[2], workers=2); "
            "print(json.dumps({'pid': os.getpid(), 'n': len(r.ids)}))")
    r = subprocess.run([sys.executable, "-c", code, str(cfg), str(out)], cwd=REPO, env=env(), capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout.strip().splitlines()[-1])
    _same(out, ref)
    assert info["n"] == len(rows_of(ref))
    con = sqlite3.connect(out / "evaluations.sqlite")
    pids = {row[0].rsplit(":", 1)[1] for row in con.execute("SELECT DISTINCT worker FROM evaluations")}
    con.close()
    assert str(info["pid"]) not in pids and pids  # evaluated by ray workers, not in the driver
