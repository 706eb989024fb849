"""Cost of one ``amb_ctrl_step`` (all four channels), side by side with TI DCL's anchor.

* host: instructions per step counted by ``valgrind --tool=callgrind`` (deterministic) on the
  host build of the vector driver, collecting only inside ``amb_ctrl_step``;
* Cortex-M4: the ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -O2`` image run in an
  instruction-level emulator (Unicorn): exact instructions per step (min/mean/max over a
  stress schedule) and a cycle estimate from the M4's cycle table (hil.target.cross._cycles: a model,
  not a measurement on silicon; no wait states); the static size of amb_ctrl_step and of the
  whole firmware (arm-none-eabi-size).

Anchor: TI's DCL ~27 cycles per DF22 biquad and ~65 per PID, i.e. ~476 cycles for our four
channels with two notch grades; the goal is well under half of that (238).

Where the cycles go: the same step is emulated for the default design with 0, 2 and 4 notch
grades (typical, non-saturating input); the increments give the cost of one DF1 section per
channel, and the 0-grade step the PID + input/output + call overhead. Beside each, the floor of
the fixed-point contract (:mod:`hil.target.m4_floor`: only the operations the contract requires, for
perfect code): how far the compiled step is from it, and whether the goal is reachable at all.
"""
from __future__ import annotations

import re
import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from hil.target.m4_floor import step_floor_cycles

DCL_ANCHOR_CYCLES = 4 * (2 * 27 + 65)      # four channels: two DF22 biquads + one PID each
GOAL_CYCLES = DCL_ANCHOR_CYCLES // 2       # "well under half of that"
N_STEPS = 20000


def _host_callgrind(gen: Path, tmp: Path) -> float | None:
    from hil.target.build import build_executable
    if shutil.which("valgrind") is None:
        print("   host: valgrind not found, skipped")
        return None
    exe = build_executable(gen, cache_dir=tmp / "cache")
    out = tmp / "callgrind.out"
    cmd = ["valgrind", "--tool=callgrind", "--toggle-collect=amb_ctrl_step",
           f"--callgrind-out-file={out}", str(exe)]
    subprocess.run(cmd, input=struct.pack("<ii", 3, N_STEPS), capture_output=True, check=True)
    m = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.M)
    ir = int(m.group(1))
    per = ir / N_STEPS
    print(f"   host x86-64 gcc -O2: {per:.1f} instructions per amb_ctrl_step "
          f"(callgrind, {N_STEPS} steps, {ir} Ir)")
    return per


def _m4(gen: Path, tmp: Path, n_sections: int) -> None:
    from hil.target.cross import CROSS_CC, M4Emulator, cross_compile, link_m4_image
    if shutil.which(CROSS_CC) is None:
        print(f"   cortex-m4: {CROSS_CC} not found, skipped")
        return
    cb = cross_compile(gen, tmp / "m4")
    text, data, bss = cb.total
    print(f"   cortex-m4 code size: text {text} B, data {data} B, bss {bss} B "
          f"(notch + PID tables {cb.sizes['amb_tables.o'][0]} B, code "
          f"{text - cb.sizes['amb_tables.o'][0]} B)")
    elf = link_m4_image(gen, tmp / "m4l")
    nm = subprocess.run([CROSS_CC.replace("gcc", "nm"), "-S", str(elf)], capture_output=True,
                        text=True, check=True).stdout
    for line in nm.splitlines():
        p = line.split()
        if len(p) == 4 and p[3] in ("amb_ctrl_step", "amb_channel_step"):
            print(f"   cortex-m4 {p[3]}: {int(p[1], 16)} B of code")
    try:
        em = M4Emulator(elf)
    except ImportError:
        print("   cortex-m4 dynamic count: unicorn not installed, skipped")
        return
    rng = np.random.default_rng(0)
    ins, cyc = [], []
    for k in range(2000):
        if k % 500 == 0:
            em.set_notch(int(rng.integers(0, 51)))
        kind = (k // 250) % 4
        if kind == 0:
            adc = rng.integers(-3000, 3000, 4)
        elif kind == 1:
            adc = rng.integers(-32768, 32768, 4)
        elif kind == 2:
            adc = rng.choice([-32768, 32767], 4)
        else:
            adc = np.zeros(4, int)
        _, i, c = em.step(adc)
        ins.append(i)
        cyc.append(c)
    ins, cyc = np.array(ins), np.array(cyc)
    print(f"   cortex-m4 amb_ctrl_step: {ins.mean():.0f} instructions per step "
          f"(min {ins.min()}, max {ins.max()}, emulated), ~{cyc.mean():.0f} cycles estimated "
          f"(min {cyc.min()}, max {cyc.max()})")
    print(f"   anchor TI DCL ~{DCL_ANCHOR_CYCLES} cycles for 4 channels: ratio ours/DCL = "
          f"{cyc.mean() / DCL_ANCHOR_CYCLES:.2f} (goal < 0.5); ours/goal {GOAL_CYCLES} = "
          f"{cyc.mean() / GOAL_CYCLES:.2f}; per channel ~{cyc.mean() / 4:.0f} cycles vs DCL "
          f"~{DCL_ANCHOR_CYCLES / 4:.0f}")
    fl = step_floor_cycles(n_sections)
    print(f"   contract floor (hil.target.m4_floor: perfect code, only the operations the fixed-point "
          f"contract requires) {fl.total} cycles = arithmetic {fl.arithmetic} + memory "
          f"{fl.memory} + coefficients {fl.coefficients} + entry/exit {fl.entry_exit}; ours/floor "
          f"= {cyc.mean() / fl.total:.2f}; goal/floor = {GOAL_CYCLES / fl.total:.2f}")
    if GOAL_CYCLES < fl.total:
        below = [s for s in range(5) if step_floor_cycles(s).total <= GOAL_CYCLES]
        print(f"   the goal {GOAL_CYCLES} is below the floor: no code meets it under this "
              f"contract; the floor fits it only with at most {max(below)} notch sections per "
              f"channel (floor {step_floor_cycles(max(below)).total})"
              if below else f"   the goal {GOAL_CYCLES} is below the floor of any notch count")


def _m4_typical(cfg, tmp: Path) -> tuple[float, float]:
    """Mean (instructions, cycles) of amb_ctrl_step for typical non-saturating input."""
    from codegen.render import render_firmware
    from hil.target.cross import M4Emulator, link_m4_image
    render_firmware(cfg, tmp / "g")
    em = M4Emulator(link_m4_image(tmp / "g", tmp / "o"))
    rng = np.random.default_rng(1)
    ins, cyc = [], []
    for _ in range(300):
        _, i, c = em.step(rng.integers(-3000, 3000, 4))
        ins.append(i)
        cyc.append(c)
    return float(np.mean(ins)), float(np.mean(cyc))


def _m4_breakdown(tmp: Path) -> None:
    from codegen.config import default_config
    from hil.target.cross import CROSS_CC
    if shutil.which(CROSS_CC) is None:
        return
    try:
        import unicorn  # noqa: F401
    except ImportError:
        return
    base = default_config()
    r = {g: _m4_typical(base.replace(notch={"grades": g}), tmp / f"g{g}") for g in (0, 2, 4)}
    per_sec = [(r[4][k] - r[0][k]) / (4 * 4) for k in (0, 1)]
    print(f"   cortex-m4 typical step (|adc| < 3000): 0 grades {r[0][1]:.0f} cycles, 2 grades "
          f"{r[2][1]:.0f}, 4 grades {r[4][1]:.0f} ({r[0][0]:.0f}/{r[2][0]:.0f}/{r[4][0]:.0f} "
          f"instructions)")
    print(f"   where they go: one DF1 section ~{per_sec[1]:.1f} cycles ({per_sec[0]:.1f} "
          f"instructions) per channel (DCL ~27); PID + input/output + call ~{r[0][1] / 4:.1f} "
          f"cycles per channel (DCL ~65 for the PID alone)")
    fl = {g: step_floor_cycles(g) for g in r}
    sec_floor = (fl[4].total - fl[0].total) / (4 * 4)
    print(f"   against the contract floor: 0/2/4 grades {r[0][1] / fl[0].total:.2f}x/"
          f"{r[2][1] / fl[2].total:.2f}x/{r[4][1] / fl[4].total:.2f}x (floors {fl[0].total}/"
          f"{fl[2].total}/{fl[4].total}); one section {per_sec[1]:.1f} vs floor {sec_floor:.1f} "
          f"cycles per channel")


def run() -> None:
    from codegen.config import default_config
    from codegen.render import render_firmware
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        gen = tmp / "generated"
        render_firmware(default_config(), gen)
        _host_callgrind(gen, tmp)
        _m4(gen, tmp, default_config().notch.grades)
        _m4_breakdown(tmp)
