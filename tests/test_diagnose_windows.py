"""Any rotor: the diagnosis's frequency windows come from the config's model (hil.ident.windows),
checked on the Table 2 rotor and on a second rotor whose ENV sits near 1.9 kHz with other
inertias and its own notch table; end to end, the virtual rig with a hidden delay and diagnose
on that second rotor."""
from __future__ import annotations

import math

import numpy as np
import pytest

from codegen import analysis
from codegen.config import default_config
from hil.ident.candidates import KK_RANGE
from hil.ident.diagnose import diagnose_path
from hil.ident.windows import (NUTATION_CLEARANCE, env_band_hz, env_branches_hz,
                               env_peak_band_hz, free_env_hz, notch_scan_hz)
from hil.sim.rig import run_rig

SPEEDS = (0.0, 10000.0, 20000.0)


def second_rotor():
    """A stiffer, lighter CMG rotor: free-free ENV 1.9 kHz (kk 9e5 Nm/rad, J1e 0.008, J2e 0.03
    kgm^2), a 1850 Hz notch on a 1700-2100 Hz table, the default 10 kHz board."""
    return default_config().replace(
        rotor={"mass_kg": 9.0, "J1e_kgm2": 0.008, "J2e_kgm2": 0.03, "J1z_kgm2": 0.001,
               "J2z_kgm2": 0.05, "kk_Nm_per_rad": 9.0e5},
        notch={"fc1_hz": 1850.0, "table_fc1_min_hz": 1700.0, "table_fc1_max_hz": 2100.0})


ROTORS = {"table2": default_config(), "second": second_rotor()}


def _closed_form_env_hz(cfg) -> float:
    """The damped free-free ENV: ``Jr d'' + kv d' + kk d = 0``, ``1/Jr = 1/J1e + 1/J2e``."""
    r = cfg.rotor
    jr = 1.0 / (1 / r.J1e_kgm2 + 1 / r.J2e_kgm2)
    return math.sqrt(r.kk_Nm_per_rad / jr - (r.kv_Nms_per_rad / (2 * jr)) ** 2) / (2 * math.pi)


@pytest.mark.parametrize("name", list(ROTORS))
def test_windows_follow_the_rotor(name):
    cfg = ROTORS[name]
    f0 = _closed_form_env_hz(cfg)
    # standstill: both branches are the free-free ENV
    assert env_branches_hz(cfg, 0.0) == pytest.approx((f0, f0), abs=1e-6)
    assert free_env_hz(cfg) == pytest.approx(f0, abs=1e-6)
    # the ENV band at standstill holds the ENV of every kk the fit tries: sqrt scaling
    assert env_band_hz(cfg, 0.0) == pytest.approx(
        (f0 * math.sqrt(KK_RANGE[0]), f0 * math.sqrt(KK_RANGE[1])), rel=1e-3)
    for v in SPEEDS:
        lo, hi = env_branches_hz(cfg, v)
        # gyroscopic split: the backward branch falls, the forward one rises with speed
        assert lo <= f0 + 1e-6 <= hi + 2e-6
        band, peak = env_band_hz(cfg, v), env_peak_band_hz(cfg, v)
        flag = analysis.flag_branch(cfg, v)                # the loop's ENV, the notch in place
        assert band[0] <= peak[0] < flag.freq_hz < peak[1] == band[1], (v, band, peak, flag)
        nut = analysis.whirl_modes(cfg, v)["nutation"].freq_hz
        assert peak[0] >= NUTATION_CLEARANCE * nut
    # the fc1 scan: an octave either side of the ENV and the board's table, below Nyquist
    n, nyq = cfg.notch, cfg.controller.fs_hz / 2
    assert notch_scan_hz(cfg) == pytest.approx(
        (min(n.table_fc1_min_hz, f0 / 2), min(max(n.table_fc1_max_hz, 2 * f0),
                                              nyq / n.omega2_ratio)), rel=1e-5)
    assert notch_scan_hz(cfg)[1] * n.omega2_ratio < nyq


def test_the_second_rotor_is_a_different_rotor():
    """The second rotor's windows share nothing with the Table 2 rotor's: its ENV band starts
    above the Table 2 ENV and its fc1 scan is another range."""
    a, b = ROTORS["table2"], ROTORS["second"]
    assert free_env_hz(b) == pytest.approx(1900.0, abs=5.0)
    assert env_band_hz(b, 0.0)[0] > free_env_hz(a)
    assert notch_scan_hz(b)[0] > notch_scan_hz(a)[0] + 300.0


def test_second_rotor_hidden_delay_end_to_end(tmp_path):
    """The virtual rig on the second rotor with 30 us of hidden delay at 0, 10000, 20000 rpm:
    diagnose names the delay and recovers it, the ENV resonance is read where the rotor has it
    (within 1 Hz of the loop's flag branch, the analysis), and the stable notch band is found
    around the design's notch."""
    cfg = ROTORS["second"]
    d = run_rig(cfg.replace(effects={"delay_s": 3e-5}), tmp_path / "set", speeds_rpm=SPEEDS,
                seed=3, design_cfg=cfg)
    dg = diagnose_path(d, cfg)
    assert dg.cause == "delay", (dg.cause, dg.parameters)
    assert dg.parameters["delay_s"] == pytest.approx(3e-5, rel=0.1)
    assert dg.error_extended ** 2 < 1.25
    for row in dg.env:
        flag = analysis.flag_branch(dg.extended, row["speed_rpm"])
        assert abs(row["measured_hz"] - flag.freq_hz) < 1.0, row
        assert abs(row["extended_hz"] - flag.freq_hz) < 1.0, row
    lo, hi = dg.design_effect["extended"]["stable_fc1_band_hz"]
    assert lo < cfg.notch.fc1_hz < hi
    # every line of each speed's ENV band was kept (not every second one)
    for s in dg.data.speeds:
        inb = (s.f_hz >= s.env_band_hz[0]) & (s.f_hz <= s.env_band_hz[1])
        assert np.all(np.diff(s.f_hz[inb]) < 1.5 * (s.frf.f_hz[1] - s.frf.f_hz[0]))


@pytest.mark.slow
def test_second_rotor_null_case(tmp_path):
    cfg = ROTORS["second"]
    d = run_rig(cfg, tmp_path / "set", speeds_rpm=SPEEDS, seed=4, design_cfg=cfg)
    dg = diagnose_path(d, cfg, with_design_effect=False)
    assert dg.cause == "none", (dg.cause, dg.parameters)
