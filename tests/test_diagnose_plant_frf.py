"""The diagnosis's fast plant frequency response (hil.ident.diagnose.plant_freqresp: the delay line
eliminated exactly, the physical part diagonalized once) against two independent computations:
the general per-line solve of codegen.lti.freqresp and python-control's frequency response."""
from __future__ import annotations

import control
import numpy as np
import pytest

from codegen.lti import freqresp
from codegen.model import sampled_plant
from hil.ident.diagnose import plant_freqresp

from test_diagnose_synth import synth_config

DESIGN = synth_config()


@pytest.mark.parametrize("delay_s", [0.0, 3.7e-5, 2.5e-4])      # none, fractional, 2.5 samples
@pytest.mark.parametrize("speed_rpm", [0.0, 12000.0])
def test_fast_plant_response_equals_two_independent_ones(delay_s, speed_rpm):
    ss = sampled_plant(DESIGN.replace(effects={"delay_s": delay_s}), speed_rpm)
    f = np.linspace(15.0, 4500.0, 157)
    fast = plant_freqresp(ss, f)
    scale = np.abs(fast).max()
    assert np.abs(fast - freqresp(ss, f)).max() < 1e-9 * scale
    pc = control.ss(ss.A, ss.B, ss.C, ss.D, ss.dt_s)
    ref = np.moveaxis(pc.frequency_response(2 * np.pi * f).complex, -1, 0)   # (nf, out, in)
    assert np.abs(fast - ref).max() < 1e-9 * scale
