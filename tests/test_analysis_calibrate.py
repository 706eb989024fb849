"""The paper's parameter evaluation, checked by round trips through the model."""
import pytest

from codegen import analysis as an
from codegen.config import default_config, load_config, to_toml

CFG = default_config()


def test_kk_round_trip_from_synthetic_f_p1():
    kk_true = 480000.0
    c = CFG.replace(rotor={"kk_Nm_per_rad": kk_true}, notch={"grades": 0})
    f_p1 = an.env_pole(c, 0.0).freq_hz
    assert an.kk_for_env_frequency(CFG, f_p1) == pytest.approx(kk_true, rel=1e-5)


def test_free_rotor_kk_matches_closed_form():
    r = CFG.rotor
    kk = an.kk_for_env_frequency(CFG, 1140.0, loop=False)
    # f = sqrt(kk (1/J1e + 1/J2e)) / (2 pi)  ->  kk = (2 pi f)^2 / (1/J1e + 1/J2e)
    expect = (2 * 3.141592653589793 * 1140.0) ** 2 / (1 / r.J1e_kgm2 + 1 / r.J2e_kgm2)
    assert kk == pytest.approx(expect, rel=1e-4)


def test_calibration_round_trip_recovers_kk_and_kv(tmp_path):
    """Make a 'measurement' from a known rotor (f_p1 and the upper band edge), calibrate the
    default config against it, and get the rotor back."""
    kk_true, kv_true = 470000.0, 0.6
    truth = CFG.replace(rotor={"kk_Nm_per_rad": kk_true, "kv_Nms_per_rad": kv_true})
    f_p1 = an.env_pole(truth.replace(notch={"grades": 0}), 0.0).freq_hz
    lo, hi = an.stable_fc1_band(truth, 0.0, step_hz=10.0, tol_hz=0.01)
    cal = an.calibrate(CFG, f_p1_hz=f_p1, band=(lo, hi))
    assert cal.kk == pytest.approx(kk_true, rel=1e-4)
    assert cal.kv == pytest.approx(kv_true, rel=2e-2)
    assert abs(cal.residual_f_p1_hz) < 0.01
    assert abs(cal.residual_band_hz[1]) < 0.5
    # the calibrated config is a valid config file
    p = tmp_path / "calibrated.toml"
    p.write_text(to_toml(cal.config))
    back = load_config(p)
    assert back.rotor.kk_Nm_per_rad == cal.kk and back.rotor.kv_Nms_per_rad == cal.kv


def test_free_rotor_env_pole_closed_form():
    r = CFG.rotor
    inv_jr = 1 / r.J1e_kgm2 + 1 / r.J2e_kgm2
    a = r.kv_Nms_per_rad * inv_jr / 2
    expect = complex(-a, (r.kk_Nm_per_rad * inv_jr - a * a) ** 0.5)
    assert abs(an.free_rotor_env_pole(CFG) - expect) < 1e-9 * abs(expect)
