"""Blind tests: a seeded generator hides one cause (or none) of docs/formats.md in the
true plant, the virtual rig (``hil.sim.rig``, the compiled firmware in the loop) writes a measurement
set, and only the directory goes to ``diagnose`` (with the design config the firmware was built
from). The cause must be named and its parameter recovered within 10 % (a delay within 10 % or
5 us).

Sizes: each range sits clearly above the detection limit for 2 s records at three speeds with
20 nm rms sensor noise and 0.2 A rms random excitation (the rig's defaults): at the lower end of
every range the candidate's drop of chi2 is far above the selection thresholds (BIC, the 2.71
likelihood-ratio boundary for one-sided parameters, and the 1 % systematic floor), although for
local effects (env_damping at the ENV peak, negative_stiffness at low frequency)
``error_nominal`` itself can stay near 1.1-1.4. The ranges also keep the loop stable at all three
speeds (a J2z above 1.2x or a kk below 0.83x destabilizes the 12000 rpm whirl; the rig refuses
unstable loops).

Two sets, each covering every cause twice and the null case twice: the built-in default design
at the issue's speeds 0, 10000 and 20000 rpm (``test_blind_default_board_at_default_speeds``),
and a pinned test design (``synth_config``: no integral action, stable to ~12500 rpm) at 0, 6000
and 12000 rpm, where larger effect sizes stay stable.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hil.ident.candidates import CAUSES
from hil.ident.decision import FIT_TOL
from hil.ident.diagnose import diagnose_path
from hil.sim.rig import run_rig

from test_diagnose_synth import SPEEDS, synth_config

DESIGN = synth_config()
ORDER = CAUSES + ("none",)


# cause -> (config section, key, how the size is drawn): ("abs", lo, hi) a value uniform in
# [lo, hi]; ("rel", down, up) the nominal value times a factor uniform in the down (lo, hi) or
# the up (lo, hi) range, the side drawn at random (one range: one side only). The second mode is
# drawn in the same way for both designs (second_mode_truth).
SYNTH_RANGES = {
    "delay": ("effects", "delay_s", ("abs", 15e-6, 60e-6)),
    "amplifier_bandwidth": ("bearing", "amplifier_bandwidth_hz", ("abs", 1500.0, 3000.0)),
    "env_stiffness": ("rotor", "kk_Nm_per_rad", ("rel", (1 / 1.12, 1 / 1.06), (1.06, 1.12))),
    "env_damping": ("rotor", "kv_Nms_per_rad", ("rel", (0.25, 0.4), (2.5, 6.0))),
    "disk_polar_inertia": ("rotor", "J2z_kgm2", ("rel", (0.55, 0.8), (1.1, 1.18))),
    "speed_softening": ("effects", "kk_drop_at_rated", ("abs", 0.1, 0.3)),
    "negative_stiffness": ("bearing", "kx_N_per_m", ("rel", (1 / 1.25, 1 / 1.1), (1.1, 1.25))),
    "current_gain": ("bearing", "ki_N_per_A", ("rel", (1 / 1.2, 1 / 1.07), (1.07, 1.2))),
}


def draw_truth(design, ranges, rng: np.random.Generator, cause: str):
    """(true parameters, true config) of one cause drawn from a range table."""
    up = bool(rng.integers(2))
    if cause == "none":
        return {}, design
    if cause == "second_mode":
        p = {"second_mode_hz": float(rng.uniform(300.0, 1800.0)),
             "second_mode_damping_ratio": float(rng.uniform(0.01, 0.05)),
             "second_mode_gain_per_kg": float((1 if up else -1) * rng.uniform(0.004, 0.01))}
        return p, design.replace(effects=p)
    sec, key, how = ranges[cause]
    if how[0] == "abs":
        value = float(rng.uniform(how[1], how[2]))
    else:
        lo, hi = how[1] if len(how) == 2 else (how[2] if up else how[1])
        value = getattr(getattr(design, sec), key) * float(rng.uniform(lo, hi))
    p = {key: value}
    return p, design.replace(**{sec: p})


def hidden_truth(seed: int):
    """(cause, true parameters, true config) for a seed: the cause cycles through the list (so
    every ten seeds cover each cause once and the null case), the size is random in its range."""
    cause = ORDER[seed % len(ORDER)]
    p, cfg = draw_truth(DESIGN, SYNTH_RANGES, np.random.default_rng(1000 + seed), cause)
    return cause, p, cfg


def _check_recovered(cause, truth, got):
    for k, v in truth.items():
        assert k in got, (cause, k, got)
        if k == "delay_s":
            assert abs(got[k] - v) <= max(0.1 * v, 5e-6), (k, v, got[k])
        else:
            assert abs(got[k] - v) <= 0.1 * abs(v), (k, v, got[k])


def _check_diagnosis(seed, cause, truth, dg):
    """The hidden cause is named, its parameters recovered, and the gain is consistent."""
    assert dg.cause == cause, (seed, cause, truth, dg.cause, dg.parameters,
                               [(c.cause, c.error, c.lr) for c in dg.candidates[:3]])
    if cause == "none":
        assert dg.parameters == {}
        assert dg.error_nominal ** 2 < 1.25
        return
    _check_recovered(cause, truth, dg.parameters)
    assert dg.error_extended ** 2 < 1.25 and dg.error_nominal > dg.error_extended
    assert dg.gain == pytest.approx(dg.error_nominal / dg.error_extended)


def tiered(seeds, fast_parity: int):
    """The seeds with the slow marker on all but one cycle's seeds of one parity: the fast tier
    diagnoses every cause (and the null case) once over the two sets together, half here (even
    cause index) and half in the other set (odd); the slow tier runs every cause twice per set."""
    return [s if s < len(ORDER) and s % 2 == fast_parity else pytest.param(s, marks=pytest.mark.slow)
            for s in seeds]


SEEDS = tiered(range(2 * len(ORDER)), 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_blind_cause_is_named_and_recovered(seed, tmp_path):
    cause, truth, true_cfg = hidden_truth(seed)
    d = run_rig(true_cfg, tmp_path / "set", speeds_rpm=SPEEDS, duration_s=2.0, seed=seed,
                design_cfg=DESIGN)
    dg = diagnose_path(d, DESIGN, with_design_effect=False)      # the directory only
    _check_diagnosis(seed, cause, truth, dg)


def test_combined_effects_are_not_a_confident_single_cause(tmp_path):
    true_cfg = DESIGN.replace(effects={"delay_s": 40e-6},
                              rotor={"kk_Nm_per_rad": 0.9 * DESIGN.rotor.kk_Nm_per_rad})
    d = run_rig(true_cfg, tmp_path / "set", speeds_rpm=SPEEDS, seed=77, design_cfg=DESIGN)
    dg = diagnose_path(d, DESIGN, with_design_effect=False)
    # not a confident single cause: "unexplained", the best single cause and its residual ...
    assert dg.cause == "unexplained"
    assert dg.best is not None and dg.best.cause in ("delay", "env_stiffness")
    assert dg.best.error > math.sqrt(1.25)
    assert any("leaves error" in w for w in dg.warnings)
    js = dg.to_json()
    assert js["best_candidate"] == dg.best.cause
    # ... and the pair fitted jointly, which explains the data; extended.toml applies both
    assert sorted(js["combination"]["causes"]) == ["delay", "env_stiffness"]
    p = js["parameters"]
    assert abs(p["delay_s"] - 40e-6) < 4e-6
    assert abs(p["kk_Nm_per_rad"] / (0.9 * DESIGN.rotor.kk_Nm_per_rad) - 1) < 0.1
    assert js["error_extended"] ** 2 < 1.25
    assert dg.extended.effects.delay_s == pytest.approx(p["delay_s"])


@pytest.mark.parametrize("f2_hz", [4800.0, 20000.0])
def test_second_mode_outside_the_band_is_none(f2_hz, tmp_path):
    """A bending mode above the analysed band (15 Hz - 0.45 fs = 4500 Hz) leaves only its
    quasi-static tail in it: the data are the design model's within the noise, so the answer is
    ``none``, never a wrong cause. At 4800 Hz the tail is visible to the second-mode fit (Delta
    chi2 38-52 over seeds 5-7) but far below the 1 % floor of the selection (about 450); at
    20 kHz it is nothing."""
    true_cfg = DESIGN.replace(effects={"second_mode_hz": f2_hz, "second_mode_damping_ratio": 0.02,
                                       "second_mode_gain_per_kg": 0.005})
    d = run_rig(true_cfg, tmp_path / "set", speeds_rpm=SPEEDS, seed=5, design_cfg=DESIGN)
    dg = diagnose_path(d, DESIGN, with_design_effect=False)
    assert dg.cause == "none", (dg.cause, dg.parameters, [(c.cause, c.lr) for c in dg.candidates])
    assert dg.error_nominal ** 2 <= FIT_TOL
    assert not any(c.significant for c in dg.candidates)


# ---------------------------------------------------------------------------------------------
# The built-in default design at the default speeds 0, 10000, 20000 rpm (the setting):
# every cause twice and the null case twice. The default's stability margin at 20000 rpm is
# small (the backward ENV branch has zeta ~0.003 there), so each range is chosen inside the band
# that keeps all three speeds loop-stable (a kk 7 % low, an amplifier corner of 1.5 kHz, a delay
# of 45 us, a speed softening of 0.02, a J2z 20 % high or a kv below 0.3 Nms/rad destabilize it:
# codegen.analysis.closed_loop_poles), and every drawn truth is checked to be stable before the
# rig runs (a generator bug fails loudly instead of being skipped).
DEFAULT_SPEEDS = (0.0, 10000.0, 20000.0)


DEFAULT_RANGES = {
    "delay": ("effects", "delay_s", ("abs", 10e-6, 35e-6)),
    "amplifier_bandwidth": ("bearing", "amplifier_bandwidth_hz", ("abs", 2200.0, 3400.0)),
    "env_stiffness": ("rotor", "kk_Nm_per_rad", ("rel", (1.05, 1.15))),
    "env_damping": ("rotor", "kv_Nms_per_rad", ("rel", (0.6, 0.75), (2.5, 6.0))),
    "disk_polar_inertia": ("rotor", "J2z_kgm2", ("rel", (0.6, 0.85), (1.04, 1.08))),
    "speed_softening": ("effects", "kk_drop_at_rated", ("abs", 0.006, 0.015)),
    "negative_stiffness": ("bearing", "kx_N_per_m", ("rel", (0.8, 0.9), (1.1, 1.25))),
    "current_gain": ("bearing", "ki_N_per_A", ("rel", (0.85, 0.93), (1.07, 1.2))),
}


def hidden_truth_default(seed: int):
    from codegen.analysis import closed_loop_poles
    from codegen.config import default_config
    D = default_config()
    cause = ORDER[seed % len(ORDER)]
    p, true_cfg = draw_truth(D, DEFAULT_RANGES, np.random.default_rng(5000 + seed), cause)
    worst = max(closed_loop_poles(true_cfg, v).real.max() for v in DEFAULT_SPEEDS)
    assert worst < 0, f"generator bug: seed {seed} ({cause} {p}) is unstable: Re s = {worst:.2f}"
    return cause, p, true_cfg, D


DEFAULT_SEEDS = tiered(range(2 * len(ORDER)), 1)


@pytest.mark.parametrize("seed", DEFAULT_SEEDS)
def test_blind_default_board_at_default_speeds(seed, tmp_path):
    cause, truth, true_cfg, design = hidden_truth_default(seed)
    d = run_rig(true_cfg, tmp_path / "set", speeds_rpm=DEFAULT_SPEEDS, seed=seed,
                design_cfg=design)
    dg = diagnose_path(d, design, with_design_effect=False)      # the directory only
    _check_diagnosis(seed, cause, truth, dg)
