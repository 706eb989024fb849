"""The frequency windows of the SIL experiments, derived from the config's model.

Nothing here is a number of the default rotor: every window follows from the rotor, the board
and the notch table of the config, through :mod:`codegen.analysis`, so the experiments work on
any rotor (a test runs them on a second rotor whose ENV sits near 1.9 kHz).

* ``env_band_hz``: where the ENV can sit at standstill on this board. It spans the free-free
  ENV (``codegen.analysis.windows(cfg).env_free_hz``, what the loop tends to as its gain goes
  to zero) and the flag branch of the loop without notch and with the notch at both ends of the
  board's table and at the config's ``fc1``; widened by :data:`ENV_BAND_MARGIN` on each side
  (a saturated loop's limit cycle sits a few per cent off the linear pole: 1190 Hz for a pole
  at 1278 Hz on Table 2, -7 %).
* ``rigid_hz``: the highest natural frequency ``|s|/2pi`` of the rigid-body modes (cylindrical,
  conical: translation- or tilt-dominated by modal participation) of the loop at standstill.
* ``rigid_split_hz``: the geometric mean of ``rigid_hz`` and the ENV band's lower edge: the
  frequency that separates the rigid-body motion from the ENV (a low-pass there keeps the
  rigid body and rejects the ENV by the same ratio). At speed the forward nutation rises
  through it; the speed scan then treats the nutation as its own band.
* ``sensitivity_band_hz``: the multisine of the sensitivity measurement, from 10 lines of its
  1 s period up to 0.4 fs (well past the ENV: ISO 14839-3 asks for it).

Which modes of the loop belong to which band at a speed (precession, nutation, ENV family) is
decided by modal participation (:func:`band_targets`), never by a frequency window.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from codegen import analysis
from codegen.config import Config, config_hash

__all__ = ["Windows", "windows", "ENV_BAND_MARGIN", "BANDS", "BandTarget", "band_targets",
           "table1_fc1_hz", "on_table"]

ENV_BAND_MARGIN = 1.2          # ENV band: the span of the standstill ENV poles times/over this
BANDS = ("low", "nutation", "env")


@dataclass(frozen=True)
class Windows:
    """The frequency windows of one config (module doc), Hz."""
    env_free_hz: float
    env_loop_hz: tuple[float, ...]     # flag branch: no notch, table min, fc1, table max
    env_band_hz: tuple[float, float]
    rigid_hz: float
    rigid_split_hz: float
    sensitivity_band_hz: tuple[float, float]

    def in_env_band(self, f_hz) -> np.ndarray:
        lo, hi = self.env_band_hz
        f = np.abs(np.asarray(f_hz, float))
        return (f >= lo) & (f <= hi)


@functools.lru_cache(maxsize=32)
def _windows(key: str, cfg: Config) -> Windows:
    f0 = float(analysis.windows(cfg).env_free_hz)
    n = cfg.notch
    loop = [analysis.flag_branch(cfg.replace(notch={"grades": 0}), 0.0).freq_hz]
    if n.grades > 0:
        loop += [analysis.flag_branch(cfg, 0.0, f).freq_hz
                 for f in (n.table_fc1_min_hz, n.fc1_hz, n.table_fc1_max_hz)]
    span = [f0] + loop
    band = (min(span) / ENV_BAND_MARGIN, max(span) * ENV_BAND_MARGIN)
    lm = analysis.loop_modes(cfg, 0.0)
    rigid = [abs(lm.s[i]) / (2 * math.pi) for i in range(len(lm.s))
             if abs(lm.s[i].imag) > 0 and lm.mode(i).kind in ("translation", "tilt")]
    if not rigid:
        raise RuntimeError("no rigid-body (translation or tilt) mode in the loop at standstill")
    f_rigid = max(rigid)
    fs = cfg.controller.fs_hz
    return Windows(f0, tuple(float(v) for v in loop), (float(band[0]), float(band[1])),
                   float(f_rigid), float(math.sqrt(f_rigid * band[0])), (10.0, 0.4 * fs))


def windows(cfg: Config) -> Windows:
    """The windows of ``cfg`` (memoized per config)."""
    return _windows(config_hash(cfg), cfg)


# ----------------------------------------------------------------------------- bands at a speed

@dataclass(frozen=True)
class BandTarget:
    """The analysis mode a SIL band measurement aims at, at one speed.

    ``rate_per_s`` is its real part (``-inf``: no mode in the band), ``freq_hz`` its signed
    whirl frequency (forward > 0; NaN: none), ``kind`` what it is; ``band_rates_per_s`` the
    real parts of every mode of the band, largest first (a measurement that shows another mode
    of the band than the least damped one reads one of these).
    """
    rate_per_s: float
    freq_hz: float
    kind: str
    band_rates_per_s: tuple[float, ...] = ()


def band_targets(cfg: Config, speed_rpm: float, fc1_hz: float | None = None
                 ) -> dict[str, BandTarget]:
    """Per band of :data:`BANDS`, the least-damped analysis mode (by modal participation):

    * ``env``: the flag branch (the least damped member of the ENV family);
    * ``nutation``: the forward rigid tilt whirl (:func:`codegen.analysis.whirl_modes`), once it
      lies above the rigid split (below it, and at standstill where it is the conical mode, it
      is part of the low band);
    * ``low``: every other mode below the rigid split that is not in the ENV family
      (precession, cylindrical, the integrators; real poles included): the one of largest real
      part.
    """
    w = windows(cfg)
    lm = analysis.loop_modes(cfg, float(speed_rpm), fc1_hz)
    fam = set(lm.env_family().tolist())
    k = lm.flag_index()
    out = {"env": BandTarget(float(lm.s[k].real), float(lm.s[k].imag / (2 * math.pi)),
                             "flag branch", _desc(lm.s[sorted(fam)].real))}
    nut = analysis.whirl_modes(cfg, float(speed_rpm), fc1_hz).get("nutation")
    split = w.rigid_split_hz
    if speed_rpm > 0 and nut is not None and nut.freq_hz > split:
        out["nutation"] = BandTarget(float(nut.s.real), float(nut.s.imag / (2 * math.pi)),
                                     "nutation", (float(nut.s.real),))
        s_nut = nut.s
    else:
        out["nutation"] = BandTarget(-math.inf, math.nan, "none")
        s_nut = None
    f = lm.s.imag / (2 * math.pi)
    low = [i for i in range(len(lm.s)) if i not in fam and abs(f[i]) <= split
           and (s_nut is None or abs(lm.s[i] - s_nut) > 1e-9 * abs(s_nut))]
    j = max(low, key=lambda i: lm.s[i].real)
    out["low"] = BandTarget(float(lm.s[j].real), float(f[j]), lm.mode(j).kind,
                            _desc(lm.s[low].real))
    return out


def _desc(x) -> tuple[float, ...]:
    return tuple(float(v) for v in sorted(np.asarray(x, float), reverse=True))


# ----------------------------------------------------------------------------- notch entries

def on_table(cfg: Config, fc1_hz: float) -> float:
    """The board's table entry nearest ``fc1_hz`` (Hz)."""
    grid = np.array(cfg.notch.table_fc1_hz())
    return float(grid[int(np.argmin(np.abs(grid - fc1_hz)))])


def table1_fc1_hz(cfg: Config, quick: bool = False) -> tuple[float, ...]:
    """The notch centres of the paper's Table 1 for this rotor (:func:`codegen.study.table1_fc1`:
    the paper's own where its numbers apply, else the same ratios to this rotor's free-free ENV,
    on the table grid), those the board's table holds; ``quick``: the second and the last."""
    from codegen.study import table1_fc1
    fs = table1_fc1(cfg)
    pick = (fs[1], fs[-1]) if quick else fs
    n = cfg.notch
    out = []
    for f in pick:
        if n.table_fc1_min_hz - 1e-9 <= f <= n.table_fc1_max_hz + 1e-9:
            e = on_table(cfg, f)
            if e not in out:
                out.append(e)
    return tuple(out)
