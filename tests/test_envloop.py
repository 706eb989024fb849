"""The split loops (codegen.envloop) against the analysis's whole loop (codegen.analysis): the
same eigenvalues, participations and flag branch, for several boards, speeds and notches.

Measured agreement: the flag branch's frequency 3.6e-15 relative, its damping ratio 7.4e-15,
every participation 4.4e-14, every eigenvalue 8.6e-15 as ``z`` (``log z`` has its branch cut on
the negative real axis, where the derivative filter's poles sit); the tolerances are ten times
that."""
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
            za, zb = np.exp(a.s / fs), np.exp(b.s / fs)   # z: no branch cut at angle pi
            for x in za:
                worst["s"] = max(worst["s"], np.min(np.abs(zb - x)))
            fa, fb = a.mode(a.flag_index()), b.mode(b.flag_index())
            worst["f"] = max(worst["f"], abs(fa.freq_hz - fb.freq_hz) / fa.freq_hz)
            worst["z"] = max(worst["z"], abs(fa.damping_ratio - fb.damping_ratio))
            worst["p"] = max(worst["p"], max(abs(fa.participation[k] - fb.participation[k])
                                             for k in fa.participation))
            assert sl.flag_damping(v, f) == pytest.approx(fa.damping_ratio, abs=1e-13)
    print(name, worst)
    assert worst["f"] < 4e-14 and worst["z"] < 8e-14 and worst["p"] < 5e-13
    assert worst["s"] < 9e-14


def test_split_loops_refuse_cross_feedback():
    cfg = PAPER.replace(schedule={"cross_fraction": [0.2]})
    with pytest.raises(ValueError, match="cross feedback"):
        SplitLoops(cfg).modes(10000.0)
    assert SplitLoops(cfg).modes(0.0).s.size          # no cross feedback at standstill
