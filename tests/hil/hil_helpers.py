"""Helpers of the bench/HIL tests: a short-scenario tuning config, emulated benches on a bus."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can

from hil.bench.emulator import make_engine
from hil.bench.endpoint import BenchEndpoint
from hil.config.ident import BenchSettings, ident_config_hash
from hil.protocol.params import BenchParams
from tuning.search.config import load_config

REPO = Path(__file__).resolve().parents[2]
VALVE_SIM = REPO / "configs" / "valve_sim.toml"
VALVE_SIM_PAPER = REPO / "configs" / "valve_sim_paper.toml"
#: the default controller with one model (a variant; the HIL configs run valve_sim.toml)
VALVE_SIM_ONE_MODEL = REPO / "configs" / "valve_sim_one_model.toml"

#: short scenarios (20 ms = 200 samples): cheap experiments; the last one is long (realtime tests)
SHORT_SCENARIOS = [
    {"name": "up-small", "start": -5.0, "target": 5.0, "duration_s": 0.02, "pressure_bar": 100.0, "seed": 1},
    {"name": "down-large", "start": 60.0, "target": 0.0, "duration_s": 0.03, "pressure_bar": 200.0, "seed": 2},
]
LONG_SCENARIOS = [
    {"name": "long-hold", "start": 0.0, "target": 10.0, "duration_s": 3.0, "pressure_bar": 100.0, "seed": 3},
]
#: a candidate that behaves (no limit hit) on the short scenarios
GOOD = {"q11": 3.0, "q22": 1e-5, "zeta": 20.0, "lambda": 0.8, "t_p": 0.002}


def short_config(base: Path = VALVE_SIM, **overrides: object):
    """valve_sim.toml (or *base*) with the short train scenarios and a long validation scenario."""
    ov: dict[str, object] = {
        "scenarios.train": SHORT_SCENARIOS, "scenarios.validation": LONG_SCENARIOS,
        "algorithm.pop_size": 4, "algorithm.n_gen": 2, "parallel.backend": "serial",
        "robustness.enabled": False,
    }
    ov.update(overrides)
    return load_config(base, ov)


def params_of(cand: dict, scenario_id: int) -> BenchParams:
    """BenchParams of a tuning parameter dict."""
    return BenchParams(cand["q11"], cand["q22"], cand["zeta"], cand["lambda"], cand["t_p"], scenario_id)


@contextmanager
def emulated_bench(
    bus: can.BusABC, cfg=None, settings: BenchSettings | None = None, **endpoint_kwargs: object,
) -> Iterator[BenchEndpoint]:
    """An emulated bench serving *bus* in a thread (stopped on exit)."""
    cfg = cfg or short_config()
    settings = settings or BenchSettings(sensor_noise=False)
    engine = make_engine(cfg, settings)
    ep = BenchEndpoint(bus, engine, config_hash=ident_config_hash(cfg, settings), **endpoint_kwargs)
    with ep:
        yield ep

#: a candidate that overshoots to ~21 % and draws ~2.24 A on "up-small"
BAD = {"q11": 100.0, "q22": 1e-8, "zeta": 1.0, "lambda": 1.0, "t_p": 0.0005}
#: settings under which BAD hits the current limit and GOOD does not
STRICT = BenchSettings(sensor_noise=False, current_limit_A=2.0)


def noise_free_valve(tmp_path: Path) -> Path:
    """A copy of the default valve config with the sensor noise switched off."""
    text = (REPO / "configs" / "valve_4wrpeh6.toml").read_text(encoding="utf-8")
    lines = [("noise_std_percent = 0.0" if ln.strip().startswith("noise_std_percent") else ln)
             for ln in text.splitlines()]
    out = tmp_path / "valve_noise_free.toml"
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def write_campaign(tmp_path: Path, benches: list[dict], *, backend: str = "threads", pop: int = 4, n_gen: int = 2,
                   retry: dict | None = None, settings: dict | None = None, name: str = "camp",
                   hil: dict | None = None, base: Path = VALVE_SIM) -> Path:
    """A campaign TOML (short scenarios, small budget) with the given [[hil.benches]] (*hil*: more
    [hil] keys; *base*: the tuning config)."""
    from tuning.search.config import resolved_toml

    cfg = short_config(base, **{"algorithm.pop_size": pop, "algorithm.n_gen": n_gen, "run.name": name})
    st = {"sensor_noise": False, **(settings or {})}
    rt = {"reply_timeout_s": 0.25, **(retry or {})}

    def val(v: object) -> str:
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    more = "".join(f"{k} = {val(v)}\n" for k, v in (hil or {}).items())
    parts = [resolved_toml(cfg), f'[hil]\nbackend = "{backend}"\nscreen = true\nlog_frames = true\n{more}',
             "[hil.bench_settings]\n" + "\n".join(f"{k} = {val(v)}" for k, v in st.items()) + "\n",
             "[hil.retry]\n" + "\n".join(f"{k} = {val(v)}" for k, v in rt.items()) + "\n"]
    for b in benches:
        parts.append("[[hil.benches]]\n" + "\n".join(f"{k} = {val(v)}" for k, v in b.items()) + "\n")
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
