"""Samples at the design board's converter limits (the ADC's range, the DAC's limit: the config's
converter ranges) are named in the diagnosis's warnings, file and column, and nothing else is."""
from __future__ import annotations

import numpy as np

from codegen.config import default_config
from hil.ident.fitdata import converter_warnings
from hil.ident.measurement import read_measurement, write_measurement


def test_clipped_readings_and_saturated_commands_are_named(tmp_path):
    c = default_config().controller
    rng = np.random.default_rng(0)
    n = 4000
    u = 0.05 * rng.standard_normal((n, 4))
    i = u + 0.1 * rng.standard_normal((n, 4))
    x = 1e-6 * rng.standard_normal((n, 4))
    ok = write_measurement(tmp_path / "ok", c.fs_hz, [("run_0rpm.csv", 0.0, u, i, x)])
    assert converter_warnings(read_measurement(ok), default_config()) == ()
    x2, i2 = x.copy(), i.copy()
    x2[100:103, 2] = c.adc_range_m[0]              # three readings at the ADC's bottom
    i2[7, 1] = c.dac_limit_A                      # one command at the DAC's limit
    i2[8, 1] = c.dac_limit_A - c.dac_A_per_lsb    # one count below it: not saturated
    bad = write_measurement(tmp_path / "bad", c.fs_hz, [("run_0rpm.csv", 0.0, u, i2, x2)])
    w = converter_warnings(read_measurement(bad), default_config())
    assert len(w) == 2
    assert w[0].startswith("run_0rpm.csv x_ya_m: 3 of 4000 samples at the ADC's range")
    assert w[1].startswith("run_0rpm.csv i_xb_A: 1 of 4000 samples at the DAC's limit")
