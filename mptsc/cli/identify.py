"""``mptsc identify``: identify the third-order linear valve model (companion form, state
[x1, x1', x1'']) from a recorded trace, or record one on the simulated valve first.

    mptsc identify --trace TRACE.npz --area small --out configs/my_model.toml
    mptsc identify --trace rec.mf4 --signals u=Valve_cmd,x1=Spool_pos --raster 1e-4 --out model.toml
    mptsc identify --trace rec.mat --signals u=meas.u,x1=meas.x1 --out model.toml
    mptsc identify --valve configs/valve_4wrpeh6.toml --area large --seed 1 --out model.toml
    mptsc identify --areas small,large --thresholds 40 --out configs/valve_models.toml

With ``--areas`` (simulated valve) one model per area goes into ONE model-set file, scheduled
per sample by the remaining step |x_ref - x̂1| against ``--thresholds`` (% stroke; see
:mod:`plant_models.identification.model_set`); with ``--trace`` give one trace per area
(``--trace small.npz,large.npz --areas small,large``); with ``--models`` already identified model
files are put together (``--models configs/valve_model_small.toml,configs/valve_model_large.toml
--thresholds 40``, how configs/valve_models.toml was written).

MF4 (asammdf, the ``mf4`` extra) and MATLAB .mat recordings (v7.3 needs h5py, the ``mat73``
extra) name their channels with ``--signals``; channels at different rates are resampled onto
``--raster`` seconds (default: the x1 channel's own raster); the sample time is printed.

A thin wrapper over :mod:`plant_models.identification` (``read_recording``,
``record_identification_trace``, ``identify_from_trace``, ``save_linear_model``).
"""

from __future__ import annotations

import argparse

#: the simulated valve of ``--valve``'s default: a shipped config's name (:mod:`mptsc.shipped_configs`)
DEFAULT_VALVE = "valve_4wrpeh6"


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("identify", help="identify the linear valve model from a trace",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--trace", help="recorded trace: .npz or .csv with t, u, x1; .mf4 or .mat with --signals "
                                     "(several, comma-separated, with --areas)")
    src.add_argument("--valve", default=None,
                     help="record a trace on the simulated valve with this config, a file or a shipped "
                          "config name (default: valve_4wrpeh6)")
    p.add_argument("--signals", default=None, metavar="u=NAME,x1=NAME",
                   help="channel (MF4) or variable (.mat; struct fields dotted, e.g. meas.x1) of the controller "
                        "output u and the position x1 (default: u, x1)")
    p.add_argument("--raster", type=float, default=None, metavar="S",
                   help="resample the channels onto this sample time [s] (default: the x1 channel's own)")
    p.add_argument("--area", default="small", help="operating area label (simulated: small or large)")
    p.add_argument("--areas", default=None, metavar="A,B",
                   help="several areas: write a model set (one model each, in this order)")
    p.add_argument("--thresholds", default="", metavar="T1,...",
                   help="model set: switch points of the remaining step [%% stroke], one fewer than areas")
    p.add_argument("--static-map", action="store_true",
                   help="model set: also identify the holding-input map (simulated valve: a staircase "
                        "-90..90 %% at --pressure-bar or the file's pressure; with --trace: --map-trace)")
    p.add_argument("--map-trace", default=None, help="recording at rest for --static-map (.npz/.csv)")
    p.add_argument("--models", default=None, metavar="A.toml,B.toml",
                   help="model set from identified model files (in this order) instead of new fits")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated excitation and noise")
    p.add_argument("--pressure-bar", type=float, default=None, help="supply pressure of the simulated valve")
    p.add_argument("--fit-fraction", type=float, default=0.7, help="leading fraction used for the fit")
    p.add_argument("--out", required=True, help="model TOML to write")
    p.add_argument("--mat", metavar="FILE", default=None,
                   help="also write the model (set) as MATLAB .mat: A, B, C, D, Ad, Bd, Ts, operating point, schedule")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mptsc.shipped_configs import resolve_config
    from plant_models.identification import (
        identify_from_trace,
        read_recording,
        record_identification_trace,
        save_linear_model,
    )

    if (args.signals or args.raster is not None) and not args.trace:
        raise ValueError("--signals and --raster need --trace (a recorded .mf4 or .mat file)")
    if args.areas or args.models:
        return _run_set(args)
    if args.trace:
        recording = read_recording(args.trace, args.signals, args.raster)
        print(recording.summary())
        trace = recording.trace
        provenance = f"trace {args.trace}" + (f" (signals {args.signals})" if args.signals else "")
    else:
        valve = str(resolve_config(args.valve or DEFAULT_VALVE, what="--valve"))
        trace = record_identification_trace(valve, args.area, args.seed, pressure_bar=args.pressure_bar)
        provenance = f"simulated valve {valve}, area {args.area!r}, seed {args.seed}"
    model, report = identify_from_trace(trace, args.area, fit_fraction=args.fit_fraction, provenance=provenance)
    save_linear_model(model, args.out, header=f"Identified by: mptsc identify ({provenance})")
    if args.mat:
        from plant_models.identification import save_model_mat

        print(f"wrote {save_model_mat(model, args.mat)}")
    print(f"a2 = {model.a2:.6g}, a1 = {model.a1:.6g}, a0 = {model.a0:.6g}, b0 = {model.b0:.6g} "
          f"(DC gain {model.dc_gain:.4g}); held-out NRMSE {report['nrmse_holdout_percent']:.2f} %")
    print(f"wrote {args.out}")
    return 0


def _run_set(args: argparse.Namespace) -> int:
    from pathlib import Path

    from mptsc.shipped_configs import resolve_config
    from plant_models.identification import (
        ModelSet,
        ScheduleConfig,
        identify_model_set,
        identify_static_map,
        load_linear_model,
        read_recording,
        save_model_set,
    )

    areas = [a for a in (args.areas or "").split(",") if a]
    valve = str(resolve_config(args.valve or DEFAULT_VALVE, what="--valve"))
    static_map = None
    if args.static_map:
        static_map = (identify_static_map(args.map_trace) if args.map_trace else
                      identify_static_map(valve=valve, pressure_bar=args.pressure_bar, seed=args.seed))
    thresholds = [float(t) for t in args.thresholds.split(",") if t]
    if args.models:
        files = [resolve_config(f, what="--models") for f in args.models.split(",")]
        model_set = ModelSet(schedule=ScheduleConfig(thresholds_percent=thresholds),
                             models=[load_linear_model(f) for f in files], static_map=static_map)
        reports = {m.area: {"nrmse_holdout_percent": m.nrmse_percent} for m in model_set.models}
        provenance = f"model files {args.models}"
    elif args.trace:
        files = args.trace.split(",")
        if len(files) != len(areas):
            raise ValueError(f"--trace: one trace per area ({len(areas)}), got {len(files)}")
        recordings = [read_recording(f, args.signals, args.raster) for f in files]
        for recording in recordings:
            print(recording.summary())
        model_set, reports = identify_model_set({a: r.trace for a, r in zip(areas, recordings, strict=True)},
                                                thresholds, fit_fraction=args.fit_fraction, static_map=static_map)
        provenance = f"traces {args.trace}"
    else:
        model_set, reports = identify_model_set(None, thresholds, valve=valve, areas=areas, seed=args.seed,
                                                pressure_bar=args.pressure_bar, fit_fraction=args.fit_fraction,
                                                static_map=static_map)
        provenance = f"simulated valve {Path(valve).name}, areas {args.areas}, seed {args.seed}"
    source = f"--models {args.models}" if args.models else f"--areas {args.areas} --seed {args.seed}"
    command = (f"mptsc identify {source} --thresholds {args.thresholds}"
               + (" --static-map" if args.static_map else ""))
    save_model_set(model_set, args.out, header=f"Identified by: {command} ({provenance})")
    if args.mat:
        from plant_models.identification import save_model_mat

        print(f"wrote {save_model_mat(model_set, args.mat)}")
    for model in model_set.models:
        print(f"{model.area}: a2 = {model.a2:.6g}, a1 = {model.a1:.6g}, a0 = {model.a0:.6g}, b0 = {model.b0:.6g}; "
              f"held-out NRMSE {reports[model.area]['nrmse_holdout_percent']:.2f} %")
    print(f"wrote {args.out}")
    return 0
