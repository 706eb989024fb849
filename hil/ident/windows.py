"""The frequency windows of the diagnosis, derived from the config's model, so that any rotor
is read the way the Table 2 rotor is.

Two model frequencies place the windows of a measurement set:

* the ENV whirl branches of the free rotor at the speed (eq. 6 alone; at standstill both are
  the free-free ENV of :func:`codegen.analysis.free_rotor_env_pole`), the backward one falling
  and the forward one rising with speed;
* the loop's forward nutation at the speed (:func:`codegen.analysis.whirl_modes`), the
  lightly damped rigid-body peak below the ENV at speed.

Windows:

* :func:`env_band_hz`, the ENV band of a speed: the lines the fit keeps all of and reads as the
  Welch estimate forms them (:mod:`hil.ident.fitdata`). It holds the ENV of every kk the fit
  tries (the ``env_stiffness`` candidate's range :data:`hil.ident.candidates.KK_RANGE`): from the
  backward branch with the lowest kk to the forward branch with the highest.
* :func:`env_peak_band_hz`, where the closed-loop ENV peak is looked for: the ENV band above the
  nutation (``NUTATION_CLEARANCE`` times its frequency), so a lightly damped nutation near the
  top speed is never read as the ENV.

The notch-centre scans (the stable and the optimum fc1 band) use the analysis's own window,
:func:`codegen.analysis.windows` (``band_scan_hz``: around the free-free ENV, below Nyquist),
so a band means the same in ``analyze`` and in ``diagnose``.
"""
from __future__ import annotations

import math

import numpy as np

from codegen.analysis import free_rotor_env_pole, whirl_modes
from codegen.config import Config
from codegen.model import eq6_matrices

from .candidates import KK_RANGE

__all__ = ["env_branches_hz", "env_band_hz", "env_peak_band_hz", "NUTATION_CLEARANCE"]

NUTATION_CLEARANCE = 1.1     # the ENV peak is looked for above 1.1x the loop's forward nutation


def env_branches_hz(cfg: Config, speed_rpm: float, kk_Nm_per_rad: float | None = None
                    ) -> tuple[float, float]:
    """The free rotor's ENV whirl branches at a speed, (lower, upper) Hz.

    At standstill both are the free-free ENV. At speed the free rotor's oscillatory modes are
    the nutation (rising from zero with speed) and the two ENV branches; the branches are the
    two eigenvalues of eq. 6 nearest the standstill ENV (of the same kk, Nm/rad; the config's
    if None)."""
    f0 = free_rotor_env_pole(cfg, 0.0, kk_Nm_per_rad).imag / (2 * math.pi)
    if speed_rpm == 0.0:
        return f0, f0
    ev = np.linalg.eigvals(eq6_matrices(cfg.rotor, speed_rpm, kk_Nm_per_rad)[0])
    f = ev.imag[ev.imag > 0] / (2 * math.pi)
    lo, hi = np.sort(f[np.argsort(np.abs(np.log(f / f0)))[:2]])
    return float(lo), float(hi)


def env_band_hz(cfg: Config, speed_rpm: float) -> tuple[float, float]:
    """The ENV band at a speed, Hz: the lower branch with kk at the bottom of the fit's range to
    the upper branch with kk at its top (see the module doc)."""
    kk = cfg.rotor.kk_Nm_per_rad
    lo = env_branches_hz(cfg, speed_rpm, KK_RANGE[0] * kk)[0]
    hi = env_branches_hz(cfg, speed_rpm, KK_RANGE[1] * kk)[1]
    return lo, hi


def env_peak_band_hz(cfg: Config, speed_rpm: float) -> tuple[float, float]:
    """Where the closed-loop ENV peak is looked for at a speed, Hz: :func:`env_band_hz` above
    ``NUTATION_CLEARANCE`` times the loop's forward nutation."""
    lo, hi = env_band_hz(cfg, speed_rpm)
    nut = whirl_modes(cfg, speed_rpm).get("nutation")
    if nut is not None:
        lo = max(lo, NUTATION_CLEARANCE * nut.freq_hz)
    return lo, hi
