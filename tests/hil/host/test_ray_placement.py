"""Placement of a campaign's bench actors (issue 30, item 1): on a local two-node ray cluster
(``ray.cluster_utils.Cluster``: a head and a second node joined to it, as the tuning side's
cluster test starts them) whose nodes offer ``bench:rig-a`` and ``bench:rig-b``, a bench with
``node`` has its actor on the node offering ``bench:<node>`` and a bench without ``node`` on the
driver's node; a bench naming a resource no node offers stops the campaign before any actor or
experiment with one line naming bench and resource; a bad or misplaced ``node`` is a config error
naming the field. The benches sit on python-can's ``virtual`` bus with nobody answering: placement
needs no bench, only the actors."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from hil.config.campaign import load_campaign
from hil.errors import BenchUnreachable
from hil.host.campaign import Campaign, make_evaluator
from tests.hil.hil_helpers import REPO, write_campaign

NODES = {"head": "rig-a", "second": "rig-b"}


def _bench(name: str, node: object = None, **more: object) -> dict:
    b: dict = {"name": name, "interface": "virtual", "channel": f"placement-{name}", **more}
    return b if node is None else {**b, "node": node}


@pytest.fixture(scope="module")
def two_nodes() -> Iterator[dict[str, str]]:
    """A head offering ``bench:rig-a`` and a second node offering ``bench:rig-b``, this process
    their driver; yields {resource suffix: ray node id}. Both nodes are shut down afterwards."""
    import ray
    from ray.cluster_utils import Cluster

    if ray.is_initialized():  # left by an earlier test file on this xdist worker: this file is the driver here
        ray.shutdown()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
        mp.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p))
        cluster = Cluster(initialize_head=True, head_node_args={
            "num_cpus": 1, "include_dashboard": False, "resources": {f"bench:{NODES['head']}": 1}})
        try:
            cluster.add_node(num_cpus=1, resources={f"bench:{NODES['second']}": 1})
            cluster.wait_for_nodes(timeout=120)
            # the nodes' own address, not 127.0.0.1: ray.init turns a loopback address into this
            # machine's address, where a cluster started on loopback does not listen
            ray.init(address=cluster.address, log_to_driver=False, configure_logging=False, logging_level="ERROR")
            try:
                ids = {}
                for n in ray.nodes():
                    for suffix in NODES.values():
                        if n["Alive"] and f"bench:{suffix}" in n["Resources"]:
                            ids[suffix] = n["NodeID"]
                assert set(ids) == set(NODES.values()) and len(set(ids.values())) == 2, ray.nodes()
                yield ids
            finally:
                ray.shutdown()
        finally:
            cluster.shutdown()


@pytest.mark.ray
@pytest.mark.slow
def test_bench_actors_run_on_their_node_and_the_rest_on_the_drivers(two_nodes, tmp_path: Path) -> None:
    import ray

    camp = write_campaign(tmp_path, [_bench("plain"), _bench("on-a", "rig-a"), _bench("on-b", "rig-b"),
                                     _bench("also-plain")], backend="ray")
    driver = ray.get_runtime_context().get_node_id()
    ev = make_evaluator(camp)
    try:
        # a generous bound instead of a hang if an actor were never placed (a failure, not a timing check)
        ray.get([a.node_info.remote() for a in ev.pool.actors], timeout=120)
        where = dict(zip(ev.pool.names, ev.pool.node_info(), strict=True))
    finally:
        ev.close()
    assert where["on-a"]["node_id"] == two_nodes["rig-a"]
    assert where["on-b"]["node_id"] == two_nodes["rig-b"]
    assert where["plain"]["node_id"] == driver and where["also-plain"]["node_id"] == driver
    assert all(w["host"] for w in where.values())


@pytest.mark.ray
@pytest.mark.slow
def test_a_resource_nobody_offers_fails_before_any_actor(two_nodes, tmp_path: Path) -> None:
    camp = write_campaign(tmp_path, [_bench("on-a", "rig-a"), _bench("lost", "rig-z")], backend="ray")
    with pytest.raises(BenchUnreachable) as info:
        make_evaluator(camp)
    msg = str(info.value)
    assert msg == ("bench lost: no ray node offers the resource bench:rig-z (on the bench's PC: ray start "
                   "--address HEAD:PORT --resources '{\"bench:rig-z\": 1}')")


@pytest.mark.ray
@pytest.mark.slow
def test_bench_tune_stops_with_one_line_before_writing(tmp_path: Path) -> None:
    """``mptsc bench tune`` on its private local ray (no bench resources): exit 1, one line, no run
    directory."""
    camp = write_campaign(tmp_path, [_bench("plain"), _bench("rig", "rig-c")], backend="ray")
    out = tmp_path / "run"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0",
           "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
    r = subprocess.run([sys.executable, "-m", "mptsc", "bench", "tune", str(camp), "--out", str(out), "--quiet"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: bench rig: no ray node offers the resource bench:rig-c (on the bench's PC: ray start --address "
        "HEAD:PORT --resources '{\"bench:rig-c\": 1}')"], r.stderr
    assert not out.exists()


@pytest.mark.parametrize("node, why", [
    ("", "expected the name of the ray resource bench:<node>"),
    ("rig a", "got 'rig a'"),
    ("-rig", "starting with a letter or digit"),
    (7, "Input should be a valid string"),
])
def test_bad_node_names_the_field(tmp_path: Path, node: object, why: str) -> None:
    camp = write_campaign(tmp_path, [_bench("a"), _bench("b", node)], backend="ray")
    with pytest.raises(ValueError, match=r"hil\.benches\.1\.node: .*" + why.replace("(", r"\(")) as info:
        load_campaign(camp)
    assert "\n" not in str(info.value)


def test_node_under_the_threads_backend_is_an_error(tmp_path: Path) -> None:
    camp = write_campaign(tmp_path, [_bench("a"), _bench("b", "rig-b")], backend="threads")
    with pytest.raises(ValueError, match=r'hil\.benches\.1 \(b\)\.node: .* backend = "threads" runs every bench'):
        load_campaign(camp)


@pytest.mark.parametrize("backend", ["ray", "threads"])
def test_node_on_an_xcp_bench_is_an_error(tmp_path: Path, backend: str) -> None:
    camp = write_campaign(tmp_path, [{"name": "x", "protocol": "xcp", "a2l": "bench.a2l", "transport": "udp",
                                      "node": "rig-x"}], backend=backend)
    with pytest.raises(ValueError, match=r"hil\.benches\.0 \(x\)\.node: an XCP bench runs with backend"):
        load_campaign(camp)


def test_a_campaign_built_from_objects_is_checked_too(tmp_path: Path) -> None:
    """make_evaluator checks a Campaign whose [hil] never went through the config file."""
    from hil.config.campaign import HilConfig

    tcfg, hil = load_campaign(write_campaign(tmp_path, [_bench("a")], backend="threads"))
    hil = HilConfig.model_validate({**hil.model_dump(), "benches": [_bench("a", "rig-a")]})
    with pytest.raises(ValueError, match=r"hil\.benches\.0 \(a\)\.node: "):
        make_evaluator(Campaign(tcfg, hil))
