"""The SIL experiments: what the compiled firmware does in closed loop with the rig plant.

Each function runs the C loop (:class:`hil.sim.sil.SilLoop`) and compares with the linear
sampled-data analysis (:mod:`codegen.analysis`, :mod:`codegen.model`, :mod:`codegen.discretize`).
Signals are what the board sees: ADC readings ``x = adc * adc_m_per_lsb``.

* :func:`env_impulse` - ENV frequency and damping from a free decay (matrix pencil).
* :func:`sensitivity` - the sensitivity function of each channel (multisine at the sensor
  summing point), analytic ``S = (I + P K)^-1`` beside it, ISO 14839-3 peak and zone.
* :func:`no_notch_limit_cycle` - Fig. 2: without notch the ENV grows at about f_p1 until the DAC
  saturates; then either a limit cycle, or the saturated loop loses the rotor. The paper's rig
  has touchdown (backup) bearings that hold the rotor ("causes rotor to impact touchdown bearing
  violently"): with ``touchdown_clearance_m`` (e.g. :data:`TOUCHDOWN_CLEARANCE_M`) the SIL plant
  has them too and the saturated loop settles into a bounded limit cycle.
* :func:`residual_env` - Fig. 14a: the noise-driven ENV amplitude with the notch, relative to
  the limit cycle.
* :func:`speed_ramp` - one continuous run through a piecewise-constant speed ramp: the first
  speed at which the loop loses stability; :func:`speed_scan` - per speed (fresh start) and per
  band (precession/cylindrical, nutation, ENV) stable or not, beside the analysis.
* :func:`notch_table_scan` - Fig. 13: one continuous run stepping through the notch table.
* :func:`recovery` - a large disturbance that saturates the DAC, and the way back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from scipy import signal
from scipy.linalg import eigvals, hankel, pinv, svd

from codegen import analysis
from codegen.config import Config
from codegen.design import design_controller
from codegen.discretize import discrete_controller_ss, discretize
from codegen.lti import freqresp
from codegen.model import sampled_plant

from .plant_step import Touchdown
from .sil import SilLoop

__all__ = ["matrix_pencil", "EnvFit", "env_impulse", "Sensitivity", "sensitivity",
           "iso_zone", "LimitCycle", "no_notch_limit_cycle", "Residual", "residual_env",
           "spectrum_peak", "Ramp", "speed_ramp", "Scan", "speed_scan", "BANDS_HZ",
           "NotchScan", "notch_table_scan", "Recovery", "recovery", "notch_index",
           "RATE_RESOLUTION_PER_S", "TOUCHDOWN_CLEARANCE_M",
           "analysis_unstable_speeds"]

ISO_ZONES = (("A", 3.0), ("B", 4.0), ("C", 5.0))
# growth-rate resolution of the scan's records (~1/record length): |rate| below it is no verdict
RATE_RESOLUTION_PER_S = 2.0
BANDS_HZ = {"low": (2.0, 120.0), "nutation": (250.0, 900.0), "env": (900.0, 1600.0)}
# Touchdown clearance of the Fig. 2 experiment, m: below half of a typical 300 um air gap, and
# small enough that the sensor reading of a tilt against it (ls/lm = 1.5 times the bearing
# displacement, plus the contact penetration) stays inside the ADC's +-250 um.
TOUCHDOWN_CLEARANCE_M = 125e-6


# ----------------------------------------------------------------------------- helpers

def matrix_pencil(y: np.ndarray, order: int, fs_hz: float) -> np.ndarray:
    """s-plane poles (rad/s) of a sum of ``order`` damped exponentials fitted to ``y``
    (matrix-pencil method, pencil parameter N/3, SVD truncated to ``order``)."""
    y = np.asarray(y, float)
    N = len(y)
    L = N // 3
    Y = hankel(y[: N - L], y[N - L - 1:])
    _, _, Vh = svd(Y, full_matrices=False)
    V = Vh[:order].T
    z = eigvals(pinv(V[:-1]) @ V[1:])
    return np.log(z.astype(complex)) * fs_hz


def notch_index(cfg: Config, fc1_hz: float) -> int:
    """Index of ``fc1_hz`` in the board's notch table (ValueError if not on the grid)."""
    grid = np.array(cfg.notch.table_fc1_hz())
    i = int(np.argmin(np.abs(grid - fc1_hz)))
    if abs(grid[i] - fc1_hz) > 1e-6:
        raise ValueError(f"fc1 = {fc1_hz:g} Hz is not on the notch table grid "
                         f"({grid[0]:g}..{grid[-1]:g} step {cfg.notch.table_fc1_step_hz:g})")
    return i


def _loop(cfg: Config, speed_rpm: float = 0.0, fc1_hz: float | None = None) -> SilLoop:
    loop = SilLoop(cfg, speed_rpm=speed_rpm)
    if fc1_hz is not None:
        loop.set_notch(notch_index(cfg, fc1_hz))
    return loop


def _tilt(x: np.ndarray) -> np.ndarray:
    """The x-plane tilt reading (x_xa - x_xb)/2 (m): the ENV shows in the tilt."""
    return 0.5 * (x[:, 0] - x[:, 1])


def spectrum_peak(x: np.ndarray, fs_hz: float, band_hz: tuple[float, float]):
    """Peak of the Hann-windowed amplitude spectrum (m, a sine of amplitude A reads A) in a band.

    Returns ``(freq_hz, amplitude, f, spectrum)``.
    """
    x = np.asarray(x, float) - np.mean(x)
    n = len(x)
    w = np.hanning(n)
    X = np.abs(np.fft.rfft(x * w)) * 2.0 / np.sum(w)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    k = np.flatnonzero(sel)[np.argmax(X[sel])]
    return float(f[k]), float(X[k]), f, X


def _controller(cfg: Config, fc1_hz: float | None):
    dd = discretize(design_controller(cfg))
    if fc1_hz is None or cfg.notch.grades == 0:
        return discrete_controller_ss(dd)
    return discrete_controller_ss(dd, notch=dd.notch_table[notch_index(cfg, fc1_hz)].sections)


# ----------------------------------------------------------------------------- ENV impulse

@dataclass(frozen=True)
class EnvFit:
    """ENV mode from a SIL free decay beside the analysis eigenvalue."""
    speed_rpm: float
    fc1_hz: float | None
    freq_hz: float
    damping_ratio: float
    analysis_freq_hz: float
    analysis_damping_ratio: float
    t_s: np.ndarray = field(repr=False)
    tilt_m: np.ndarray = field(repr=False)


def env_impulse(cfg: Config, speed_rpm: float = 0.0, fc1_hz: float | None = None,
                kick_A: float = 1.0, window_s: tuple[float, float] = (0.01, 0.11),
                order: int = 8) -> EnvFit:
    """Kick the tilt with a one-sample current pulse (``+kick`` on xa, ``-kick`` on xb) and fit
    the free decay of the ADC tilt reading over ``window_s`` by a matrix pencil; the SIL pole is
    the fitted pole nearest the analysis' ENV pole (the flag branch at that speed)."""
    loop = _loop(cfg, speed_rpm, fc1_hz)
    fs = loop.fs_hz
    n = int(round((window_s[1] + 0.02) * fs))
    u = np.zeros((n, 4))
    u[0] = [kick_A, -kick_A, 0.0, 0.0]
    blk = loop.run(n, u_A=u)
    tilt = _tilt(blk.x_m)
    ref = analysis.flag_branch(cfg, speed_rpm, fc1_hz)
    sref = complex(ref.s.real, abs(ref.s.imag))
    y = tilt[int(window_s[0] * fs): int(window_s[1] * fs)]
    s = matrix_pencil(y, order, fs)
    s = s[s.imag > 0]
    best = s[np.argmin(np.abs(s - sref))]
    return EnvFit(speed_rpm, fc1_hz, float(best.imag / (2 * np.pi)),
                  float(-best.real / abs(best)), float(abs(ref.s.imag) / (2 * np.pi)),
                  float(ref.damping_ratio), np.arange(n) / fs, tilt)


# ----------------------------------------------------------------------------- sensitivity

def iso_zone(peak: float) -> str:
    """ISO 14839-3 zone of a sensitivity peak (magnitude): A < 3, B < 4, C < 5, else D."""
    for name, lim in ISO_ZONES:
        if peak < lim:
            return name
    return "D"


@dataclass(frozen=True)
class Sensitivity:
    """Per channel j: ``S_jj`` measured (multisine at channel j's sensor point) and analytic."""
    speed_rpm: float
    fc1_hz: float | None
    f_hz: np.ndarray
    measured: np.ndarray          # (nf, 4) complex
    analytic: np.ndarray          # (nf, 4) complex
    peak: np.ndarray              # (4,) measured peak magnitude
    peak_freq_hz: np.ndarray
    analytic_peak: np.ndarray     # (4,) on a fine grid
    stable: bool

    @property
    def zones(self) -> list[str]:
        return [iso_zone(p) for p in self.peak]

    @property
    def max_error_db(self) -> float:
        return float(np.max(np.abs(20 * np.log10(np.abs(self.measured) / np.abs(self.analytic)))))

    @property
    def max_error_deg(self) -> float:
        return float(np.max(np.abs(np.degrees(np.angle(self.measured / self.analytic)))))


def _multisine_lines(n_period: int, fs_hz: float, f_lo: float, f_hi: float, count: int):
    df = fs_hz / n_period
    k = np.unique(np.round(np.geomspace(f_lo / df, f_hi / df, count)).astype(int))
    return k


def analytic_sensitivity(cfg: Config, speed_rpm: float, fc1_hz: float | None,
                         f_hz: np.ndarray) -> np.ndarray:
    """``S = (I + P K)^-1`` of the sampled-data loop at ``f_hz``: (nf, 4, 4)."""
    P = freqresp(sampled_plant(cfg, speed_rpm), f_hz)
    K = freqresp(_controller(cfg, fc1_hz), f_hz)
    eye = np.eye(4)[None]
    return np.linalg.inv(eye + P @ K)


def sensitivity(cfg: Config, speed_rpm: float = 0.0, fc1_hz: float | None = None,
                f_lo_hz: float = 10.0, f_hi_hz: float = 4000.0, n_lines: int = 90,
                line_m: float = 0.3e-6, period_s: float = 1.0, settle_periods: int = 2
                ) -> Sensitivity:
    """Measure ``S_jj`` channel by channel: a multisine ``d`` added at the sensor (before the
    ADC) of channel j, ``S_jj = X_j / D_j`` at the lines, from one period after settling.

    ``line_m`` is the amplitude of each line (m); the lines are log-spaced on the period's grid,
    plus the 25 grid lines around the analytic peak of ``|S|`` (a narrow peak between log-spaced
    lines would otherwise be missed).
    """
    fs = cfg.controller.fs_hz
    P = int(round(period_s * fs))
    k = _multisine_lines(P, fs, f_lo_hz, f_hi_hz, n_lines)
    # the sensitivity peak can be narrow: add the grid lines around the analytic peak
    ff = np.geomspace(f_lo_hz, f_hi_hz, 4000)
    Sf = analytic_sensitivity(cfg, speed_rpm, fc1_hz, ff)
    apk = np.array([np.max(np.abs(Sf[:, j, j])) for j in range(4)])
    f_pk = ff[np.argmax(np.abs(Sf[:, 0, 0]))]
    df = fs / P
    k_pk = int(round(f_pk / df))
    k = np.unique(np.concatenate([k, np.arange(max(k_pk - 12, 1), k_pk + 13)]))
    f = k * fs / P
    rng = np.random.default_rng(12345)
    t = np.arange(P)
    meas = np.zeros((len(k), 4), complex)
    stable = True
    for j in range(4):
        ph = rng.uniform(0, 2 * np.pi, len(k))
        d = line_m * np.cos(2 * np.pi * np.outer(t, k) / P + ph).sum(axis=1)
        loop = _loop(cfg, speed_rpm, fc1_hz)
        noise = np.zeros(((settle_periods + 1) * P, 4))
        noise[:, j] = np.tile(d, settle_periods + 1)
        try:
            blk = loop.run(noise.shape[0], noise_m=noise)
        except FloatingPointError:
            stable = False
            break
        dac_max = cfg.controller.dac_max
        if np.any(np.abs(blk.dac) >= dac_max):
            stable = False
            break
        xm = blk.x_m[settle_periods * P:, j]
        X = np.fft.rfft(xm)[k]
        D = np.fft.rfft(d)[k]
        meas[:, j] = X / D
    S = analytic_sensitivity(cfg, speed_rpm, fc1_hz, f)
    ana = np.stack([S[:, j, j] for j in range(4)], axis=1)
    if stable:
        mag = np.abs(meas)
        pk = mag.max(axis=0)
        pkf = f[np.argmax(mag, axis=0)]
    else:
        pk = np.full(4, np.inf)
        pkf = np.full(4, np.nan)
    return Sensitivity(float(speed_rpm), fc1_hz, f, meas, ana, pk, pkf, apk, stable)


# ----------------------------------------------------------------------------- Fig. 2, 14a

@dataclass(frozen=True)
class LimitCycle:
    """Without notch: the ENV growth fitted before saturation, then what the saturated loop does.

    ``limit_cycle`` is True if the DAC saturates while the ADC never clips over the last
    ``window_s`` (a bounded oscillation: Fig. 2); then ``lc_*`` describe it. If the ADC clips the
    saturated loop has lost the rotor (without touchdown bearings), ``lc_*`` are NaN.
    ``touchdown_clearance_m`` is NaN without touchdown bearings; ``contact_fraction`` is the
    share of the last window's time with a bearing axis in touchdown contact (contact sub-steps
    over all sub-steps of the window; 0 without touchdown).
    ``reference_amplitude_m`` is the paper's "original amplitude" for Fig. 14a: the limit
    cycle's amplitude, or else the ENV amplitude at the onset of DAC saturation (the largest
    amplitude of the linear growth, a conservative reference).
    """
    growth_freq_hz: float
    growth_damping_ratio: float
    analysis_freq_hz: float
    analysis_damping_ratio: float
    t_saturation_s: float
    amplitude_at_saturation_m: float     # max |x_xa| over the 2 ms before the DAC saturates
    t_adc_clip_s: float                  # first ADC clip (inf: never)
    limit_cycle: bool
    lc_freq_hz: float
    lc_amplitude_m: float                # spectral peak amplitude of x_xa, 900..1600 Hz
    saturated_fraction: float            # of the samples in the last window, any channel
    env_stable_below_gain: float         # controller gain factor below which the ENV is stable
    rigid_stable_above_gain: float       # ... above which every other mode is stable
    t_s: np.ndarray = field(repr=False)
    x_m: np.ndarray = field(repr=False)
    dac: np.ndarray = field(repr=False)
    touchdown_clearance_m: float = math.nan
    lc_max_abs_m: float = math.nan       # max |x_xa| over the last window (NaN: no limit cycle)
    contact_fraction: float = 0.0
    y_m: np.ndarray | None = field(default=None, repr=False)   # true sensor displacement

    @property
    def reference_amplitude_m(self) -> float:
        return self.lc_amplitude_m if self.limit_cycle else self.amplitude_at_saturation_m


def no_notch_limit_cycle(cfg: Config, duration_s: float = 1.0, kick_A: float = 0.05,
                         window_s: float = 0.5, touchdown_clearance_m: float | None = None,
                         touchdown_stiffness_N_per_m: float = 5e7,
                         touchdown_damping_Ns_per_m: float = 2e3) -> LimitCycle:
    """Fig. 2 in SIL: the firmware built with ``notch.grades = 0`` at standstill, a small tilt
    kick, ``duration_s`` of free run; with ``touchdown_clearance_m`` (m) the plant has touchdown
    bearings of that clearance, stiffness and damping (:class:`hil.sim.plant_step.Touchdown`)."""
    cfg0 = cfg.replace(notch={"grades": 0})
    td = None if touchdown_clearance_m is None else Touchdown(
        float(touchdown_clearance_m), float(touchdown_stiffness_N_per_m),
        float(touchdown_damping_Ns_per_m))
    loop = SilLoop(cfg0, touchdown=td)
    fs = loop.fs_hz
    n = int(round(duration_s * fs))
    n_win = int(window_s * fs)
    u = np.zeros((n, 4))
    u[0] = [kick_A, -kick_A, 0.0, 0.0]
    try:
        blk1 = loop.run(n - n_win, u_A=u[:n - n_win])
        c0 = loop.touchdown_contact_substeps if td is not None else 0
        blk2 = loop.run(n_win, u_A=u[n - n_win:])
        c1 = loop.touchdown_contact_substeps if td is not None else 0
    except FloatingPointError:
        raise RuntimeError("the loop without notch diverged to non-finite values")
    contact = (c1 - c0) / (n_win * loop._td_arrays.substeps) if td is not None else 0.0
    blk = SimpleNamespace(**{k: np.concatenate([getattr(blk1, k), getattr(blk2, k)])
                             for k in ("y_m", "x_m", "adc", "dac")})
    c = cfg.controller
    dac_max = c.dac_max
    adc_lo, adc_hi = c.adc_min, c.adc_max
    sat = np.any(np.abs(blk.dac) >= dac_max, axis=1)
    if not sat.any():
        raise RuntimeError("no DAC saturation without notch: the ENV did not grow")
    k_sat = int(np.argmax(sat))
    clip = np.any((blk.adc <= adc_lo) | (blk.adc >= adc_hi), axis=1)
    t_clip = float(np.argmax(clip) / fs) if clip.any() else math.inf
    k_30 = int(np.argmax(np.any(np.abs(blk.dac) >= 0.3 * dac_max, axis=1)))
    ref = max(analysis.closed_loop_poles(cfg0, 0.0), key=lambda z: z.real)
    sref = complex(ref.real, abs(ref.imag))
    y = _tilt(blk.x_m)[int(0.002 * fs): k_30]
    s = matrix_pencil(y, 6, fs)
    s = s[s.imag > 0]
    best = s[np.argmin(np.abs(s - sref))]
    a_sat = float(np.max(np.abs(blk.x_m[max(k_sat - int(0.002 * fs), 0): k_sat + 1, 0])))
    win = slice(n - int(window_s * fs), n)
    is_lc = not clip[win].any()
    if is_lc:
        f_lc, a_lc, _, _ = spectrum_peak(blk.x_m[win, 0], fs, BANDS_HZ["env"])
        m_lc = float(np.max(np.abs(blk.x_m[win, 0])))
    else:
        f_lc = a_lc = m_lc = math.nan
    g_env, g_rigid = gain_margins(cfg0)
    return LimitCycle(float(best.imag / (2 * np.pi)), float(-best.real / abs(best)),
                      float(abs(ref.imag) / (2 * np.pi)), float(-ref.real / abs(ref)),
                      k_sat / fs, a_sat, t_clip, is_lc, f_lc, a_lc, float(np.mean(sat[win])),
                      g_env, g_rigid, np.arange(n) / fs, blk.x_m, blk.dac,
                      math.nan if td is None else td.clearance_m, m_lc, float(contact), blk.y_m)


def gain_margins(cfg: Config, speed_rpm: float = 0.0) -> tuple[float, float]:
    """Why a saturated DAC does or does not give a bounded limit cycle (describing-function view):
    scale the linear controller by g < 1 (what saturation does to the loop gain) and find the
    largest g at which the ENV-band modes (900..1600 Hz) are stable, and the smallest g at which
    all other modes are. A limit cycle that keeps the rotor needs the first above the second."""
    from codegen.lti import StateSpace, feedback_closed_loop
    P = sampled_plant(cfg, speed_rpm)
    K = _controller(cfg, None)
    lo, hi = 2 * np.pi * BANDS_HZ["env"][0], 2 * np.pi * BANDS_HZ["env"][1]
    g_env, g_rigid = 0.0, math.inf
    for g in np.geomspace(1.0, 0.01, 120):
        Kg = StateSpace(K.A, K.B, g * K.C, g * K.D, K.states, K.inputs, K.outputs, K.dt_s)
        z = np.linalg.eigvals(feedback_closed_loop(P, Kg).A)
        sp = np.log(z[np.abs(z) > 1e-12].astype(complex)) * cfg.controller.fs_hz
        env = (np.abs(sp.imag) >= lo) & (np.abs(sp.imag) <= hi)
        if g_env == 0.0 and np.all(sp.real[env] < 0):
            g_env = float(g)
        if np.all(sp.real[~env] < 0):
            g_rigid = float(g)
    return g_env, g_rigid


@dataclass(frozen=True)
class Residual:
    """With the notch: noise-driven ENV peak, beside the limit cycle's."""
    fc1_hz: float
    freq_hz: float
    amplitude_m: float                 # largest line of the ADC reading (noise included)
    reference_amplitude_m: float       # LimitCycle.reference_amplitude_m
    true_freq_hz: float                # the same for the true displacement (no sensor noise)
    true_amplitude_m: float
    f_hz: np.ndarray = field(repr=False)
    spectrum_m: np.ndarray = field(repr=False)
    true_spectrum_m: np.ndarray = field(repr=False)

    @property
    def true_ratio_db(self) -> float:
        return 20 * math.log10(self.true_amplitude_m / self.reference_amplitude_m)

    @property
    def ratio_db(self) -> float:
        return 20 * math.log10(self.amplitude_m / self.reference_amplitude_m)


def residual_env(cfg: Config, limit_cycle: LimitCycle, fc1_hz: float | None = None,
                 noise_m_rms: float = 20e-9, duration_s: float = 1.5, window_s: float = 0.5,
                 seed: int = 0, band_half_hz: float = 80.0) -> Residual:
    """Fig. 14a in SIL: at standstill with the notch, sensor noise only; the spectral peak of
    ``x_xa`` within ``band_half_hz`` of the analysis' ENV frequency, over the last ``window_s``."""
    loop = _loop(cfg, 0.0, fc1_hz)
    fs = loop.fs_hz
    n = int(round(duration_s * fs))
    noise = noise_m_rms * np.random.default_rng(seed).standard_normal((n, 4))
    blk = loop.run(n, noise_m=noise)
    win = slice(n - int(window_s * fs), n)
    f_env = analysis.flag_branch(cfg, 0.0, fc1_hz).freq_hz
    band = (f_env - band_half_hz, f_env + band_half_hz)
    f_pk, a_pk, f, X = spectrum_peak(blk.x_m[win, 0], fs, band)
    f_t, a_t, _, Xt = spectrum_peak(blk.y_m[win, 0], fs, band)
    fc1 = cfg.notch.fc1_hz if fc1_hz is None else fc1_hz
    return Residual(fc1, f_pk, a_pk, limit_cycle.reference_amplitude_m, f_t, a_t, f, X, Xt)


# ----------------------------------------------------------------------------- speed

def analysis_unstable_speeds(cfg: Config, fc1_hz: float | None, speeds_rpm) -> dict:
    """Per band of :data:`BANDS_HZ` and per speed: the largest real part (1/s) of the analysis
    poles whose frequency lies in the band (the low band includes real poles)."""
    out = {b: [] for b in BANDS_HZ}
    for rpm in speeds_rpm:
        s = analysis.closed_loop_poles(cfg, float(rpm), fc1_hz)
        s = s[np.abs(s) < 2 * np.pi * 4500]
        f = np.abs(s.imag) / (2 * np.pi)
        for b, (lo, hi) in BANDS_HZ.items():
            sel = (f <= hi) & ((f >= lo) if b != "low" else True)
            out[b].append(float(np.max(s.real[sel])) if sel.any() else -np.inf)
    return {b: np.array(v) for b, v in out.items()}


@dataclass(frozen=True)
class Ramp:
    """One continuous run through a piecewise-constant speed ramp."""
    fc1_hz: float | None
    speeds_rpm: np.ndarray
    growth: np.ndarray                # rms(last quarter) / rms(second quarter) per segment
    saturated: np.ndarray             # bool per segment
    lost_rpm: float | None            # first segment judged unstable (None: stable throughout)
    analysis_lost_rpm: float | None   # first grid speed with a pole in the right half plane
    t_s: np.ndarray = field(repr=False)
    tilt_m: np.ndarray = field(repr=False)


def speed_ramp(cfg: Config, fc1_hz: float | None = None, step_rpm: float = 1200.0,
               segment_s: float = 0.5, noise_m_rms: float = 20e-9, u_rms_A: float = 0.01,
               growth_limit: float = 3.0, seed: int = 0) -> Ramp:
    """0 -> max_speed_rpm in steps of ``step_rpm``, each held ``segment_s``, one continuous run
    under sensor noise and a small random current. A segment loses stability when its rms grows
    by more than ``growth_limit`` from its second to its last quarter, or the DAC saturates; the
    run continues (the state carries over) to the top speed."""
    top = cfg.rotor.max_speed_rpm
    speeds = np.arange(0.0, top + 0.5 * step_rpm, step_rpm)
    speeds = speeds[speeds <= top + 1e-9]
    loop = _loop(cfg, 0.0, fc1_hz)
    fs = loop.fs_hz
    n = int(round(segment_s * fs))
    rng = np.random.default_rng(seed)
    dac_max = cfg.controller.dac_max
    growth, sat, tilt = [], [], []
    diverged = False
    for rpm in speeds:
        if diverged:
            growth.append(np.inf)
            sat.append(True)
            tilt.append(np.full(n, np.nan))
            continue
        loop.set_speed(rpm)
        try:
            blk = loop.run(n, u_A=u_rms_A * rng.standard_normal((n, 4)),
                           noise_m=noise_m_rms * rng.standard_normal((n, 4)))
        except FloatingPointError:
            diverged = True
            growth.append(np.inf)
            sat.append(True)
            tilt.append(np.full(n, np.nan))
            continue
        x = blk.x_m - blk.x_m.mean(axis=0)
        q = n // 4
        r2 = np.sqrt(np.mean(x[q:2 * q] ** 2))
        r4 = np.sqrt(np.mean(x[3 * q:] ** 2))
        growth.append(r4 / max(r2, 1e-30))
        sat.append(bool(np.any(np.abs(blk.dac) >= dac_max)))
        tilt.append(_tilt(blk.x_m))
    growth = np.array(growth)
    sat = np.array(sat)
    lost = np.flatnonzero((growth > growth_limit) | sat)
    ana = analysis_unstable_speeds(cfg, fc1_hz, speeds)
    worst = np.max(np.stack(list(ana.values())), axis=0)
    alost = np.flatnonzero(worst > 0)
    t = np.arange(len(speeds) * n) / fs
    return Ramp(fc1_hz, speeds, growth, sat, float(speeds[lost[0]]) if lost.size else None,
                float(speeds[alost[0]]) if alost.size else None, t, np.concatenate(tilt))


@dataclass(frozen=True)
class Scan:
    """Per speed (each a fresh start with a kick) and per band of :data:`BANDS_HZ`: the growth
    rate measured in SIL beside the analysis' largest real part in that band (1/s).

    ``sil_rate[band][i]`` is NaN where the band could not be measured (record before saturation
    too short, or no analysis mode in the band).
    """
    fc1_hz: float | None
    speeds_rpm: np.ndarray
    sil_rate: dict                     # band -> (n_speeds,) 1/s
    analysis_rate: dict                # band -> (n_speeds,) 1/s
    analysis_freq_hz: dict             # band -> (n_speeds,) signed (forward > 0) frequency
    record_s: np.ndarray               # usable record per speed (until DAC/ADC saturation)

    def sil_unstable(self, band: str) -> np.ndarray:
        """SIL verdict "growing": rate above the resolution ``RATE_RESOLUTION_PER_S``."""
        return self.sil_rate[band] > RATE_RESOLUTION_PER_S

    def sil_stable(self, band: str) -> np.ndarray:
        """SIL verdict "decaying": rate below minus the resolution (or decayed)."""
        return self.sil_rate[band] < -RATE_RESOLUTION_PER_S

    def analysis_unstable(self, band: str) -> np.ndarray:
        return self.analysis_rate[band] > 0.0

    def judged(self, band: str) -> np.ndarray:
        """Speeds where SIL gave a verdict (a rate, or ``-inf``: decayed) and the analysis has
        a mode in the band."""
        return ~np.isnan(self.sil_rate[band]) & np.isfinite(self.analysis_rate[band])

    def disagreements(self, band: str) -> np.ndarray:
        """Speeds where SIL and analysis disagree on stability: SIL sees growth where the
        analysis is stable or decay where it is unstable. Not counted: within one grid step of a
        change of the analysis verdict (the boundary lies somewhere in that step), and SIL rates
        within the resolution of zero (no verdict)."""
        a = self.analysis_unstable(band)
        near = np.zeros_like(a)
        for i in np.flatnonzero(a[1:] != a[:-1]):
            near[i] = near[i + 1] = True
        bad = (self.sil_unstable(band) & ~a) | (self.sil_stable(band) & a)
        return self.speeds_rpm[bad & ~near & self.judged(band)]


def _log_slope(env: np.ndarray, fs: float, k1: int, k2: int, floor: float) -> float:
    """Least-squares slope (1/s) of log(env) over [k1, k2), stopped where env falls below
    ``floor`` (the loop's quantization floor) or 1e-4 of its value at k1; ``-inf`` if env is
    already below the floor at k1 (the mode decayed before it could be measured)."""
    if k2 - k1 < 10:
        return math.nan
    e = env[k1:k2]
    if e[0] < floor:
        return -math.inf
    low = np.flatnonzero(e < max(floor, 1e-4 * e[0]))
    if low.size:
        e = e[: low[0]]
    if len(e) < 10:
        return -math.inf
    t = np.arange(len(e)) / fs
    return float(np.polyfit(t, np.log(e), 1)[0])


def _band_targets(cfg: Config, rpm: float, fc1_hz: float | None):
    """Per band: (largest real part, its signed whirl frequency in Hz) of the analysis modes."""
    lm = analysis.loop_modes(cfg, float(rpm), fc1_hz)
    s = lm.s[np.abs(lm.s) < 2 * np.pi * 4500]
    f = s.imag / (2 * np.pi)
    out = {}
    for b, (lo, hi) in BANDS_HZ.items():
        sel = (np.abs(f) <= hi) & ((np.abs(f) >= lo) if b != "low" else True)
        if sel.any():
            k = np.argmax(np.where(sel, s.real, -np.inf))
            out[b] = (float(s.real[k]), float(f[k]))
        else:
            out[b] = (-math.inf, math.nan)
    return out


def _whirl_burst(n: int, fs: float, f_signed_hz: float, amp_A: float, cycles: float
                 ) -> np.ndarray:
    """A tilt current burst whirling at ``f_signed_hz`` (forward > 0): x plane ``cos``, y plane
    ``sin``, opposite on bearing b; Hann-tapered, ``cycles`` periods long."""
    u = np.zeros((n, 4))
    m = min(n, int(round(cycles / abs(f_signed_hz) * fs)))
    t = np.arange(m) / fs
    w = np.hanning(m)
    ph = 2 * np.pi * f_signed_hz * t
    ux, uy = amp_A * w * np.cos(ph), amp_A * w * np.sin(ph)
    u[:m, 0], u[:m, 1], u[:m, 2], u[:m, 3] = ux, -ux, uy, -uy
    return u


def speed_scan(cfg: Config, fc1_hz: float | None = None, step_rpm: float = 1200.0,
               duration_s: float = 0.5, low_duration_s: float = 2.0, pulse_A: float = 0.05,
               pulse_s: float = 0.02, burst_A: float = 0.1, burst_cycles: float = 8.0) -> Scan:
    """At each speed of the grid and for each band, a fresh loop (no noise) with an excitation
    aimed at that band; the usable record ends where the DAC saturates or the ADC clips. Growth
    rates from the whirl signals (complex ``x-plane + j y-plane`` tilt and translation of the
    true sensor displacements):

    * ``low`` (precession, cylindrical, integrator): a Hann current pulse (``pulse_s`` long,
      peak ``pulse_A``) on all channels (different weights), a ``low_duration_s`` record; the
      signals low-passed at 150 Hz (8th order, zero
      phase) and decimated to 500 Hz, slope of log|.| after 50 ms, the larger of tilt and
      translation;
    * ``nutation``, ``env``: a Hann-tapered tilt burst whirling at the analysis' least-damped
      mode of the band (``burst_cycles`` periods of ``burst_A``); the tilt demodulated at that
      frequency and low-passed (zero phase) at 20 % of it (40 % with a lower order when the
      record before saturation is short), slope of log|.| after the burst.

    Aiming the excitation keeps the other (possibly unstable) whirls small, so each band gets a
    long linear record. A band whose envelope is already below the loop's quantization floor
    when the window opens has decayed: rate ``-inf`` (stable)."""
    top = cfg.rotor.max_speed_rpm
    speeds = np.arange(0.0, top + 0.5 * step_rpm, step_rpm)
    speeds = speeds[speeds <= top + 1e-9]
    fs = cfg.controller.fs_hz
    n = int(round(duration_s * fs))
    loop = _loop(cfg, 0.0, fc1_hz)
    c = cfg.controller
    dac_max = c.dac_max
    adc_lo, adc_hi = c.adc_min, c.adc_max
    q = 20
    rate = {b: [] for b in BANDS_HZ}
    arate = {b: [] for b in BANDS_HZ}
    afreq = {b: [] for b in BANDS_HZ}
    rec = []
    idx = None if fc1_hz is None else notch_index(cfg, fc1_hz)
    t = np.arange(n) / fs

    def run(rpm, u):
        loop.init()
        if idx is not None:
            loop.set_notch(idx)
        loop.set_speed(rpm)
        loop.reset_plant()
        try:
            blk = loop.run(u.shape[0], u_A=u)
        except FloatingPointError:
            return None, 0
        bad = (np.any(np.abs(blk.dac) >= dac_max, axis=1)
               | np.any((blk.adc <= adc_lo) | (blk.adc >= adc_hi), axis=1))
        return blk.y_m, (int(np.argmax(bad)) if bad.any() else n)

    for rpm in speeds:
        tg = _band_targets(cfg, rpm, fc1_hz)
        for b in BANDS_HZ:
            arate[b].append(tg[b][0])
            afreq[b].append(tg[b][1])
        # low band: a smooth (Hann) pulse, so the fast whirls are hardly excited, and a long
        # record (the slowest poles, e.g. the integrator's, decay at a few 1/s)
        nl = int(round(low_duration_s * fs))
        u = np.zeros((nl, 4))
        m = int(pulse_s * fs)
        u[:m] = np.outer(np.hanning(m), [pulse_A, 0.3 * pulse_A, -0.8 * pulse_A, 0.5 * pulse_A])
        y, L = run(rpm, u)
        rec.append(L / fs)
        if y is not None and L >= int(0.15 * fs):
            r = []
            lp = signal.butter(8, 150.0, fs=fs, output="sos")
            for sgl in (0.5 * (y[:L, 0] - y[:L, 1]) + 0.5j * (y[:L, 2] - y[:L, 3]),
                        0.5 * (y[:L, 0] + y[:L, 1]) + 0.5j * (y[:L, 2] + y[:L, 3])):
                # keep fast (possibly growing) whirls out: 8th-order 150 Hz low-pass, zero phase
                sgl = signal.sosfiltfilt(lp, sgl.real) + 1j * signal.sosfiltfilt(lp, sgl.imag)
                d = sgl[::q]
                r.append(_log_slope(np.abs(d), fs / q, int(0.05 * fs / q), len(d) - 5,
                                    5.0 * c.adc_m_per_lsb))
            rate["low"].append(max(r))
        else:
            rate["low"].append(math.nan)
        for b in ("nutation", "env"):
            fa = tg[b][1]
            if not math.isfinite(fa):
                rate[b].append(math.nan)
                continue
            ub = _whirl_burst(n, fs, fa, burst_A, burst_cycles)
            k_burst = int(round(burst_cycles / abs(fa) * fs))
            y, L = run(rpm, ub)
            r = math.nan
            # narrow filter first; a wider, shorter one when the record is short (fast growth)
            for rel_bw, order, edge in ((0.2, 8, 4.0), (0.4, 4, 2.0)):
                bw = rel_bw * abs(fa)
                k_edge = int(edge / bw * fs)
                if y is None or L < k_burst + 3 * k_edge + 20:
                    continue
                tilt = 0.5 * (y[:L, 0] - y[:L, 1]) + 0.5j * (y[:L, 2] - y[:L, 3])
                sos = signal.butter(order, bw, fs=fs, output="sos")
                base = tilt * np.exp(-2j * np.pi * fa * t[:L])
                env = np.abs(signal.sosfiltfilt(sos, base.real)
                             + 1j * signal.sosfiltfilt(sos, base.imag))
                r = _log_slope(env, fs, k_burst + k_edge, L - k_edge, 0.5 * c.adc_m_per_lsb)
                break
            rate[b].append(r)
    return Scan(fc1_hz, speeds, {b: np.array(v) for b, v in rate.items()},
                {b: np.array(v) for b, v in arate.items()},
                {b: np.array(v) for b, v in afreq.items()}, np.array(rec))


# ----------------------------------------------------------------------------- Fig. 13

@dataclass(frozen=True)
class NotchScan:
    """One continuous run at standstill through the notch table (amb_ctrl_set_notch)."""
    fc1_hz: np.ndarray
    env_rms_m: np.ndarray            # 900..1600 Hz band rms of the x_xa reading, end of each hold
    saturated: np.ndarray
    analysis_zeta: np.ndarray        # flag-branch damping ratio per fc1
    t_s: np.ndarray = field(repr=False)
    x_m: np.ndarray = field(repr=False)


def notch_table_scan(cfg: Config, hold_s: float = 0.4, measure_s: float = 0.1,
                     noise_m_rms: float = 20e-9, u_rms_A: float = 0.01, seed: int = 0,
                     stride: int = 1) -> NotchScan:
    """Fig. 13 in SIL: step through the table (every ``stride``-th entry, ascending fc1), hold each
    entry ``hold_s`` under sensor noise and a small random current, record the ENV band rms over
    the last ``measure_s`` of each hold. Once the ADC clips (the saturated loop has lost the
    rotor; the SIL has no touchdown bearings) the remaining entries are NaN."""
    loop = SilLoop(cfg)
    fs = loop.fs_hz
    grid = np.array(cfg.notch.table_fc1_hz())
    idx = np.arange(0, len(grid), stride)
    n = int(round(hold_s * fs))
    m = int(round(measure_s * fs))
    rng = np.random.default_rng(seed)
    sos = signal.butter(4, BANDS_HZ["env"], btype="bandpass", fs=fs, output="sos")
    c = cfg.controller
    dac_max = c.dac_max
    adc_lo, adc_hi = c.adc_min, c.adc_max
    rms, sat, xs = [], [], []
    lost = False
    for i in idx:
        u = u_rms_A * rng.standard_normal((n, 4))
        nz = noise_m_rms * rng.standard_normal((n, 4))
        if lost:
            rms.append(math.nan)
            sat.append(True)
            xs.append(np.full(n, np.nan))
            continue
        loop.set_notch(int(i))
        try:
            blk = loop.run(n, u_A=u, noise_m=nz)
        except FloatingPointError:          # the rotor was lost (no touchdown bearings here)
            lost = True
            rms.append(math.nan)
            sat.append(True)
            xs.append(np.full(n, np.nan))
            continue
        xb = signal.sosfilt(sos, blk.x_m[:, 0])
        rms.append(float(np.sqrt(np.mean(xb[-m:] ** 2))))
        sat.append(bool(np.any(np.abs(blk.dac[-m:]) >= dac_max)))
        xs.append(blk.x_m[:, 0])
        if np.any((blk.adc <= adc_lo) | (blk.adc >= adc_hi)):
            lost = True                     # the ADC clipped: the saturated loop lost the rotor
    zeta = np.array([analysis.flag_branch(cfg, 0.0, float(grid[i])).damping_ratio for i in idx])
    x = np.concatenate(xs)
    return NotchScan(grid[idx], np.array(rms), np.array(sat), zeta, np.arange(len(x)) / fs, x)


# ----------------------------------------------------------------------------- recovery

@dataclass(frozen=True)
class Recovery:
    """A large sensor-side disturbance that saturates the DAC, and the way back.

    In this design the ADC range (+-250 um) is reached by slow motion long before the DAC
    (+-5 A through kp), so a force on the rotor clips the ADC first; what saturates the DAC is a
    fast disturbance through the derivative path: a burst at the sensor summing point (a probe
    glitch or a shock seen by the sensor). ``linear_*`` is the same burst scaled down by
    ``scale`` (no saturation) and the response scaled back up. Wind-up would show in the
    rigid-body motion (below ``rigid_cutoff_hz``): a slow overshoot, a late return. The ENV,
    rung by the saturated (square-wave) current, decays at its own damping afterwards:
    ``settle_s`` (all of it) is reported beside ``rigid_settle_s``.
    """
    burst_m: float
    burst_s: float
    saturated_samples: int
    adc_clipped_samples: int
    max_y_m: float                   # true sensor displacement, largest
    settle_s: float                  # after the burst, until |y| stays below settle_band_m
    rigid_settle_s: float            # the same for the rigid-body motion (low-passed)
    linear_rigid_settle_s: float
    settle_band_m: float
    final_current_A: float           # mean |i| over the last 0.1 s
    t_s: np.ndarray = field(repr=False)
    y_m: np.ndarray = field(repr=False)
    linear_y_m: np.ndarray = field(repr=False)
    i_A: np.ndarray = field(repr=False)


def recovery(cfg: Config, burst_m: float = 200e-6, burst_s: float = 0.002,
             duration_s: float = 1.0, settle_band_m: float = 2e-6, scale: float = 20.0,
             rigid_cutoff_hz: float = 300.0) -> Recovery:
    """At standstill: ``burst_m`` added to the xa sensor for ``burst_s`` from 0.05 s."""
    loop = SilLoop(cfg)
    fs = loop.fs_hz
    n = int(round(duration_s * fs))
    k0 = int(0.05 * fs)
    k1 = k0 + int(round(burst_s * fs))

    def run(a):
        loop.init()
        loop.reset_plant()
        d = np.zeros((n, 4))
        d[k0:k1, 0] = a
        return loop.run(n, noise_m=d)

    big = run(burst_m)
    lin = run(burst_m / scale)
    c = cfg.controller
    dac_max = c.dac_max
    adc_lo, adc_hi = c.adc_min, c.adc_max
    sat = int(np.sum(np.any(np.abs(big.dac) >= dac_max, axis=1)))
    clip = int(np.sum(np.any((big.adc <= adc_lo) | (big.adc >= adc_hi), axis=1)))
    lp = signal.butter(4, rigid_cutoff_hz, fs=fs, output="sos")

    def settle(y):
        out = np.flatnonzero(np.max(np.abs(y[k1:]), axis=1) > settle_band_m)
        return float((out[-1] + 1) / fs) if out.size else 0.0

    y_lin = scale * lin.y_m
    last = slice(n - int(0.1 * fs), n)
    return Recovery(burst_m, burst_s, sat, clip, float(np.max(np.abs(big.y_m))),
                    settle(big.y_m), settle(signal.sosfiltfilt(lp, big.y_m, axis=0)),
                    settle(signal.sosfiltfilt(lp, y_lin, axis=0)), settle_band_m,
                    float(np.mean(np.abs(big.i_A[last]))), np.arange(n) / fs, big.y_m,
                    y_lin, big.i_A)
