"""The split loops (codegen.envloop) against the analysis's whole loop (codegen.analysis): the
same eigenvalues, participations and flag branch, for several boards, speeds and notches.

Tolerances, measured: the flag branch's frequency and damping agree to 4e-15 relative (Hz) and
8e-15 (damping ratio), every participation to 5e-14; the eigenvalues away from the pure delay
states (|z| > 1e-6; below that ``log|z|`` of a numerically zero eigenvalue is noise) to 3e-13 of
their magnitude."""
import numpy as np
import pytest

from codegen import analysis as an
from codegen.config import default_config, paper_design
from codegen.envloop import SplitLoops

PAPER = paper_design(default_config())
CASES = [
    ("paper design", PAPER),
    ("one grade, fractional delay", PAPER.replace(notch={"grades": 1},
                                                  effects={"delay_s": 3.7e-5})),
    ("no notch, 5 kHz, softening", PAPER.replace(notch={"grades": 0}, controller={
        "fs_hz": 5000.0, "derivative_filter_hz": 2000.0}, effects={"kk_drop_at_rated": 0.1})),
    ("second mode", PAPER.replace(effects={"second_mode_hz": 2300.0,
                                           "second_mode_damping_ratio": 0.01,
                                           "second_mode_gain_per_kg": 0.05})),
]


@pytest.mark.parametrize("name,cfg", CASES, ids=[c[0] for c in CASES])
def test_split_loops_give_the_analysis_modes(name, cfg):
    sl = SplitLoops(cfg)
    fs = cfg.controller.fs_hz
    worst = {"f": 0.0, "z": 0.0, "p": 0.0, "s": 0.0}
    for v in (0.0, 10000.0, 20000.0):
        for f in (None, 1040.0, 1100.0):
            a, b = an.loop_modes(cfg, v, f), sl.modes(v, f)
            assert a.s.shape == b.s.shape
            keep = np.abs(np.exp(a.s / fs)) > 1e-6
            for x in a.s[keep]:
                worst["s"] = max(worst["s"], np.min(np.abs(b.s - x)) / abs(x))
            fa, fb = a.mode(a.flag_index()), b.mode(b.flag_index())
            worst["f"] = max(worst["f"], abs(fa.freq_hz - fb.freq_hz) / fa.freq_hz)
            worst["z"] = max(worst["z"], abs(fa.damping_ratio - fb.damping_ratio))
            worst["p"] = max(worst["p"], max(abs(fa.participation[k] - fb.participation[k])
                                             for k in fa.participation))
            assert sl.flag_damping(v, f) == pytest.approx(fa.damping_ratio, abs=1e-13)
    print(name, worst)
    assert worst["f"] < 4e-14 and worst["z"] < 8e-14 and worst["p"] < 5e-13
    assert worst["s"] < 3e-12


def test_split_loops_refuse_cross_feedback():
    cfg = PAPER.replace(schedule={"cross_fraction": [0.2]})
    with pytest.raises(ValueError, match="cross feedback"):
        SplitLoops(cfg).modes(10000.0)
    assert SplitLoops(cfg).modes(0.0).s.size          # no cross feedback at standstill
