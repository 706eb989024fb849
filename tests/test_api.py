"""codegen.api and `plant --full`: the same plant and controller as the modules that build
them, the loops checked against codegen.lti's closed loop, and the margins checked by what they
claim (the loop gain scaled by a gain margin puts a closed-loop pole on the unit circle; the
disk margin recomputed from the loop's frequency response)."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from codegen import api
from codegen.config import to_toml
from codegen.discretize import discrete_controller_ss
from codegen.lti import feedback_closed_loop
from codegen.model import continuous_plant, sampled_plant

SPEED = 12000.0


@pytest.fixture(scope="module")
def setup():
    cfg = api.load()
    dd = api.design(cfg)
    return cfg, dd, api.loops(cfg, SPEED, dd)


def test_plant_and_controller_are_the_modules_own(setup):
    cfg, dd, lp = setup
    ref = sampled_plant(cfg, SPEED)
    P = api.plant(cfg, SPEED)
    assert P.dt == ref.dt_s
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(P, name), getattr(ref, name))
    assert list(P.input_labels) == list(ref.inputs)
    Pc = api.plant(cfg, SPEED, sampled=False)
    np.testing.assert_array_equal(Pc.A, continuous_plant(cfg, SPEED).A)
    assert Pc.dt == 0
    k = discrete_controller_ss(dd, speed_rpm=SPEED)
    K = api.controller(dd, SPEED)
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(K, name), getattr(k, name))
    assert K.dt == k.dt_s


def test_loop_poles_match_the_closed_loop_of_codegen_lti(setup):
    cfg, dd, lp = setup
    ref = feedback_closed_loop(sampled_plant(cfg, SPEED), discrete_controller_ss(dd, speed_rpm=SPEED))
    want = np.sort_complex(np.linalg.eigvals(ref.A))
    got = np.sort_complex(lp.T.poles())
    # the same spectrum, from python-control's interconnection (measured agreement ~1e-12)
    assert np.max(np.abs(np.abs(got[-10:]) - np.abs(want[-10:]))) < 1e-9
    assert np.max(np.abs(want)) < 1.0
    f = np.array([10.0, 300.0, 1095.0, 3000.0])
    w = 2 * np.pi * f
    S = lp.S.frequency_response(w).complex
    T = lp.T.frequency_response(w).complex
    np.testing.assert_allclose(S + T, np.broadcast_to(np.eye(4)[:, :, None], S.shape), atol=1e-9)


def _max_radius(cfg, dd, k: float, channel: int = 0) -> float:
    K = discrete_controller_ss(dd, speed_rpm=SPEED)
    C, D = K.C.copy(), K.D.copy()
    C[channel] *= k
    D[channel] *= k
    cl = feedback_closed_loop(sampled_plant(cfg, SPEED), replace(K, C=C, D=D))
    return float(np.max(np.abs(np.linalg.eigvals(cl.A))))


def test_gain_margins_are_where_the_loop_goes_unstable(setup):
    cfg, dd, lp = setup
    (m,) = api.margins(lp, "xa")
    assert 0 < m.gain_margin_low < 1 < m.gain_margin_high < np.inf
    # just inside both margins the loop is stable, just outside it is not
    assert _max_radius(cfg, dd, m.gain_margin_low * 1.003) < 1.0 < _max_radius(cfg, dd, m.gain_margin_low * 0.997)
    assert _max_radius(cfg, dd, m.gain_margin_high * 0.997) < 1.0 < _max_radius(cfg, dd, m.gain_margin_high * 1.003)
    assert 0 < m.phase_margin_deg < 180 and m.gain_crossover_hz > 0


def test_disk_margin_from_the_frequency_response(setup):
    cfg, dd, lp = setup
    (m,) = api.margins(lp, "xb")
    f = api.margin_frequencies_hz(cfg.controller.fs_hz)
    H = lp.channel_loop("xb").frequency_response(2 * np.pi * f).complex.ravel()
    alpha = 1.0 / np.max(np.abs((1 - H) / (1 + H)) / 2)      # (S - T)/2 = (1 - L)/(2 (1 + L))
    assert m.disk_margin == pytest.approx(alpha, rel=1e-9)
    # the disk's real-axis intercepts give its gain margin
    assert m.disk_gain_margin_db == pytest.approx(20 * np.log10((1 + alpha / 2) / (1 - alpha / 2)), rel=1e-9)


def test_bad_speed_and_channel_are_input_errors(setup):
    from codegen.errors import InputError
    cfg, dd, lp = setup
    with pytest.raises(InputError, match="rotor.max_speed_rpm"):
        api.plant(cfg, 1e6)
    with pytest.raises(InputError, match="channel"):
        lp.channel_loop("za")


@pytest.mark.parametrize("delay_s", [0.0, 3e-5])
def test_plant_full_is_the_sampled_plant(tmp_path, delay_s):
    cfg = api.load(overrides=[f"effects.delay_s={delay_s!r}"])
    path = tmp_path / "c.toml"
    path.write_text(to_toml(cfg))
    p = subprocess.run([sys.executable, "-m", "codegen", "plant", "--rpm", "6000", "--full",
                        "--config", str(path)], capture_output=True, text=True, check=True)
    d = json.loads(p.stdout)
    ref = sampled_plant(cfg, 6000.0)
    for name in "ABCD":
        np.testing.assert_array_equal(np.array(d[name]), getattr(ref, name))
    assert d["states"] == list(ref.states) and d["inputs"] == list(ref.inputs)
    assert d["outputs"] == list(ref.outputs) and d["speed_rpm"] == 6000.0
    assert d["dt_s"] == ref.dt_s
    line = ref.delay
    assert d["delay"] == {"n_physical": line.n_physical, "n_inputs": 4, "samples": line.samples,
                          "fraction_s": line.fraction_s, "blocks": line.blocks}
    assert d["delay"]["blocks"] == (2 if delay_s else 1)
    n = d["delay"]["n_physical"] + d["delay"]["blocks"] * 4
    assert len(d["A"]) == n
    # the same keys as plant --json, plus the two of the full plant
    q = subprocess.run([sys.executable, "-m", "codegen", "plant", "--rpm", "6000", "--json"],
                       capture_output=True, text=True, check=True)
    assert set(d) == set(json.loads(q.stdout)) | {"dt_s", "delay"}
