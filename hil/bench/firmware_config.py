"""The C bench's compiled-in configuration: ``bench_config.h`` for ``hil/firmware``.

:func:`write_bench_c_config` resolves a bench config (``configs/bench_emulator.toml``, or a
campaign config) exactly as ``mptsc bench serve`` does (:func:`hil.config.emulator.load_emulator_config`;
a plain tuning config gets the default ``[bench]``, :func:`load_bench_config`),
takes the controller set-up from the same tuning pieces the emulator runs
(:class:`tuning.sim.sim_model.SimModel`) and writes

* ``bench_config.h`` - dimensions and switches (``BCFG_*`` macros), and
* ``bench_config_data.h`` - the initializer of ``bench_cfg``: the loop part (``.loop``, the
  shared controller unit's ``mptsc_loop_t``) written field by field from the tuple the
  simulation and the emulators run, :func:`tuning.sim.closed_loop.loop_constants` with the
  bench's limits (:func:`mptsc.c_unit.loop_initializer`); the candidate set and box
  (``.set``); what the bench builds its tables from at START (controller models, ramp points,
  weights); the scenario table with each reference's static-map feed-forward; base id, config
  hash, DBC hash,

with every double as a C99 hexadecimal literal (exact). The IDENT hashes are
:func:`hil.config.ident.ident_config_hash` of the resolved config and :func:`hil.protocol.codec.dbc_hash`,
so a host with the same campaign config accepts the C bench.

:func:`unsupported_options` lists what the C bench cannot run (the build refuses those
configs with that list): controller kinds other than the MPTSC, the observer switched off (a
real bench measures only x1), decision variables other than the five PARAM_* values, and any
controller/observer/model option set to a non-default value that neither the shipped loop
(:data:`mptsc.loop.LOOP_OPTIONS`) nor the experiment runner (:data:`RUNNER_OPTIONS`) carries.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import SupportsInt

import numpy as np
from pydantic import BaseModel

from hil.config.emulator import EmulatorConfig, load_emulator_config
from hil.config.ident import ident_config_hash
from hil.protocol.codec import dbc_hash
from hil.protocol.xcp_ids import xcp_macros
from mptsc.c_unit import c_literal, c_values, loop_initializer, set_initializer
from mptsc.config_io import read_toml
from mptsc.input_rate import input_rate_form
from mptsc.loop import LOOP_OPTIONS
from plant_models.valve_params import P_NOISE_PCT
from tuning.search.config import TuneConfig, load_config
from tuning.sim.closed_loop import feedforward, loop_constants
from tuning.sim.sim_model import SimModel

#: largest augmented exponent the C expm takes (MPTSC_EXPM_MAX in include/mptsc_c.h)
EXPM_MAX = 12
#: most local models the C bench holds (BENCH_MAX_MODELS in include/bench_cfg.h)
MAX_MODELS = 8
#: the decision variables a bench receives over CAN (PARAM_*)
BENCH_DECISIONS = frozenset({"q11", "q22", "zeta", "lambda", "t_p"})
#: top-level sections that do not change what the bench runs (host side only) or are covered above
#: options the C experiment runner carries beside the loop: the static-map feed-forward of each
#: scenario's start and target is computed here (tuning.sim.closed_loop.feedforward) into the
#: scenario table, and the runner hands it to mptsc_loop_step (the exported header has no
#: scenario table, so the export does not carry it)
RUNNER_OPTIONS: dict[str, frozenset[str]] = {"controller": frozenset({"static_map_feedforward"})}
KNOWN_SECTIONS = frozenset({"run", "plant", "model", "controller", "observer", "decision", "scenarios",
                            "metrics", "constraints", "objectives", "algorithm", "parallel", "robustness"})


class UnsupportedConfig(ValueError):
    """The config uses an option the C bench lacks (message lists them)."""


def _non_default(model: BaseModel, name: str) -> bool:
    field = type(model).model_fields[name]
    value = getattr(model, name)
    default = field.get_default(call_default_factory=True)
    return value != default


def unsupported_options(tcfg: TuneConfig) -> list[str]:
    """Why the C bench cannot run the tuning config *tcfg* (empty: it can)."""
    why: list[str] = []
    if tcfg.controller.kind != "mptsc":
        why.append(f"controller.kind = {tcfg.controller.kind!r} (the C bench runs the MPTSC)")
    if not tcfg.observer.enabled:
        why.append("observer.enabled = false (a bench measures x1 only; the C bench needs the observer)")
    for section, loop_known in LOOP_OPTIONS.items():  # the options the shipped loop carries
        known = loop_known | RUNNER_OPTIONS.get(section, frozenset())
        model = getattr(tcfg, section)
        for name in type(model).model_fields:
            if name not in known and _non_default(model, name):
                why.append(f"{section}.{name} = {getattr(model, name)!r} (not implemented in the C bench)")
    for name in type(tcfg).model_fields:
        if name not in KNOWN_SECTIONS and _non_default(tcfg, name):
            why.append(f"[{name}] (not implemented in the C bench)")
    extra = sorted(set(tcfg.decision) - BENCH_DECISIONS)
    if extra:
        why.append(f"decision variables {extra} (a bench receives only {sorted(BENCH_DECISIONS)})")
    return why


def _int_array(values: Iterable[SupportsInt]) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def load_bench_config(config_path: str | Path) -> tuple[EmulatorConfig, TuneConfig]:
    """The bench config as ``mptsc bench serve`` reads it (:func:`load_emulator_config`), or a plain
    tuning config (no ``[bench]``, no ``[hil]``, e.g. ``configs/valve_sim.toml``) with the default
    ``[bench]`` (default bench settings: a campaign with default ``bench_settings`` hashes the same).

    Raises:
        mptsc.errors.ConfigError: missing file, bad TOML or field.
    """
    data = read_toml(config_path, what="bench config")
    if "bench" in data or "hil" in data:
        return load_emulator_config(config_path)
    return EmulatorConfig(), load_config(config_path)


def bench_c_sources(config_path: str | Path) -> dict[str, str]:
    """``{"bench_config.h": text, "bench_config_data.h": text}`` for the bench config *config_path*.

    Raises:
        ValueError: unreadable config; :class:`UnsupportedConfig` for options the C bench lacks.
    """
    ecfg, tcfg = load_bench_config(config_path)
    why = unsupported_options(tcfg)
    if why:
        raise UnsupportedConfig(f"{config_path}: the C bench lacks: " + "; ".join(why))
    settings = ecfg.settings
    sim = SimModel(tcfg, sensor_noise=settings.sensor_noise, run_seed=tcfg.algorithm.seed)
    s = sim.setup
    if s.n_models > MAX_MODELS:
        raise UnsupportedConfig(f"{config_path}: model.source = {tcfg.model.source!r} holds {s.n_models} local "
                                f"models; the C bench takes at most {MAX_MODELS} (BENCH_MAX_MODELS)")
    # the tuple the simulation and the emulators run, with this bench's limits
    const = loop_constants(s, settings.position_limit_percent, settings.current_limit_A)
    pc = const.target.shape[1]
    pm = s.model_A.shape[0]
    if pc + 1 > EXPM_MAX:
        raise UnsupportedConfig(f"{config_path}: {pc} controller states; the C bench takes at most {EXPM_MAX - 1}")
    if pm != (pc - 1 if const.input_rate else pc):
        raise UnsupportedConfig(f"{config_path}: model of {pm} states does not fit the controller's {pc}")
    table = sim.scenario_table()
    steps = [sim.n_steps(sc) for sc in table]
    chash = ident_config_hash(tcfg, settings)
    dhash = dbc_hash()
    head = (f"/* Generated by `mptsc export --format bench-c --config {config_path}`; do not edit.\n"
            f" * config hash 0x{chash:08X}, DBC hash 0x{dhash:08X}. */\n")
    macros = {
        "BCFG_PC": pc, "BCFG_PO": const.obs_phi.shape[0], "BCFG_NP": s.n_points, "BCFG_NU": s.inputs.size,
        "BCFG_M": s.active.size, "BCFG_N_MODELS": const.target.shape[0], "BCFG_N_SCEN": len(table),
        "BCFG_MAX_SAMPLES": max(steps), "BCFG_INPUT_RATE": int(const.input_rate),
        "BCFG_PREDICTION_EULER": int(s.prediction == "euler"), "BCFG_BASE_ID": f"0x{ecfg.base_id:03X}",
        "BCFG_CONFIG_HASH": f"0x{chash:08X}u", "BCFG_DBC_HASH": f"0x{dhash:08X}u",
        "BCFG_ADAPTIVE": int(const.pattern[0] > 0), "BCFG_SHIFT_BOUNDS": int(const.shift_bounds),
    }
    macros.update(xcp_macros(ecfg.base_id))  # XCP on CAN ids (hil.protocol.xcp_ids)
    header = head + "#ifndef BENCH_CONFIG_H\n#define BENCH_CONFIG_H\n" + "".join(
        f"#define {k} {v}\n" for k, v in macros.items()) + "#endif\n"
    noise = 0.0
    if settings.sensor_noise:
        noise = float(sim.plant_params(table[0])[1 if sim.plant.kind == "linear" else P_NOISE_PCT])
    starts = np.array([sc.start for sc in table], dtype=float)
    targets = np.array([sc.target for sc in table], dtype=float)
    fields = {
        "ctrl_A": c_values(np.array([A for A, _ in s.ctrl_models])),
        "ctrl_B": c_values(np.array([B for _, B in s.ctrl_models])),
        "loop": loop_initializer(const), "set": set_initializer(s.inputs, s.x_min, s.x_max),
        "ramp_points": _int_array(s.ramp_points), "q_diag": c_values(s.q_diag), "active": _int_array(s.active),
        "r": c_literal(s.r), "u_ss_gain": c_literal(float(input_rate_form(s.model_A, s.model_B).equilibrium(1.0)[-1])),
        "model_A": c_values(s.model_A), "model_B": c_values(s.model_B),
        "sc_start": c_values(starts), "sc_target": c_values(targets),
        "sc_ff_start": c_values(feedforward(s, starts)), "sc_ff_target": c_values(feedforward(s, targets)),
        "sc_steps": _int_array(steps), "n_pre": str(sim.pre_roll_steps()), "sim_noise_std": c_literal(noise),
        "config_hash": f"0x{chash:08X}u", "dbc_hash": f"0x{dhash:08X}u", "base_id": f"0x{ecfg.base_id:03X}",
    }
    names = ", ".join(f"{i}: {sc.name or '?'} {sc.start:g} -> {sc.target:g} % ({n} samples)"
                      for i, (sc, n) in enumerate(zip(table, steps, strict=True)))
    data = head + f"/* scenario table: {names} */\nconst bench_cfg_t bench_cfg = {{\n" + "".join(
        f"    .{k} = {v},\n" for k, v in fields.items()) + "};\n"
    return {"bench_config.h": header, "bench_config_data.h": data}


def write_bench_c_config(config_path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the two headers into *out_dir* (created); a file whose text is unchanged is not
    rewritten, so ``make`` rebuilds only what a config change touches. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in bench_c_sources(config_path).items():
        path = out / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
        written.append(path)
    return written
