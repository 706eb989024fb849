"""Diagnosis speed: every candidate fitted for three speeds (goal: under 30 s), measured on a rig
set (compiled firmware in the loop, 2 s per speed), next to the parts that are not the fit."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

GOAL_S = 30.0


def run() -> None:
    from codegen.config import default_config
    from hil.ident import diagnose as dg
    from hil.ident.measurement import read_measurement
    from hil.sim.rig import run_rig

    design = default_config().replace(controller={"integral_corner_hz": 0.0,
                                                  "derivative_filter_hz": 1500.0},
                                      notch={"q_factor": 0.25, "feedback_k": 0.8})
    speeds = (0.0, 6000.0, 12000.0)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        d = run_rig(design.replace(effects={"delay_s": 40e-6}), Path(tmp) / "set",
                    speeds_rpm=speeds, seed=3, design_cfg=design)
        t_rig = time.perf_counter() - t0
        t0 = time.perf_counter()
        ms = read_measurement(d)
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = dg.diagnose(ms, design, with_design_effect=False)
        t_fit = time.perf_counter() - t0
        t0 = time.perf_counter()
        dg.design_effect(design, res.extended, list(speeds))
        t_design = time.perf_counter() - t0
        # the same fit with the general (per-line solve) frequency response, for the ratio
        from codegen.lti import freqresp
        from codegen.model import sampled_plant
        import numpy as np
        P = sampled_plant(design.replace(effects={"delay_s": 40e-6}), 6000.0)
        f = res.data.speeds[1].f_hz
        n = 30
        t0 = time.perf_counter()
        for _ in range(n):
            freqresp(P, f)
        t_gen = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for _ in range(n):
            dg.plant_freqresp(P, f)
        t_fast = (time.perf_counter() - t0) / n
        H1, H2 = freqresp(P, f), dg.plant_freqresp(P, f)
        err = float(np.abs(H1 - H2).max() / np.abs(H1).max())
        # the built-in default design at the default speeds (0, 10000, 20000 rpm)
        dflt = default_config()
        d2 = run_rig(dflt.replace(effects={"delay_s": 25e-6}), Path(tmp) / "set2", seed=3,
                     design_cfg=dflt)
        ms2 = read_measurement(d2)
        t0 = time.perf_counter()
        res2 = dg.diagnose(ms2, dflt, with_design_effect=False)
        t_fit2 = time.perf_counter() - t0
    evals = sum(c.n_evals for c in res.candidates)
    print(f"   rig (3 speeds x 2 s, compiled firmware)   {t_rig:7.2f} s")
    print(f"   read + validate                           {t_read:7.2f} s")
    print(f"   FRF + all {len(res.candidates)} candidates, 3 speeds       {t_fit:7.2f} s   "
          f"goal {GOAL_S:.0f} s  ratio {t_fit / GOAL_S:.2f}  ({evals} plant evaluations, "
          f"{res.data.n_real} residuals; cause {res.cause}, delay_s {res.parameters.get('delay_s', 0):.4g})")
    print(f"   same, built-in default at 0/10000/20000   {t_fit2:7.2f} s   "
          f"goal {GOAL_S:.0f} s  ratio {t_fit2 / GOAL_S:.2f}  (cause {res2.cause}, "
          f"delay_s {res2.parameters.get('delay_s', 0):.4g}, true 2.5e-05)")
    print(f"   design effect (stable band, flag branch)  {t_design:7.2f} s")
    print(f"   plant FRF at {len(f)} lines: general {t_gen * 1e3:.2f} ms, structured "
          f"{t_fast * 1e3:.2f} ms, speed-up {t_gen / t_fast:.1f}x, max rel diff {err:.1e}")
