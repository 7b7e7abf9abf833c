"""``mptsc front show|pick|plot|compare|unseen|verify|report|export``: inspect a run's Pareto front.

Every subcommand reads a run directory written by ``mptsc tune`` (also while it is running).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tuning.front import RunReader


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "front", help="inspect results: show, pick, plot, compare, unseen, verify, report, export")
    sub = parser.add_subparsers(dest="front_command", metavar="ACTION", required=True)

    show = sub.add_parser("show", help="the front as a table, with knee and hypervolume")
    show.add_argument("run", metavar="RUN", help="run directory written by mptsc tune")
    show.add_argument("--sort", default="rise_time_s",
                      help="objective to sort by: rise_time_s, settling_time_s, overshoot_pct")
    show.add_argument("--json", action="store_true", help="one JSON document for scripts")
    show.set_defaults(func=_show)

    pick = sub.add_parser("pick", help="choose a candidate and write its parameter file")
    pick.add_argument("run", metavar="RUN", help="run directory written by mptsc tune")
    rule = pick.add_mutually_exclusive_group(required=True)
    rule.add_argument("--knee", action="store_true", help="the knee point (pymoo HighTradeoffPoints)")
    rule.add_argument("--weights", metavar="W1,W2,W3",
                      help="pseudo-weights for rise time, settling time, overshoot")
    rule.add_argument("--id", dest="candidate_id", metavar="ID", help="an evaluation id, e.g. g3-i7")
    pick.add_argument("--out", required=True, metavar="FILE", help="parameter file to write (TOML)")
    pick.set_defaults(func=_pick)

    plot = sub.add_parser("plot", help="PNG figures of the front and its members")
    plot.add_argument("run", metavar="RUN", help="run directory written by mptsc tune")
    plot.add_argument("--out", metavar="DIR", help="output folder (default RUN/plots)")
    plot.add_argument("--ids", metavar="ID,ID", help="members whose step responses to draw")
    plot.set_defaults(func=_plot)

    compare = sub.add_parser("compare", help="two or more fronts: hypervolumes, dominated shares, knees")
    compare.add_argument("runs", nargs="+", metavar="RUN", help="two or more run directories (RUN_A first)")
    compare.add_argument("--out", metavar="FILE", help="figure (default RUN_A/compare.png)")
    compare.add_argument("--json", action="store_true", help="one JSON document for scripts")
    compare.set_defaults(func=_compare)

    unseen = sub.add_parser("unseen", help="two or more runs' knees on generated steps no config contains")
    unseen.add_argument("runs", nargs="+", metavar="RUN",
                        help="two or more run directories: RUN_A, judged against each other, e.g. the PID baseline")
    unseen.add_argument("--steps", type=int, default=20, help="number of steps (alternating up/down)")
    unseen.add_argument("--seed", type=int, default=2026, help="seed of the step generator")
    unseen.add_argument("--json", action="store_true", help="one JSON document for scripts")
    unseen.set_defaults(func=_unseen)

    verify = sub.add_parser("verify", help="re-run a candidate and report the spread")
    verify.add_argument("run", metavar="RUN", help="run directory written by mptsc tune")
    verify.add_argument("--id", dest="candidate_id", required=True, metavar="ID",
                        help="evaluation id of the candidate to re-run, e.g. g3-i7")
    verify.add_argument("--repeats", type=int, default=5, help="number of re-runs (default 5)")
    verify.add_argument("--bench", metavar="CONFIG",
                        help="a campaign config (file or shipped name): re-run on its benches")
    verify.add_argument("--json", action="store_true", help="one JSON document for scripts")
    verify.set_defaults(func=_verify)

    report = sub.add_parser("report", help="a self-contained interactive HTML report")
    report.add_argument("run", metavar="RUN", help="run directory written by mptsc tune")
    report.add_argument("--out", metavar="FILE", help="HTML file (default RUN/report.html)")
    report.set_defaults(func=_report)

    export = sub.add_parser("export", help="the archive as an Optuna study (optuna-dashboard) or a MATLAB .mat file")
    export.add_argument("run", metavar="RUN", help="run directory written by mptsc tune")
    export.add_argument("--optuna", metavar="STORAGE",
                        help="Optuna storage URL to write to, e.g. sqlite:///study.db (needs the optuna extra)")
    export.add_argument("--mat", metavar="FILE",
                        help="MATLAB .mat file to write: archive, front, knee, the front members' traces")
    export.add_argument("--study", metavar="NAME", help="study name (default: the run directory's name)")
    export.set_defaults(func=_export)


def _reader(path: str) -> RunReader:
    from tuning.front import open_run

    return open_run(path)


def _show(args: argparse.Namespace) -> int:
    from tuning.front import front_view

    view = front_view(_reader(args.run), args.sort)
    if args.json:
        print(json.dumps({"run": view.run, "n_evaluations": view.n_evaluations,
                          "hypervolume": view.hypervolume, "reference_point": view.reference_point,
                          "knee": view.knee_id, "front": view.rows, "robustness": view.robustness}))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{view.run}: {len(view.rows)} front members of {view.n_evaluations} evaluations")
    names = [k for k in (view.rows[0] if view.rows else {})
             if k not in ("knee", "status", "robust_feasible") and not k.startswith("g_")]
    for name in names:
        table.add_column(name, justify="right")
    table.add_column("knee")
    robust = any("robust_feasible" in row for row in view.rows)
    if robust:
        table.add_column("robust")
    for row in view.rows:
        cells = [row[n] if isinstance(row[n], str) else f"{row[n]:.4g}" for n in names if n in row]
        cells.append("*" if row.get("knee") else "")
        if robust:
            feasible = row.get("robust_feasible")
            cells.append("-" if feasible is None else "yes" if feasible else "no")
        table.add_row(*cells)
    console = Console(width=None if sys.stdout.isatty() else 200)
    console.print(table)
    if view.hypervolume is not None:
        console.print(f"hypervolume {view.hypervolume:.6g} (reference point {view.reference_point})")
    if robust:
        console.print("worst_*: worst case over the validation scenarios and perturbed plants "
                      "(robustness.csv); robust: feasible in all of them")
    return 0


def _pick(args: argparse.Namespace) -> int:
    from tuning.front import params_toml, pick_index

    reader = _reader(args.run)
    archive = reader.archive()
    weights = None
    if args.weights is not None:
        try:
            weights = [float(w) for w in args.weights.split(",")]
        except ValueError:
            raise ValueError(f"--weights: expected three numbers like 1,1,2, got {args.weights!r}") from None
    index = pick_index(archive, knee=args.knee, weights=weights, candidate_id=args.candidate_id)
    rule = "knee" if args.knee else (f"weights {args.weights}" if weights else "id")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(params_toml(archive, index, reader.path, reader.config_sha256(), rule), encoding="utf-8")
    print(f"picked {archive.ids[index]} ({rule}) -> {out}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from tuning.front import plot_run

    reader = _reader(args.run)
    out = Path(args.out) if args.out else reader.path / "plots"
    ids = args.ids.split(",") if args.ids else None
    for name, path in plot_run(reader, out, ids).items():
        print(f"{name}: {path}")
    return 0


def _two_or_more(runs: list[str]) -> list[str]:
    if len(runs) < 2:
        raise ValueError(f"give two or more run directories, got {len(runs)}")
    return runs


def _compare(args: argparse.Namespace) -> int:
    from tuning.front import compare_runs, front_view, plot_comparison

    readers = [_reader(r) for r in _two_or_more(args.runs)]
    result = compare_runs(*readers)
    out = Path(args.out) if args.out else readers[0].path / "compare.png"
    plot_comparison(result, out)
    names = result.names
    knees = {}
    for name, reader in zip(names, readers, strict=True):
        view = front_view(reader)
        knee = next((row for row in view.rows if row.get("knee")), None)
        knees[name] = None if knee is None else {k: v for k, v in knee.items() if k == "id" or k.startswith(
            ("f_", "worst_", "rise", "settling", "overshoot")) or k == "robust_feasible"}
    summary: dict[str, object] = {
        "runs": list(names), "reference_point": result.reference_point.tolist(),
        "hypervolume": dict(zip(names, result.hypervolumes, strict=True)),
        "front_size": dict(zip(names, (len(f) for f in result.fronts), strict=True)),
    }
    for i, a in enumerate(names):  # every ordered pair
        for j, b in enumerate(names):
            if i != j:
                summary[f"share_of_{a}_dominated_by_{b}"] = float(result.dominance[i, j])
    summary["knee"] = knees
    summary["figure"] = str(out)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{'run':<24} {'front':>6} {'hypervolume':>14} " + " ".join(f"{'by ' + b[:12]:>16}" for b in names))
    for i, a in enumerate(names):
        shares = " ".join(f"{'-' if i == j else f'{100 * result.dominance[i, j]:.1f}%':>16}" for j in range(len(names)))
        print(f"{a:<24} {len(result.fronts[i]):>6} {result.hypervolumes[i]:>14.6g} {shares}")
    print(f"common reference point {result.reference_point.tolist()}; row dominated by column; figure {out}")
    print(f"{'knee':<24} {'id':>10} {'rise ms':>9} {'settling ms':>12} {'overshoot %':>12} {'worst rise':>11}"
          f" {'worst settl.':>13} {'worst OS %':>11}")
    for name, knee in knees.items():
        if knee is None:
            print(f"{name:<24} {'-':>10}")
            continue
        worst = [knee.get(f"worst_{k}") for k in ("rise_time_s", "settling_time_s", "overshoot_pct")]
        cells = [f"{1e3 * worst[0]:>11.2f}" if worst[0] is not None else f"{'-':>11}",
                 f"{1e3 * worst[1]:>13.2f}" if worst[1] is not None else f"{'-':>13}",
                 f"{worst[2]:>11.2f}" if worst[2] is not None else f"{'-':>11}"]
        print(f"{name:<24} {knee['id']:>10} {1e3 * knee['rise_time_s']:>9.2f} {1e3 * knee['settling_time_s']:>12.2f}"
              f" {knee['overshoot_pct']:>12.2f} " + " ".join(cells))
    print("worst: over the validation scenarios and perturbed plants (robustness.csv; '-': none yet)")
    return 0


def _unseen(args: argparse.Namespace) -> int:
    from tuning.front import knee_on_steps, unseen_steps, unseen_table

    steps = unseen_steps(args.steps, args.seed)
    first, *others = [knee_on_steps(_reader(r), steps) for r in _two_or_more(args.runs)]
    result = unseen_table(first, *others)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{len(steps)} steps within +-90 % stroke, up and down, 50-300 bar (seed {args.seed})")
    print(f"{'run':<24} {'knee':>10} {'rise ms':>9} {'settling ms':>12} {'overshoot %':>12} {'worst settl.':>13}")
    for row in result["runs"]:
        print(f"{row['run']:<24} {row['knee']:>10} {row['mean_rise_ms']:>9.2f} {row['mean_settling_ms']:>12.2f}"
              f" {row['mean_overshoot_pct']:>12.2f} {row['worst_settling_ms']:>13.1f}")
    for verdict in result["verdicts"]:
        print(f"against {verdict['run']}: A's mean settling <= its: {verdict['settling_ok']}; "
              f"A's mean overshoot <= its + 1: {verdict['overshoot_ok']}")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from tuning.front import ScenarioEvaluator, verify_run

    evaluator: ScenarioEvaluator | None = None  # the simulator of the run's config
    if args.bench:
        from hil import make_evaluator  # the CLI is the one place that may import hil
        from mptsc.shipped_configs import resolve_config

        evaluator = make_evaluator(resolve_config(args.bench, what="--bench"))
    result = verify_run(_reader(args.run), args.candidate_id, args.repeats, evaluator)
    if args.json:
        print(json.dumps({"id": result.candidate_id, "statuses": result.statuses, "table": result.table()}))
        return 0
    where = f"bench ({args.bench})" if args.bench else "simulator"
    print(f"{args.candidate_id}: {args.repeats} re-runs on the {where}; statuses {sorted(set(result.statuses))}")
    print(f"{'objective':<18} {'tuned':>11} {'mean':>11} {'std':>11} {'min':>11} {'max':>11}")
    for row in result.table():
        print(f"{row['objective']:<18} " + " ".join(f"{row[k]:>11.5g}" for k in ("tuned", "mean", "std", "min", "max")))
    return 0


def _report(args: argparse.Namespace) -> int:
    from tuning.front import report_from_run

    reader = _reader(args.run)
    out = Path(args.out) if args.out else reader.path / "report.html"
    out.write_text(report_from_run(reader), encoding="utf-8")
    print(f"report: {out} ({out.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)
    return 0


def _export(args: argparse.Namespace) -> int:
    if not (args.optuna or args.mat):
        raise ValueError("front export: give --optuna STORAGE and/or --mat FILE")
    if args.mat:
        from tuning.front import export_mat

        path = export_mat(_reader(args.run), args.mat)
        print(f"archive, front and front traces of {args.run} -> {path}")
    if not args.optuna:
        return 0
    try:
        import optuna  # noqa: F401 - imported only to see that the optional extra is there: only this command needs it
    except ImportError:
        raise ValueError("front export --optuna needs Optuna: pip install 'mptsc[optuna]'") from None
    from tuning.front import export_optuna

    study = export_optuna(_reader(args.run), args.optuna, args.study)
    print(f"study {study.study_name!r}: {len(study.trials)} trials, {len(study.best_trials)} on the Pareto front "
          f"-> {args.optuna} (view: optuna-dashboard {args.optuna})")
    return 0
