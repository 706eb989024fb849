"""The fixed-point controller against the float design (codegen.discretize).

SNR gate (CMSIS's for Q31 biquads): >= 115 dB away from saturation, measured on the notch
output and on the PID sum before its final rounding to DAC counts (that rounding alone limits
any controller to ~6 dB per DAC bit; it is reported, not gated). The Python model equals the
compiled C bit for bit (test_firmware_bitexact.py), so this holds for the firmware.

Zero input after a transient (no limit cycle, stated bound): the notch nodes settle to a
constant inside the rounding dead band of DF1 at DC, node k within
``floor((0.5 + |2 b0 + b1| |v_(k-1)|) / (1 + a1 + a2))`` LSB of the internal data format
(for the default notch 1, 2, 3, 4 LSB after 1..4 sections, each LSB 2**-input_shift of an ADC
count), the derivative-filter node at exactly 0 (it sees a constant), so P and D round to 0 DAC
counts: the output is exactly 0 without integral action and exactly the held integrator value
with it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from codegen.config import default_config
from codegen.design import design_controller
from codegen.discretize import discretize
from codegen.fixedpoint import FixedPointController
from codegen.quantize import quantize, rround

SNR_GATE_DB = 115.0


def _snr_db(ref, got):
    return 10 * math.log10(np.sum(ref ** 2) / np.sum((got - ref) ** 2))


def _float_reference(dd, entry, x_m):
    """Float notch output (m) and PID sum (A), linear (no saturation), positive sign."""
    p = dd.channels[0].pid
    secs = dd.notch_table[entry].sections
    ef = signal.sosfilt(np.array([list(s.b) + list(s.a) for s in secs]), x_m) if secs else x_m
    uf = (p.kp_A_per_m * ef + np.cumsum(p.ki_ts_A_per_m * ef)
          + signal.lfilter([p.d_b_A_per_m, -p.d_b_A_per_m], [1.0, p.d_a1], ef))
    return ef, uf


def _multisine(fs, n, seed, amp):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    fr = [37.0, 211.0, 640.0, 1003.0, 1095.0, 1187.0, 1460.0]
    x = sum(amp * rng.uniform(0.5, 1.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 6)) for f in fr)
    return np.round(x).astype(np.int32)


@pytest.mark.parametrize("grades,entry", [(2, 19), (2, 0), (2, 50), (0, 19), (4, 19)])
def test_snr_against_float_design(grades, entry):
    cfg = default_config().replace(notch={"grades": grades})
    dd = discretize(design_controller(cfg))
    qd = quantize(dd)
    c = cfg.controller
    adc = _multisine(dd.fs_hz, 12000, seed=grades + entry, amp=500.0)
    m = FixedPointController(qd)
    assert m.set_notch(entry) == 0
    dac, e, u = m.run(np.repeat(adc[:, None], 4, axis=1), trace=True)
    ef, uf = _float_reference(dd, entry, adc * c.adc_m_per_lsb)
    uf_counts = uf / c.dac_A_per_lsb
    # away from saturation: check it
    assert np.abs(dac).max() < qd.dac_max
    assert np.abs(uf).max() < 0.8 * dd.channels[0].pid.output_limit_A
    assert np.abs(np.cumsum(dd.channels[0].pid.ki_ts_A_per_m * ef)).max() < \
        dd.channels[0].pid.integrator_limit_A
    scale = 2.0 ** qd.input_shift / c.adc_m_per_lsb
    for j in range(4):
        if grades:
            assert _snr_db(ef * scale, e[:, j].astype(float)) >= SNR_GATE_DB
        assert _snr_db(uf_counts, u[:, j]) >= SNR_GATE_DB
        # the DAC output itself: limited by the 1-LSB rounding, about 6 dB per bit used
        snr_dac = _snr_db(uf_counts, -dac[:, j].astype(float))
        rms = np.sqrt(np.mean(uf_counts ** 2))
        assert snr_dac > 20 * math.log10(rms / 0.2887) - 1.0


def _deadband_bounds(qd, entry):
    """Largest |DC value| each node can hold under zero input (rounding dead band)."""
    bounds, prev = [0], 0
    for s in qd.notch_table[entry].sections:
        f = 2.0 ** -s.frac_bits
        num = abs(2 * s.b_int[0] + s.b_int[1]) * f
        den = 1.0 + (s.a_int[1] + s.a_int[2]) * f
        prev = math.floor((0.5 + num * prev) / den)
        bounds.append(prev)
    return bounds


def _transient_then_zeros(qd, seed=0):
    rng = np.random.default_rng(seed)
    r = np.round(rng.normal(0, 5000, (2000, 4))).astype(np.int32)
    m = FixedPointController(qd)
    m.run(r)
    return m, m.run(np.zeros((6000, 4), np.int32))


@pytest.mark.parametrize("grades", [0, 2, 4])
def test_zero_input_decays_without_integral(grades):
    cfg = default_config().replace(notch={"grades": grades},
                                   controller={"integral_corner_hz": 0.0})
    qd = quantize(discretize(design_controller(cfg)))
    m, d = _transient_then_zeros(qd, seed=grades)
    assert np.all(d[-3000:] == 0)
    bounds = _deadband_bounds(qd, qd.default_index)
    if grades == 2:
        assert bounds == [0, 1, 2]
    for j in range(4):
        for h, b in zip(m._z[j], bounds):
            assert h[0] == h[1] and abs(h[0]) <= b       # constant, inside the dead band
        assert m._w1[j] == 0


def test_zero_input_holds_integrator():
    qd = quantize(discretize(design_controller(default_config())))
    m, d = _transient_then_zeros(qd, seed=5)
    for j in range(4):
        held = -rround((m._integ[j] >> 32) << (qd.pid_frac_bits + 32 - qd.int_frac_bits),
                       qd.pid_frac_bits)
        assert held != 0                            # the transient did charge it
        assert np.all(d[-3000:, j] == held)
        for h, b in zip(m._z[j], _deadband_bounds(qd, qd.default_index)):
            assert h[0] == h[1] and abs(h[0]) <= b


def test_sign_and_static_gain():
    """Positive displacement gives a negative command; without integral action the static
    gain is -kp * (w1/w2)^(2 grades) in counts, within one DAC count."""
    cfg = default_config().replace(controller={"integral_corner_hz": 0.0})
    dd = discretize(design_controller(cfg))
    qd = quantize(dd)
    c, nt = cfg.controller, cfg.notch
    m = FixedPointController(qd)
    adc = np.full((3000, 4), 1000, np.int32)
    d = m.run(adc)
    assert np.all(d[0] < 0)
    expect = -dd.channels[0].pid.kp_A_per_m * 1000 * c.adc_m_per_lsb \
        * (1 / nt.omega2_ratio) ** (2 * nt.grades) / c.dac_A_per_lsb
    assert np.all(np.abs(d[-1] - expect) <= 1.0)
    # with integral action a constant displacement ramps the command further negative
    m2 = FixedPointController(quantize(discretize(design_controller(default_config()))))
    d2 = m2.run(adc)
    assert d2[-1, 0] < d2[100, 0] < 0
