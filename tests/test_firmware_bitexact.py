"""The compiled C step equals the Python integer model bit for bit; notch switching; chunking."""
from __future__ import annotations

import numpy as np
import pytest

from codegen.fixedpoint import FixedPointController
from hil.target.ctrl import CompiledController


def _pair(fb):
    return FixedPointController(fb.qd), CompiledController(fb.lib_path, len(fb.qd.notch_table))


def _check_equal(fb, schedule, n, seed):
    py, c = _pair(fb)
    segs = schedule.make(fb.qd, n, seed)
    y_py, rc_py = schedule.run(py, segs)
    y_c, rc_c = schedule.run(c, segs)
    assert rc_py == rc_c
    assert 0 in rc_c and any(r != 0 for r in rc_c)          # valid and refused switches
    mism = np.argwhere(y_py != y_c)
    assert mism.size == 0, f"first mismatch at sample/channel {mism[0]}"
    # the schedule really reaches the extremes it is meant to
    dac_max = fb.qd.dac_max
    assert (np.abs(y_c) == dac_max).any()                   # DAC saturation
    assert sum(blk.shape[0] for _, blk in segs) >= n
    return y_c


def test_bitexact_20k(firmware_build, schedule):
    _check_equal(firmware_build, schedule, 20000, seed=1)


def test_bitexact_100k(firmware_build, schedule):
    _check_equal(firmware_build, schedule, 100000, seed=2)


@pytest.mark.parametrize("grades", [0, 1, 3, 4])
def test_bitexact_other_grades(firmware_factory, schedule, grades):
    from codegen.config import default_config
    fb = firmware_factory(default_config().replace(notch={"grades": grades}))
    assert fb.qd.n_sections == grades
    _check_equal(fb, schedule, 6000, seed=10 + grades)


def test_bitexact_fs_20k(firmware_factory, schedule):
    from codegen.config import default_config
    fb = firmware_factory(default_config().replace(controller={"fs_hz": 20000.0}))
    _check_equal(fb, schedule, 6000, seed=7)


def test_chunked_equals_one_pass(firmware_build, schedule):
    segs = schedule.make(firmware_build.qd, 8000, seed=3)
    blk = np.concatenate([b for _, b in segs])
    c = CompiledController(firmware_build.lib_path)
    whole = c.run(blk)
    c.init()
    cuts = [0, 1, 777, 778, 4000, 7999, blk.shape[0]]
    parts = [c.run(blk[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    assert np.array_equal(np.concatenate(parts), whole)
    c.init()
    single = np.array([c.step(row) for row in blk[:500]])
    assert np.array_equal(single, whole[:500])
    py = FixedPointController(firmware_build.qd)
    p1 = py.run(blk[:3000])
    p2 = py.run(blk[3000:])
    assert np.array_equal(np.concatenate([p1, p2]), whole)


def test_set_notch_pending_adopted_at_next_step(firmware_build):
    qd = firmware_build.qd
    c = CompiledController(firmware_build.lib_path)
    assert c.active_index == qd.default_index == 19
    assert c.set_notch(3) == 0
    assert c.active_index == qd.default_index            # not before the step
    c.step([0, 0, 0, 0])
    assert c.active_index == 3
    for bad in (len(qd.notch_table), 2 ** 31, 2 ** 32 - 1):
        assert c.set_notch(bad) != 0
        c.step([0, 0, 0, 0])
        assert c.active_index == 3                       # nothing changed
    c.init()
    assert c.active_index == qd.default_index


def test_notch_switch_keeps_states(firmware_build):
    """Documented choice: the DF1 node histories are kept on a switch. The output right after
    a switch therefore equals that of a filter that had the new coefficients substituted into
    the running state (model with states kept), not one restarted from zero; keeping them makes
    the switching transient small."""
    qd = firmware_build.qd
    fs = qd.fs_hz
    n = 3000
    t = np.arange(n) / fs
    x = np.round(3000 * np.sin(2 * np.pi * 300 * t)).astype(np.int32)
    blk = np.repeat(x[:, None], 4, axis=1)
    c = CompiledController(firmware_build.lib_path)
    y_a = c.run(blk[:1500])
    assert c.set_notch(0) == 0
    y_b = c.run(blk[1500:])
    # the C equals the model that keeps the states
    kept = FixedPointController(qd)
    kept.run(blk[:1500])
    assert kept.set_notch(0) == 0
    assert np.array_equal(kept.run(blk[1500:]), y_b)
    # a variant of the model that clears the notch states at the switch
    clr = FixedPointController(qd)
    clr.run(blk[:1500])
    clr.set_notch(0)
    for zj in clr._z:
        for h in zj:
            h[0] = h[1] = 0
    y_clr = clr.run(blk[1500:])
    # steady state of the new entry: the same input run with entry 0 from the start
    ref0 = FixedPointController(qd)
    ref0.set_notch(0)
    y_ref0 = ref0.run(blk)
    amp = np.abs(y_ref0[1000:1500, 0]).max()
    dev_kept = np.abs(y_b[:100, 0].astype(int) - y_ref0[1500:1600, 0]).max()
    dev_clear = np.abs(y_clr[:100, 0].astype(int) - y_ref0[1500:1600, 0]).max()
    assert dev_kept < 0.15 * amp          # a small transient from the coefficient change
    assert dev_clear > 3 * dev_kept       # clearing restarts the filter: a large one
    # both settle to the new entry's response (the PID integrator keeps a small memory)
    assert np.abs(y_b[-500:, 0].astype(int) - y_ref0[-500:, 0]).max() <= 0.01 * amp + 2


def test_portable_rounding_path_bitexact(firmware_build, schedule, tmp_path):
    """The uint64-bias floor (no shift of a negative value) gives the same bits as the
    arithmetic-shift path the host and the M4 compilers use."""
    from hil.target.build import build_shared_library
    lib = build_shared_library(firmware_build.generated_dir, cache_dir=tmp_path / "cache",
                               extra_cflags=["-DAMB_ARITHMETIC_SHIFT=0"])
    segs = schedule.make(firmware_build.qd, 8000, seed=41)
    y_c, rc_c = schedule.run(CompiledController(lib), segs)
    y_py, rc_py = schedule.run(FixedPointController(firmware_build.qd), segs)
    assert rc_c == rc_py and np.array_equal(y_c, y_py)


@pytest.mark.parametrize("dfilt_hz,integral_hz", [(500.0, 0.0), (250.0, 5.0)])
def test_bitexact_q131_derivative_pole_and_no_integral(firmware_factory, schedule, dfilt_hz,
                                                      integral_hz):
    """|d_a1| >= 1/2: the derivative pole in Q1.31 and w saturated (fw = 31); without integral
    action the integrator frame is F + 2 (the i_scale multiplier stays an int32)."""
    from codegen.config import default_config
    fb = firmware_factory(default_config().replace(
        controller={"derivative_filter_hz": dfilt_hz, "integral_corner_hz": integral_hz}))
    assert fb.qd.dfilt_frac_bits == 31
    assert fb.qd.pid_frac_bits + 2 <= fb.qd.int_frac_bits <= fb.qd.pid_frac_bits + 32
    _check_equal(fb, schedule, 6000, seed=int(dfilt_hz))
