"""The paper's numbers are defined once (codegen.paper) and the default config starts from them."""
from __future__ import annotations

from codegen import paper
from codegen.config import default_config


def test_measured_numbers_as_printed():
    m = paper.MEASURED
    assert m["f_p1"].value == 1140.0 and m["f_p1"].unit == "Hz"
    assert (m["stable_band_lo"].value, m["stable_band_hi"].value) == (1046.0, 1120.0)
    assert m["stable_band_lo"].get("grades") == 1          # the paper's text: one grade
    assert (m["optimum_band_lo"].value, m["optimum_band_hi"].value) == (1060.0, 1120.0)
    assert m["residual_env_0rpm"].value == 1119.0 and m["residual_env_0rpm"].get("fc1_hz") == 1095.0
    assert m["residual_env_10000rpm"].value == 1076.0
    assert m["residual_env_10000rpm"].get("speed_rpm") == 10000.0
    assert m["amplitude_rise_0_to_10000rpm"].value == 13.0
    assert all(q.sigma > 0 for q in m.values())


def test_table1_and_table2():
    assert paper.TABLE1_FC1_HZ == (1040.0, 1090.0, 1140.0, 1190.0)
    r = default_config().rotor
    assert r.kk_Nm_per_rad == paper.TABLE2_KK_NM_PER_RAD
    assert r.kv_Nms_per_rad == paper.TABLE2_KV_NMS_PER_RAD
