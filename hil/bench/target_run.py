"""Build and run the Cortex-M replay image (``hil/firmware/cortex_m``) on QEMU's MPS2 boards.

Cross-compiled with ``arm-none-eabi-gcc`` (Debian ``gcc-arm-none-eabi`` and
``libnewlib-arm-none-eabi``; ``-mthumb -std=c99 -O2 -ffp-contract=off``, the target's FPU flags
in :data:`TARGETS`), run by ``qemu-system-arm`` (Debian ``qemu-system-arm``) with
``-icount shift=0`` (one instruction per virtual nanosecond: the 25 MHz SysTick ticks once per
40 instructions) and semihosting (the image's text goes to a file, its exit code is QEMU's).

Three runs of one image (``MODE``, hil/firmware/cortex_m/replay.c): *check* (every sample once,
its report compared with the host's float32 reference), *time* (K calls of the sample and K of
a do-nothing call of the same signature per timed sample, each after the same state restore,
between SysTick reads: instructions per call = 40 (ticks_sample - ticks_nop) / K) and *profile*
(QEMU logs every executed instruction address in the measured range, one instruction per
translation block; :mod:`hil.bench.cycle_model` weighs them).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CORTEX_M", "TARGETS", "Target", "TargetToolMissing", "build_image", "parse_report", "require_tools",
           "run_image", "symbol_range"]

#: the image's sources (a source checkout's hil/firmware/cortex_m)
CORTEX_M = Path(__file__).resolve().parents[1] / "firmware" / "cortex_m"
#: instructions per SysTick tick under -icount shift=0 (1 ns per instruction, 25 MHz board clock)
INSTRUCTIONS_PER_TICK = 40


@dataclass(frozen=True)
class Target:
    """A core: its name, QEMU board, the core clock the share of a sample is taken at [MHz]."""

    name: str
    machine: str
    clock_mhz: float


TARGETS = {"cortex-m7": Target("cortex-m7", "mps2-an500", 216.0),
           "cortex-m4": Target("cortex-m4", "mps2-an386", 168.0)}
#: the Debian packages of the tools
TOOLS = {"arm-none-eabi-gcc": "gcc-arm-none-eabi", "arm-none-eabi-objdump": "gcc-arm-none-eabi",
         "qemu-system-arm": "qemu-system-arm", "make": "make"}


class TargetToolMissing(RuntimeError):
    """A tool the Cortex-M build or run needs is not installed (the message names its package)."""


def require_tools() -> None:
    """Raise :class:`TargetToolMissing` naming every missing tool and its Debian package (and
    newlib, whose C library the image links)."""
    missing = [f"{tool} (Debian {pkg})" for tool, pkg in TOOLS.items() if shutil.which(tool) is None]
    if not missing and not _has_newlib():
        missing.append("newlib for arm-none-eabi (Debian libnewlib-arm-none-eabi)")
    if missing:
        raise TargetToolMissing("the Cortex-M replay needs " + ", ".join(missing)
                                + "; tests/run installs them (apt-get install gcc-arm-none-eabi "
                                  "libnewlib-arm-none-eabi qemu-system-arm)")


def _has_newlib() -> bool:
    out = subprocess.run(["arm-none-eabi-gcc", "-mthumb", "-mcpu=cortex-m4", "-mfloat-abi=hard",
                          "-mfpu=fpv4-sp-d16", "-print-file-name=libc.a"], capture_output=True, text=True)
    return out.returncode == 0 and Path(out.stdout.strip()).is_file()


def build_image(target: str, gen: Path, build: Path, mode: int = 0, every: int = 1, k: int = 100) -> Path:
    """``make -C hil/firmware/cortex_m`` for *target* with the generated sources in *gen* into
    *build*; returns the ELF image (its disassembly is ``replay.dis`` beside it).

    Raises:
        TargetToolMissing: a tool is missing; RuntimeError: the build failed (compiler output).
    """
    require_tools()
    if target not in TARGETS:
        raise ValueError(f"target: one of {', '.join(TARGETS)}, got {target!r}")
    cmd = ["make", "-s", "-C", str(CORTEX_M), f"TARGET={target}", f"GEN={gen.resolve()}", f"BUILD={build.resolve()}",
           f"MODE={mode}", f"EVERY={every}", f"K={k}"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return build / "replay.elf"


def run_image(target: str, elf: Path, timeout_s: float = 600.0, trace: Path | None = None,
              trace_range: tuple[int, int] | None = None) -> list[str]:
    """Run *elf* on *target*'s QEMU board; the lines the image wrote. With *trace*, QEMU logs
    every executed instruction whose address is in *trace_range* [lo, hi) into that file
    (``-d exec,nochain -singlestep -dfilter``).

    Raises:
        RuntimeError: QEMU failed or the image exited non-zero (its output in the message).
    """
    require_tools()
    board = TARGETS[target]
    with tempfile.TemporaryDirectory(prefix="mptsc-qemu-") as tmp:
        out = Path(tmp) / "semihosting.txt"
        cmd = ["qemu-system-arm", "-M", board.machine, "-display", "none", "-monitor", "none", "-serial", "none",
               "-icount", "shift=0", "-kernel", str(elf), "-chardev", f"file,id=semi,path={out}",
               "-semihosting-config", "enable=on,target=native,chardev=semi"]
        if trace is not None:
            lo, hi = trace_range or (0, 1 << 32)
            cmd += ["-singlestep", "-d", "exec,nochain", "-dfilter", f"{lo:#x}..{hi - 1:#x}", "-D", str(trace)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, "QEMU_AUDIO_DRV": "none"})
        text = out.read_text(encoding="utf-8") if out.is_file() else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr}\n{text[-2000:]}")
    lines = text.splitlines()
    if not lines or not lines[-1].startswith("E "):
        raise RuntimeError(f"the image did not finish its replay:\n{text[-2000:]}")
    return lines


Checked = dict[int, tuple[int, int, np.ndarray]]


def parse_report(lines: list[str], po: int) -> tuple[Checked, dict[int, tuple[int, int]]]:
    """The image's lines as (checked: sample -> (index, model, state after (po + 1,) uint32 bits
    of u then xhat), timed: sample -> (ticks of the K sample calls, ticks of the K nop calls))."""
    checked: Checked = {}
    timed: dict[int, tuple[int, int]] = {}
    for line in lines:
        parts = line.split()
        if parts[0] == "S":
            bits = np.array([int(v, 16) for v in parts[4:]], dtype=np.uint32)
            if bits.shape != (po + 1,):
                raise RuntimeError(f"image report: {line!r} has {bits.size} state values, want {po + 1}")
            checked[int(parts[1])] = (int(parts[2]), int(parts[3]), bits)
        elif parts[0] == "T":
            timed[int(parts[1])] = (int(parts[2]), int(parts[3]))
    return checked, timed


def symbol_range(elf: Path, start: str = "__measured_start", end: str = "__measured_end") -> tuple[int, int]:
    """The addresses [start, end) of two symbols of *elf* (``arm-none-eabi-nm``)."""
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    table = {name: int(addr, 16) for addr, _, name in (ln.split() for ln in out.splitlines() if len(ln.split()) == 3)}
    return table[start], table[end]
