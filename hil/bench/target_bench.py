"""Instructions and model cycles of one loop sample of the exported controller on a Cortex-M core.

Three runs of the replay image of a :class:`hil.bench.target_replay.ReplayCase` on the core's
QEMU board (:mod:`hil.bench.target_run`):

1. *check*: every sample, compared with the host's float32 reference (``choices_checked``,
   ``choices_equal``: samples whose candidate, model, input and next estimate are equal);
2. *time*: every ``every``-th sample, K calls of the sample between two SysTick reads and K of
   a do-nothing call of the same signature after the same state restore: instructions per
   sample = 40 (ticks_sample − ticks_nop) / K, exact for K >= 200 (a tick is 40 instructions,
   the two reads' rounding at most 2 ticks);
3. *profile*: the same samples once, every executed address of the measured range logged;
   weighted by :mod:`hil.bench.cycle_model`. The profile's instruction count of each sample must
   equal the timed count plus the do-nothing call's own instructions (else this raises: the
   two runs did not execute the same code).

Cycles are a model (Cortex-M4 TRM classes, zero wait states, upper ends of the ranges), not a
measurement: the share of a 100 µs sample is ``cycles / (clock_mhz · 100)``.
"""

from __future__ import annotations

import re
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.bench import cycle_model, target_run
from hil.bench.target_replay import ReplayCase, compare, write_sources

__all__ = ["SAMPLE_US", "TargetFigures", "measure_target"]

#: the control sample the share is taken of [µs] (10 kHz)
SAMPLE_US = 100.0


@dataclass(frozen=True)
class TargetFigures:
    """One case on one core (``--json`` prints :meth:`as_json`).

    Attributes:
        config, target, clock_mhz [MHz]: what ran where.
        instructions: (n_timed,) instructions per loop sample of the timed samples.
        cycles: (n_timed,) model cycles of the same samples.
        mix: executed instructions per class over the profiled samples.
        choices_checked, choices_equal: samples compared with the float32 reference, and equal.
    """

    config: str
    target: str
    clock_mhz: float
    instructions: np.ndarray
    cycles: np.ndarray
    choices_checked: int
    choices_equal: int
    mix: Counter[str] = field(default_factory=Counter)

    @property
    def share_high(self) -> float:
        """The largest model cycles as a share of a 100 µs sample at the core clock."""
        return float(self.cycles.max()) / (self.clock_mhz * SAMPLE_US)

    def as_json(self) -> dict[str, object]:
        return {"config": self.config, "target": self.target, "clock_mhz": self.clock_mhz,
                "instructions_per_step_median": float(np.median(self.instructions)),
                "instructions_per_step_max": int(self.instructions.max()),
                "cycles_per_step_model": int(self.cycles.max()),
                "share_of_sample_high": round(self.share_high, 4),
                "choices_checked": self.choices_checked, "choices_equal": self.choices_equal}


def _function_size(dis: Path, name: str) -> int:
    """Instructions of function *name* in an objdump listing up to its ``bx lr`` (a do-nothing function:
    straight code)."""
    text = dis.read_text(encoding="utf-8")
    match = re.search(rf"<{re.escape(name)}>:\n(.*?)(?:\n\n|\Z)", text, re.S)
    if not match:
        raise RuntimeError(f"{dis}: no function {name}")
    n = 0
    for line in match.group(1).splitlines():
        if re.match(r"^\s*[0-9a-f]+:\s", line):
            n += 1
            if re.search(r"\sbx\s+lr", line):  # the return; what follows is alignment padding
                break
    return n


def _entry(elf: Path, name: str) -> int:
    lo, _ = target_run.symbol_range(elf, name, name)
    return lo & ~1


def measure_target(case: ReplayCase, target: str, every: int = 20, k: int = 256,
                   work: Path | None = None) -> TargetFigures:
    """The three runs of *case* on *target* (``cortex-m7`` or ``cortex-m4``): every *every*-th
    sample timed (*k* calls each) and profiled; build folders in *work* (default: a temporary one).

    Raises:
        target_run.TargetToolMissing: a tool is missing; RuntimeError: a build or run failed, or
            the profile and the timing disagree.
    """
    if k < 200:
        raise ValueError(f"k: at least 200 calls per timed sample for an exact count, got {k}")
    with tempfile.TemporaryDirectory(prefix="mptsc-target-") as tmp:
        root = work or Path(tmp)
        gen = root / "gen"
        write_sources(case, gen)
        elf = target_run.build_image(target, gen, root / f"{target}-check")
        checked, _ = target_run.parse_report(target_run.run_image(target, elf), case.po)
        bad = compare(case, checked)
        elf = target_run.build_image(target, gen, root / f"{target}-time", mode=1, every=every, k=k)
        _, timed = target_run.parse_report(target_run.run_image(target, elf), case.po)
        samples = sorted(timed)
        exact = np.array([target_run.INSTRUCTIONS_PER_TICK * (timed[s][0] - timed[s][1]) / k for s in samples])
        instructions = np.rint(exact).astype(np.int64)
        elf = target_run.build_image(target, gen, root / f"{target}-profile", mode=2, every=every)
        trace = root / f"{target}-trace.log"
        target_run.run_image(target, elf, trace=trace, trace_range=target_run.symbol_range(elf))
        code = cycle_model.read_disassembly(elf.with_name("replay.dis"))
        nop = _function_size(elf.with_name("replay.dis"), "replay_nop")
        calls = cycle_model.split_samples(cycle_model.trace_addresses(trace), _entry(elf, "replay_sample"))
        trace.unlink()
    if len(calls) != len(samples):
        raise RuntimeError(f"profile: {len(calls)} calls traced, {len(samples)} samples timed")
    cycles = np.zeros(len(samples), dtype=np.int64)
    mix: Counter[str] = Counter()
    for i, addresses in enumerate(calls):
        if len(addresses) - nop != instructions[i]:
            raise RuntimeError(f"sample {samples[i]}: profile {len(addresses)} instructions (do-nothing call: {nop}), "
                               f"timed {exact[i]:.2f}: the runs did not execute the same code")
        cycles[i], m = cycle_model.cycles_of(addresses, code)
        mix += m
    return TargetFigures(case.name, target, target_run.TARGETS[target].clock_mhz, instructions, cycles,
                         len(checked), len(checked) - len(bad), mix)
