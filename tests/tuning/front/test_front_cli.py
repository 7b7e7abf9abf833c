"""``mptsc front ...`` on real run directories made by the tuner."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.tuning.tune_helpers import env, mptsc, write_config
from tuning.front.run_reader import RunReader
from tuning.pareto import dominates

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("front")
    cfg = write_config(base / "tiny.toml", **{"algorithm.pop_size": 10, "algorithm.n_gen": 3,
                                              "parallel.backend": "serial",
                                              "robustness.enabled": False})
    out = base / "run"
    done = mptsc("tune", cfg, "--out", out, "--quiet", "--serial")
    assert done.returncode == 0, done.stderr
    return out


def test_show_json_equals_the_archive_front(run_dir):
    done = mptsc("front", "show", run_dir, "--json", "--sort", "overshoot_pct")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    front_csv = (run_dir / "front.csv").read_text().splitlines()[1:]
    assert sorted(r["id"] for r in doc["front"]) == sorted(line.split(",")[0] for line in front_csv)
    F = np.array([[r["rise_time_s"], r["settling_time_s"], r["overshoot_pct"]] for r in doc["front"]])
    assert not dominates(F, F).any()
    assert [r["overshoot_pct"] for r in doc["front"]] == sorted(r["overshoot_pct"] for r in doc["front"])
    assert sum(r["knee"] for r in doc["front"]) == 1 and doc["hypervolume"] > 0


def test_pick_round_trips_into_seed_params_and_simulate(run_dir, tmp_path):
    params = tmp_path / "knee.toml"
    assert mptsc("front", "pick", run_dir, "--knee", "--out", params).returncode == 0
    import tomllib

    picks = {}
    for name, weights in (("fast", "1,0,0"), ("calm", "0,0,1")):
        path = tmp_path / f"{name}.toml"
        assert mptsc("front", "pick", run_dir, "--weights", weights, "--out", path).returncode == 0
        picks[name] = tomllib.loads(path.read_text())["provenance"]
    doc = json.loads(mptsc("front", "show", run_dir, "--json").stdout)
    on_front = {r["id"] for r in doc["front"]}
    assert {picks["fast"]["id"], picks["calm"]["id"]} <= on_front
    # weighting rise time picks a faster member than weighting overshoot, and vice versa
    assert picks["fast"]["rise_time_s"] <= picks["calm"]["rise_time_s"]
    assert picks["fast"]["overshoot_pct"] >= picks["calm"]["overshoot_pct"]
    # the picked file seeds a new tuning run: its candidate is evaluated in generation 0
    seeded = tmp_path / "seeded"
    cfg = write_config(tmp_path / "c.toml", **{"algorithm.pop_size": 6, "algorithm.n_gen": 1,
                                               "robustness.enabled": False})
    done = mptsc("tune", cfg, "--out", seeded, "--quiet", "--serial", "--seed-params", params)
    assert done.returncode == 0, done.stderr
    knee = tomllib.loads(params.read_text())
    archived = RunReader(seeded).archive()
    assert np.allclose(archived.P[0], [knee["params"][n] for n in archived.var_names])
    sim = mptsc("simulate", cfg, "--params", params, "--out", tmp_path / "sim")
    assert sim.returncode == 0, sim.stderr


def test_pick_by_id_and_bad_rules(run_dir, tmp_path):
    reader = RunReader(run_dir)
    some = reader.archive().ids[3]
    assert mptsc("front", "pick", run_dir, "--id", some, "--out", tmp_path / "p.toml").returncode == 0
    assert f'id = "{some}"' in (tmp_path / "p.toml").read_text()
    bad = mptsc("front", "pick", run_dir, "--id", "g99-i0", "--out", tmp_path / "q.toml")
    assert bad.returncode == 1 and "error: --id:" in bad.stderr
    bad = mptsc("front", "pick", run_dir, "--weights", "1,x,2", "--out", tmp_path / "q.toml")
    assert "error: --weights" in bad.stderr
    bad = mptsc("front", "show", tmp_path)
    assert "error: RUN:" in bad.stderr


def test_plot_data_equals_the_archive(run_dir, tmp_path):
    from tuning.front.plots import plot_objectives, plot_step_responses

    reader = RunReader(run_dir)
    archive = reader.archive()
    fig = plot_objectives(archive, tmp_path / "o.png")
    drawn = np.vstack([c.get_offsets() for c in fig.axes[0].collections[:2]])  # infeasible, feasible
    np.testing.assert_array_equal(np.sort(drawn, axis=0), np.sort(archive.F[:, :2], axis=0))
    front_csv = {line.split(",")[0] for line in (run_dir / "front.csv").read_text().splitlines()[1:]}
    assert set(fig.axes[0].collections[2].get_gid().split(",")) == front_csv
    member = sorted(front_csv)[0]
    fig = plot_step_responses(reader, [member], tmp_path / "s.png")
    n_scenarios = len(reader.scenario_names())
    u_first = fig.axes[n_scenarios].get_lines()[0]  # row 2 (u) of column 1 (axes are row-major)
    with np.load(run_dir / "traces" / f"{member}.npz", allow_pickle=False) as raw:
        np.testing.assert_array_equal(u_first.get_ydata(), raw["u_0"])
    done = mptsc("front", "plot", run_dir, "--out", tmp_path / "plots")
    assert done.returncode == 0, done.stderr
    assert all((tmp_path / "plots" / f"{n}.png").stat().st_size > 5000
               for n in ("objectives", "parallel_coordinates", "step_responses", "hypervolume"))


def test_compare_a_run_with_itself_and_with_another(run_dir, tmp_path):
    done = mptsc("front", "compare", run_dir, run_dir, "--json", "--out", tmp_path / "c.png")
    doc = json.loads(done.stdout)
    values = list(doc["hypervolume"].values())
    assert values[0] == values[1]
    assert all(v == 0.0 for k, v in doc.items() if k.startswith("share_of"))


def test_verify_on_the_simulator(run_dir):
    member = json.loads(mptsc("front", "show", run_dir, "--json").stdout)["knee"]
    done = mptsc("front", "verify", run_dir, "--id", member, "--repeats", "2", "--json")
    assert done.returncode == 0, done.stderr
    table = {r["objective"]: r for r in json.loads(done.stdout)["table"]}
    # the linear benchmark is noise-free: re-runs reproduce the tuning-time objectives
    assert table["rise_time_s"]["mean"] == pytest.approx(table["rise_time_s"]["tuned"])


def test_show_on_a_run_still_being_written(tmp_path):
    # far more generations than the test waits for: the run is killed once read twice
    cfg = write_config(tmp_path / "long.toml", **{"algorithm.pop_size": 12, "algorithm.n_gen": 5000,
                                                  "robustness.enabled": False})
    out = tmp_path / "live"
    proc = subprocess.Popen([sys.executable, "-m", "mptsc", "tune", str(cfg), "--out", str(out),
                             "--quiet", "--serial"], env=env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        seen = []
        while time.time() < deadline and len(set(seen)) < 2:
            if (out / "evaluations.sqlite").exists() and (out / "config.toml").exists():
                done = mptsc("front", "show", out, "--json")
                if done.returncode == 0:
                    seen.append(json.loads(done.stdout)["n_evaluations"])
            time.sleep(0.5)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.poll() else "finished early"
        assert len(set(seen)) >= 2 and seen == sorted(seen)
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.browser
def test_report_of_a_real_run_in_headless_chromium(run_dir, tmp_path):
    from tests.browser import chromium_page, click_scatter_point
    from tuning.front.report import decimation_indices

    html = tmp_path / "report.html"
    done = mptsc("front", "report", run_dir, "--out", html)
    assert done.returncode == 0, done.stderr
    reader = RunReader(run_dir)
    archive = reader.archive()
    front = archive.front_indices()
    with chromium_page() as page:
        page.goto(html.as_uri())
        page.wait_for_function("window.mptscReport !== undefined")
        plotted = page.evaluate("() => { const gd = document.getElementById('pair-0-1');"
                                " return {ids: gd.data[0].customdata, x: gd.data[0].x, y: gd.data[0].y}; }")
        assert sorted(plotted["ids"]) == sorted(archive.ids[i] for i in front)
        for cid, x, y in zip(plotted["ids"], plotted["x"], plotted["y"], strict=True):
            k = archive.ids.index(cid)
            assert (x, y) == (archive.F[k, 0], archive.F[k, 1])
        target = len(plotted["ids"]) // 2
        click_scatter_point(page, "pair-0-1", target)
        chosen = plotted["ids"][target]
        page.wait_for_function(f"document.getElementById('selected-id').textContent === '{chosen}'")
        shown = page.evaluate("() => document.getElementById('steps').data.map(t => ({name: t.name, y: t.y}))")
        trace = reader.trace(chosen)
        scenario = reader.scenario_names()[0]
        stored = trace[scenario]["x1"][decimation_indices(trace[scenario]["x1"].size)]
        np.testing.assert_allclose(next(s["y"] for s in shown if s["name"] == f"{scenario} x1"), stored)
        page.screenshot(path=str(tmp_path / "report.png"), full_page=True)



def test_show_adds_worst_case_robustness_columns(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    doc = json.loads(mptsc("front", "show", copy, "--json").stdout)
    member = doc["front"][0]["id"]
    (copy / "robustness.csv").write_text(
        "id,case,rise_time_s,settling_time_s,overshoot_pct,feasible\n"
        f"{member},validation,1.5,2.0,3.0,1\n{member},spring-10%,2.5,1.0,0.5,0\n"
    )
    rows = {r["id"]: r for r in json.loads(mptsc("front", "show", copy, "--json").stdout)["front"]}
    assert (rows[member]["worst_rise_time_s"], rows[member]["worst_settling_time_s"],
            rows[member]["worst_overshoot_pct"]) == (2.5, 2.0, 3.0)
    assert rows[member]["robust_feasible"] is False
    assert all("worst_rise_time_s" not in r for cid, r in rows.items() if cid != member)
    table = mptsc("front", "show", copy)
    assert table.returncode == 0 and "robust" in table.stdout


def test_export_mat_holds_the_archive_and_the_front_traces(run_dir, tmp_path):
    from scipy.io import loadmat

    path = tmp_path / "run.mat"
    done = mptsc("front", "export", run_dir, "--mat", path)
    assert done.returncode == 0, done.stderr
    back = loadmat(path, simplify_cells=True)
    archive = RunReader(run_dir).archive()
    assert list(back["ids"]) == archive.ids
    np.testing.assert_array_equal(back["F"], archive.F)
    front_csv = {line.split(",")[0] for line in (run_dir / "front.csv").read_text().splitlines()[1:]}
    traces = back["traces"] if isinstance(back["traces"], list) else [back["traces"]]
    assert {m["id"] for m in traces} == front_csv  # every front member's traces were written by tune
    member = traces[0]
    with np.load(run_dir / "traces" / f"{member['id']}.npz", allow_pickle=False) as raw:
        scenarios = member["scenarios"] if isinstance(member["scenarios"], list) else [member["scenarios"]]
        np.testing.assert_array_equal(scenarios[0]["u"], raw["u_0"])
    bad = mptsc("front", "export", run_dir)
    assert bad.returncode == 1 and "give --optuna STORAGE and/or --mat FILE" in bad.stderr
