"""What the design model gets wrong: compare measured responses with the model, fit every
candidate cause, select, and measure the gain.

Metric (``metric`` in the JSON)
-------------------------------
``error = sqrt(chi2 / dof)``: the weighted RMS of the complex residual of the closed-loop
response from the excitation to the sensors, ``T = (I + P K)^-1 P`` with the design controller
K, computed from the plant estimate as ``S_meas (P_meas - P_model) Si_model`` (an identity), over
every used line, channel pair and speed, each normalized by its standard uncertainty (the plant
variance of :mod:`hil.ident.frf` propagated to first order), ``chi2 = sum 2 |d|^2 / var``, ``dof`` =
number of real residuals (2 per complex value). The plant residual alone is not used: the
open-loop plant has undamped poles (the free rotor's whirl at speed), and where a model pole
sweeps across a line the plant residual spikes, which makes the fit's landscape rugged. The
variance estimated from ``nu = 2 (M - 4)`` real degrees of freedom is inflated by
``nu / (nu - 2)`` so that a model that is right gives ``E[error^2] = 1``. Around the ENV
``P_model`` is the model as the estimate forms it (:func:`model_estimate`: the Welch image of
its closed loop, smoothed by the window's kernel like the data), so the smoothing of the 12 Hz
wide peak is not a residual: it grew with the record length and was named ``env_damping`` for
a correct model at 64 s per speed.

The data must suit the estimate: :mod:`hil.ident.excitation_check` refuses line spectra and sweeps
(their bias is invisible to the variance).

Lines used: the lines of the plant estimate between ``f_lo`` and ``f_hi`` whose median relative
uncertainty over the 16 pairs is below ``max_rel_sigma`` (the informative band: from 15 Hz to
2-4.5 kHz with the rig's default excitation); all of them around the ENV (700-1600 Hz), every
second one elsewhere (:func:`prepare`).

Selection
---------
Each candidate is fitted by weighted least squares on the complex response
(``scipy.optimize.least_squares``, bounded, from the best points of a starting grid). Scores are
BIC (``chi2 + k ln N``, ``N`` real residuals). A candidate is *significant* when it beats the
nominal model by ``Delta BIC > BIC_MARGIN`` and its likelihood-ratio ``chi2_nom - chi2`` exceeds
the 5 % threshold (2.71 for a one-sided single parameter such as a delay >= 0, else the chi2_k
quantile), and it removes more than ``REL_FLOOR * N`` of chi2: with tens of thousands of
residuals a 0.1 % bias of the estimated variances (the weights estimated from the same data)
is "significant" by the first two tests alone; the floor
sets the detection limit at a 1 % drop of error^2. The decision:

* ``none``: no candidate is significant and the nominal model fits within the noise
  (``error_nominal^2 <= FIT_TOL``).
* the best significant candidate, when it fits within the noise (``error^2 <= FIT_TOL``).
* ``unexplained`` otherwise: no candidate is significant but the nominal model misfits, or the
  best candidate still leaves a residual beyond the noise (two effects at once, an effect not in
  the list). The JSON then carries ``best_candidate`` and a ``warnings`` entry with the residual.
  A forward step then fits the best cause jointly with each other significant one-parameter
  cause; the best pair is reported under ``combination``. If it fits within the noise, ``parameters``,
  ``error_extended`` and ``extended.toml`` are the pair's (a warning says so); otherwise they are
  the best single candidate's (a better model than the nominal one, flagged as incomplete).

Candidates within ``TIE_MARGIN`` of the best BIC are reported as ties, with the data that would
separate them (:data:`hil.ident.candidates.SEPARATING_DATA`).
"""
from __future__ import annotations

import contextlib
import ctypes
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, stats

from codegen.analysis import stable_run
from codegen.config import Config
from codegen.design import design_controller
from codegen.discretize import discrete_controller_ss, discretize
from codegen.lti import freqresp
from codegen.model import sampled_plant

from .candidates import SEPARATING_DATA, Candidate, candidates
from .excitation_check import BURST_MAX, SPREAD_MIN, kernel_half_width_hz
from .frf import (Frf, WelchImage, estimate_set, excitation_band_hz, nperseg_for, spectral_kernel,
                  welch_image)
from .measurement import MeasurementSet, read_measurement

__all__ = ["FitData", "CandidateFit", "Diagnosis", "prepare", "fit_candidate", "diagnose",
           "diagnose_path", "env_mode", "METRIC", "FIT_TOL", "BIC_MARGIN", "TIE_MARGIN"]

METRIC = ("sqrt(chi2/dof) of the complex closed-loop residual S_meas (P_meas - P_model) "
          "Si_model = T_meas - T_model (excitation -> sensor with the design controller, from the "
          "plant estimate current command -> sensor; all 16 channel pairs, all speeds, informative "
          "lines) normalized by its standard uncertainty; 1 = within the noise")
FIT_TOL = 1.25          # error^2 up to this counts as "within the noise"
BIC_MARGIN = 10.0       # "very strong" evidence (Kass & Raftery) beyond the parameter penalty
TIE_MARGIN = 10.0
REL_FLOOR = 0.01        # systematic floor: Delta chi2 must exceed this fraction of N


@dataclass(frozen=True)
class SpeedData:
    speed_rpm: float
    f_hz: np.ndarray            # used lines
    P: np.ndarray               # (nf, 4, 4) measured plant
    w: np.ndarray               # (nf, 4, 4) sqrt(2/var_T): real residual weight (closed loop)
    frf: Frf                    # the full estimate (all lines)
    K: np.ndarray               # (nf, 4, 4) the design controller (v = -K y)
    S: np.ndarray               # (nf, 4, 4) measured output sensitivity (I + P K)^-1
    dense: np.ndarray | None = None     # positions (in f_hz) of the lines read as Welch images
    image: WelchImage | None = None     # their fine grid and kernel
    K_fine: np.ndarray | None = None    # the design controller on image.f_fine_hz
    dropped_biased: int = 0             # band lines the excitation check dropped (lines, burst)
    band_hz: tuple[float, float] = (0.0, math.inf)   # the analysed band (f_lo, f_hi)


@dataclass(frozen=True)
class FitData:
    cfg: Config
    speeds: tuple[SpeedData, ...]

    @property
    def n_real(self) -> int:
        return int(sum(2 * s.P.size for s in self.speeds))


@dataclass(frozen=True)
class CandidateFit:
    cause: str
    parameters: dict[str, float]
    chi2: float
    n_params: int
    error: float
    bic: float
    lr: float
    significant: bool
    n_evals: int
    config: Config


@dataclass
class Diagnosis:
    cause: str
    parameters: dict[str, float]
    error_nominal: float
    error_extended: float
    gain: float
    candidates: list[CandidateFit]
    extended: Config
    data: FitData
    ties: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    fit_time_s: float = 0.0
    best: CandidateFit | None = None
    controller_check: list[dict[str, Any]] = field(default_factory=list)
    env: list[dict[str, Any]] = field(default_factory=list)
    design_effect: dict[str, Any] = field(default_factory=dict)
    combination: CandidateFit | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "cause": self.cause, "parameters": self.parameters,
            "error_nominal": self.error_nominal, "error_extended": self.error_extended,
            "gain": self.gain, "metric": METRIC,
            "candidates": [{"cause": c.cause, "parameters": c.parameters, "error": c.error,
                            "score": c.bic, "delta_chi2": c.lr, "significant": c.significant}
                           for c in self.candidates],
        }
        if self.best is not None and self.cause == "unexplained":
            out["best_candidate"] = self.best.cause
        if self.combination is not None:
            out["combination"] = {"causes": self.combination.cause.split("+"),
                                  "parameters": self.combination.parameters,
                                  "error": self.combination.error, "score": self.combination.bic}
        if self.ties:
            out["ties"] = self.ties
        if self.warnings:
            out["warnings"] = self.warnings
        out["speeds_rpm"] = [s.speed_rpm for s in self.data.speeds]
        out["n_lines"] = int(sum(len(s.f_hz) for s in self.data.speeds))
        out["controller_check"] = self.controller_check
        out["env"] = self.env
        if self.design_effect:
            out["design_effect"] = self.design_effect
        out["fit_time_s"] = self.fit_time_s
        return out


# ---------------------------------------------------------------------------- BLAS threads
@contextlib.contextmanager
def single_thread_blas():
    """Run the fit with one BLAS thread: the matrices are 20-30 states, where OpenBLAS threads
    only contend (measured: 19.7 s with the default threads against 4.1 s with one, two cores
    under load). Finds the OpenBLAS libraries numpy and scipy loaded (``/proc/self/maps``) and
    restores their thread counts afterwards; a no-op where that is not possible."""
    restore = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            libs = sorted({ln.split()[-1] for ln in fh if "openblas" in ln and ".so" in ln})
    except OSError:
        libs = []
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", "", "_64_"):
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_get_num_threads{suffix}", None)
            put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                try:
                    n = int(get())
                    put(ctypes.c_int(1))
                    restore.append((put, n))
                except Exception:  # noqa: BLE001 - an unexpected ABI: leave the threads alone
                    pass
                break
    try:
        yield
    finally:
        for put, n in restore:
            put(ctypes.c_int(n))


# ---------------------------------------------------------------------------- model evaluation
def plant_freqresp(ss, f_hz: np.ndarray) -> np.ndarray:
    """Frequency response of a :func:`codegen.model.sampled_plant` (nf, 4, 4), fast.

    The delay-line states (``v_*[k-j]``) form a nilpotent shift whose eigenvectors are
    degenerate, so the general :func:`codegen.lti.freqresp` falls back to one solve per line.
    Here the shift is eliminated exactly, ``B(z) = B_x + sum_j A_x,j z^-j``, and the physical
    part is diagonalized once: ``H = C V diag(1/(z - lam)) V^-1 B(z)``. Falls back to
    :func:`codegen.lti.freqresp` when ``V`` is ill-conditioned."""
    f = np.asarray(f_hz, float)
    line = ss.delay
    if line is None or ss.dt_s is None:
        return freqresp(ss, f)
    n, m, L = line.n_physical, line.n_inputs, line.blocks
    lam, V = np.linalg.eig(ss.A[:n, :n])
    if np.linalg.cond(V) > 1e8:
        return freqresp(ss, f)
    z = np.exp(2j * np.pi * f * ss.dt_s)
    # V^-1 B(z) = V^-1 B_x + sum_j z^-j V^-1 A_x,j: the L + 1 blocks solved once, not per line
    blocks = np.concatenate([ss.B[:n]] + [ss.A[:n, line.block(j)] for j in range(1, L + 1)],
                            axis=1)
    VB = np.linalg.solve(V, blocks.astype(complex)).reshape(n, L + 1, m).transpose(1, 0, 2)
    zpow = z[:, None] ** (-np.arange(L + 1))[None, :]                   # (nf, L + 1)
    VBf = (zpow @ VB.reshape(L + 1, n * m)).reshape(len(f), n, m)      # V^-1 B(z), per line
    CVg = (ss.C[:, :n] @ V)[None] / (z[:, None] - lam[None])[:, None, :]   # (nf, out, n)
    return CVg @ VBf + ss.D[None]


def model_estimate(plant, s: SpeedData) -> np.ndarray:
    """The model plant as the measurement estimates it, (nf, 4, 4) at ``s.f_hz``: its response,
    except on the ``s.dense`` lines (the ENV band), where a 12 Hz wide peak is smoothed by the
    5 Hz estimate's own window: there it is the Welch image ``T_hat Ti_hat^-1`` of the model's
    closed loop with the design controller (T = (I + P K)^-1 P excitation -> sensor,
    Ti = I - K T excitation -> command, both smoothed by the kernel), as P_hat = G_xu G_iu^-1
    forms it from the data. Without it the smoothing reads as extra ENV damping once records
    are long enough (a correct model was diagnosed ``env_damping`` from 64 s records)."""
    if s.image is None:
        return plant_freqresp(plant, s.f_hz)
    rest = np.ones(len(s.f_hz), bool)
    rest[s.dense] = False
    H = plant_freqresp(plant, np.concatenate([s.f_hz[rest], s.image.f_fine_hz]))
    P = np.empty((len(s.f_hz),) + H.shape[1:], complex)
    P[rest] = H[:rest.sum()]
    Pf = H[rest.sum():]
    eye = np.eye(Pf.shape[1])
    Tf = np.linalg.solve(eye + Pf @ s.K_fine, Pf)
    T_hat = s.image.apply(Tf)
    Ti_hat = eye - s.image.apply(s.K_fine @ Tf)
    P[s.dense] = T_hat @ np.linalg.inv(Ti_hat)
    return P


class _PlantCache:
    """Sampled-plant responses at the used lines, cached by (config, speed)."""

    def __init__(self, data: FitData):
        self.data = data
        self.cache: dict[tuple, list[np.ndarray]] = {}
        self.n_evals = 0

    def responses(self, cfg: Config) -> list[np.ndarray]:
        key = _cfg_key(cfg)
        hit = self.cache.get(key)
        if hit is None:
            self.n_evals += 1
            hit = [model_estimate(sampled_plant(cfg, s.speed_rpm), s) for s in self.data.speeds]
            if len(self.cache) > 4000:
                self.cache.clear()
            self.cache[key] = hit
        return hit

    def residual(self, cfg: Config) -> np.ndarray:
        """Weighted closed-loop residual ``S_meas (P_meas - P_model) Si_model``, which is
        exactly ``T_meas - T_model`` for ``T = (I + P K)^-1 P`` (excitation -> sensor) with the
        design controller K: bounded where the open-loop plant has undamped poles (the free
        rotor's whirl modes), so the fit's landscape stays smooth in the parameters."""
        parts = []
        for s, Pm in zip(self.data.speeds, self.responses(cfg)):
            Si = np.linalg.inv(np.eye(Pm.shape[1]) + s.K @ Pm)
            d = (s.S @ (s.P - Pm) @ Si) * s.w
            parts.append(d.real.ravel())
            parts.append(d.imag.ravel())
        return np.concatenate(parts)


def _cfg_key(cfg: Config) -> tuple:
    return tuple(tuple(getattr(cfg, sec).__dict__.values()) for sec in
                 ("rotor", "bearing", "controller", "effects"))


def chi2_of(cache: _PlantCache, cfg: Config) -> float:
    r = cache.residual(cfg)
    return float(r @ r)


# ---------------------------------------------------------------------------- data preparation
def prepare(ms: MeasurementSet, cfg: Config, resolution_hz: float = 5.0, f_lo: float = 15.0,
            f_hi: float | None = None, max_rel_sigma: float = 0.35, decimate: int = 2,
            dense_band_hz: tuple[float, float] = (700.0, 1600.0)) -> FitData:
    """FRF of every run and the informative lines (see the module doc).

    Every line inside ``dense_band_hz`` (the ENV, where the lines are 1-2 per half-power width)
    is kept; outside it every ``decimate``-th line (the response is smooth there: the fit loses
    little and runs twice as fast)."""
    frfs = estimate_set(ms, resolution_hz)
    ctrl = discrete_controller_ss(discretize(design_controller(cfg)))
    f_hi = excitation_band_hz(ms.fs_hz)[1] if f_hi is None else f_hi   # 0.9 fs/2
    speeds = []
    for fr in frfs:
        nu = 2.0 * fr.dof
        var = fr.var_P * (nu / (nu - 2.0))
        rel = np.sqrt(np.median(var, axis=(1, 2))) / np.median(np.abs(fr.P), axis=(1, 2))
        band = (fr.f_hz >= f_lo) & (fr.f_hz <= f_hi)
        _check_excitation_fit(ms, fr, band)
        use = band & (rel < max_rel_sigma) & fr.excitation.ok
        dense = (fr.f_hz >= dense_band_hz[0]) & (fr.f_hz <= dense_band_hz[1])
        use &= dense | (np.arange(len(fr.f_hz)) % max(int(decimate), 1) == 0)
        if use.sum() < 10:
            from codegen.errors import InputError
            raise InputError(f"{ms.path}: run at {fr.speed_rpm:g} rpm has only {int(use.sum())} "
                             f"frequency lines with a relative uncertainty below "
                             f"{max_rel_sigma:g}: excitation too weak for a diagnosis")
        f, P, var_u = fr.f_hz[use], fr.P[use], var[use]
        K = freqresp(ctrl, f)
        dpos = np.flatnonzero(dense[use])
        image = K_fine = None
        if dpos.size:
            image = welch_image(f[dpos], fr.nperseg, ms.fs_hz)
            K_fine = freqresp(ctrl, image.f_fine_hz)
        eye = np.eye(P.shape[1])
        S = np.linalg.inv(eye + P @ K)
        Si = np.linalg.inv(eye + K @ P)
        # first-order propagation of the plant variance into dT = S dP Si (pairs independent)
        var_T = (np.abs(S) ** 2) @ var_u @ (np.abs(Si) ** 2)
        speeds.append(SpeedData(fr.speed_rpm, f, P, np.sqrt(2.0 / var_T), fr, K, S,
                                dpos if dpos.size else None, image, K_fine,
                                int((band & fr.excitation.biased).sum()), (f_lo, f_hi)))
    return FitData(cfg, tuple(speeds))


_EXCITATION_WHY = {
    "lines": "is a line spectrum (a multisine?): within +-{k:g} Hz of an analysis line, under "
             f"{SPREAD_MIN:.0%} of the record's DFT bins hold 90 % of its energy, so the estimate "
             "there is the plant at the nearest excited frequency",
    "burst": "is not stationary (a sweep or a burst?): over "
             f"{BURST_MAX:.0%} of each line's energy falls in 2 of the {{m}} segments, so the "
             "estimate there is a windowed transient, not an average",
}
EXCITATION_FAIL_MAX = 0.2      # fraction of the band's lines the excitation check may drop


def _check_excitation_fit(ms: MeasurementSet, fr: Frf, band: np.ndarray) -> None:
    """Refuse a speed whose excitation biases the Welch estimate (hil.ident.excitation_check) on more
    than EXCITATION_FAIL_MAX of the band's lines: that bias is invisible to the variance, so
    the fit would misread it as a cause. Fewer such lines are dropped (as are unexcited ones)."""
    ex = fr.excitation
    bad = band & ex.biased
    if bad.sum() <= EXCITATION_FAIL_MAX * band.sum():
        return
    why = "lines" if (band & ex.lines).sum() >= (band & ex.burst).sum() else "burst"
    sel = band & getattr(ex, why)
    wh, wc = np.unique(ex.where[sel], return_counts=True)
    f = fr.f_hz[sel]
    from codegen.errors import InputError
    k = kernel_half_width_hz(fr.f_hz[1] - fr.f_hz[0])
    raise InputError(
        f"{ms.path}: {wh[np.argmax(wc)]} ({fr.speed_rpm:g} rpm) "
        f"{_EXCITATION_WHY[why].format(k=k, m=fr.n_segments)}; {bad.sum()} of {band.sum()} lines "
        f"in {fr.f_hz[band][0]:g}-{fr.f_hz[band][-1]:g} Hz fail ({f.min():g}-{f.max():g} Hz), "
        f"over the {EXCITATION_FAIL_MAX:.0%} allowed: the 4x4 Welch estimate needs stationary "
        f"broadband excitation on every channel, e.g. random noise (amb-codesign rig "
        f"--excitation random)")


# ---------------------------------------------------------------------------- fitting
def _lr_threshold(cand: Candidate) -> float:
    if cand.one_sided and cand.n_params == 1:
        return 2.71
    return float(stats.chi2.ppf(0.95, cand.n_params))


def fit_candidate(cand: Candidate, cache: _PlantCache, chi2_nom: float, n_starts: int = 3
                  ) -> CandidateFit:
    """Weighted least squares of one candidate from the best points of its starting grid."""
    cfg0 = cache.data.cfg
    n0 = cache.n_evals
    lo, hi = np.array(cand.lo), np.array(cand.hi)

    def cfg_at(x) -> Config:
        x = np.clip(np.asarray(x, float), lo, hi)
        return cand.apply(cfg0, cand.from_x(tuple(x)))

    if cand.cause == "second_mode":
        starts = _second_mode_starts(cand, cache)
    else:
        scored = sorted((chi2_of(cache, cfg_at(g)), g) for g in cand.grid)
        starts = [np.array(g) for _, g in scored[:n_starts]]
    best_x, best_c = None, math.inf
    span = hi - lo
    for x0 in starts:
        x0 = np.clip(x0, lo + 1e-9 * span, hi - 1e-9 * span)
        res = optimize.least_squares(lambda x: cache.residual(cfg_at(x)), x0, bounds=(lo, hi),
                                     x_scale=np.maximum(span / 20.0, 1e-12),
                                     diff_step=1e-4, xtol=1e-6, ftol=1e-7, max_nfev=60)
        c = float(res.fun @ res.fun)
        if c < best_c:
            best_x, best_c = res.x, c
    cfg = cfg_at(best_x)
    vals = cand.from_x(tuple(np.clip(best_x, lo, hi)))
    params = {n: float(v) for n, v in zip(cand.names, vals)}
    N = cache.data.n_real
    dof = N
    lr = chi2_nom - best_c
    bic = best_c + cand.n_params * math.log(N)
    significant = bool(lr > _lr_threshold(cand) and (chi2_nom - bic) > BIC_MARGIN
                       and lr > REL_FLOOR * N)
    return CandidateFit(cand.cause, params, best_c, cand.n_params, math.sqrt(best_c / dof), bic,
                        lr, significant, cache.n_evals - n0, cfg)


def _second_mode_starts(cand: Candidate, cache: _PlantCache) -> list[np.ndarray]:
    """Grid over (frequency, damping); the modal gain enters linearly (the mode is seen by the
    sensors only: ``P(g) = P_nom + g (P(1) - P_nom)``), so it is solved for in closed form."""
    cfg0 = cache.data.cfg
    nom = cache.responses(cfg0)
    fmax = math.exp(cand.hi[0])
    freqs = np.geomspace(60.0, fmax, 50)
    best = []
    for f2 in freqs:
        for z in (0.003, 0.02, 0.08):
            cfg1 = cand.apply(cfg0, (f2, z, 1.0))
            r1 = [plant_freqresp(sampled_plant(cfg1, s.speed_rpm), s.f_hz)
                  for s in cache.data.speeds]
            num = den = 0.0
            for s, Pn, P1 in zip(cache.data.speeds, nom, r1):
                q = (P1 - Pn) * s.w
                d = (s.P - Pn) * s.w
                num += float(np.sum((q.conj() * d).real))
                den += float(np.sum(np.abs(q) ** 2))
            g = float(np.clip(num / den, cand.lo[2], cand.hi[2])) if den > 0 else 0.0
            gain = num * num / den if den > 0 else 0.0
            best.append((-gain, f2, z, g))
    best.sort()
    return [np.array(cand.to_x((f2, z, g))) for _, f2, z, g in best[:2]]


def fit_combination(cands: list[Candidate], singles: list[CandidateFit], cache: _PlantCache,
                    chi2_nom: float) -> CandidateFit:
    """Two (or more) causes at once, all parameters jointly, from the single-cause fits."""
    cfg0 = cache.data.cfg
    n0 = cache.n_evals
    sizes = [c.n_params for c in cands]
    lo = np.concatenate([c.lo for c in cands])
    hi = np.concatenate([c.hi for c in cands])
    x0 = np.concatenate([np.array(c.to_x(tuple(f.parameters[n] for n in c.names)))
                         for c, f in zip(cands, singles)])
    span = hi - lo

    def split(x):
        out, k = [], 0
        for n in sizes:
            out.append(tuple(np.clip(x[k:k + n], lo[k:k + n], hi[k:k + n])))
            k += n
        return out

    def cfg_at(x) -> Config:
        c = cfg0
        for cand, xs in zip(cands, split(np.asarray(x, float))):
            c = cand.apply(c, cand.from_x(xs))
        return c

    x0 = np.clip(x0, lo + 1e-9 * span, hi - 1e-9 * span)
    res = optimize.least_squares(lambda x: cache.residual(cfg_at(x)), x0, bounds=(lo, hi),
                                 x_scale=np.maximum(span / 20.0, 1e-12), diff_step=1e-4,
                                 xtol=1e-6, ftol=1e-7, max_nfev=80)
    c2 = float(res.fun @ res.fun)
    params: dict[str, float] = {}
    for cand, xs in zip(cands, split(res.x)):
        params.update({n: float(v) for n, v in zip(cand.names, cand.from_x(xs))})
    N = cache.data.n_real
    k = sum(sizes)
    bic = c2 + k * math.log(N)
    return CandidateFit("+".join(c.cause for c in cands), params, c2, k, math.sqrt(c2 / N), bic,
                        chi2_nom - c2, bool(chi2_nom - bic > BIC_MARGIN), cache.n_evals - n0,
                        cfg_at(res.x))


# ---------------------------------------------------------------------------- checks
def controller_check(data: FitData) -> list[dict[str, Any]]:
    """The controller the board runs (from the same data) against the discrete design."""
    K = discrete_controller_ss(discretize(design_controller(data.cfg)))
    out = []
    for s in data.speeds:
        fr = s.frf
        use = np.isin(fr.f_hz, s.f_hz)
        Km = freqresp(K, fr.f_hz[use])
        diag = np.arange(4)
        Kd, Kmd = fr.K[use][:, diag, diag], Km[:, diag, diag]
        z2 = np.abs(Kd - Kmd) ** 2 / np.maximum(fr.var_K[use][:, diag, diag], 1e-300)
        rel = np.abs(Kd - Kmd) / np.abs(Kmd)
        sign = float(np.median(np.real(Kd / Kmd)))
        out.append({"speed_rpm": s.speed_rpm, "median_rel_error": float(np.median(rel)),
                    "chi2_per_dof": float(z2.mean()), "sign": 1 if sign > 0 else -1,
                    "ok": bool(np.median(rel) < 0.05 and sign > 0)})
    return out


def env_mode(f_hz: np.ndarray, H: np.ndarray, band=(800.0, 1500.0), half_width_hz: float = 30.0,
             kernel: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float]:
    """ENV resonance (frequency Hz, damping ratio) from a local fit of the closed-loop response.

    Around the largest peak of ``sum_j |H_jj|`` in ``band`` one pole pair ``p`` is fitted to the
    four diagonal elements, ``H_jj(s) = r_j / (s - p) + a_j + b_j s`` (residues and background
    linear, solved inside; ``p`` by least squares). ``kernel`` (offsets Hz, weights:
    :func:`hil.ident.frf.spectral_kernel`): ``H`` is a Welch estimate, so the pole term is fitted
    smoothed by the same kernel (the linear background is unchanged by a symmetric one); without
    it a peak 12 Hz wide read through 5 Hz Hann lines comes out ~30 % too damped."""
    diag = np.arange(4)
    Hd = H[:, diag, diag]
    inb = (f_hz >= band[0]) & (f_hz <= band[1])
    if inb.sum() < 3:
        return float("nan"), float("nan")
    mag = np.abs(Hd).sum(axis=1)
    k = np.flatnonzero(inb)[np.argmax(mag[inb])]
    fpk = f_hz[k]
    sel = np.abs(f_hz - fpk) <= half_width_hz
    s = 2j * np.pi * f_hz[sel]
    Y = Hd[sel]

    def pole_term(p: complex) -> np.ndarray:
        if kernel is None:
            return 1.0 / (s - p)
        nu, w = kernel
        return (1.0 / (s[:, None] - 2j * np.pi * nu[None, :] - p)) @ w

    def resid(v):
        p = complex(v[0], v[1])
        A = np.column_stack([pole_term(p), np.ones_like(s), s / (2 * np.pi * fpk)])
        coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
        e = (A @ coef - Y) / np.abs(Y).max()
        return np.concatenate([e.real.ravel(), e.imag.ravel()])

    w0 = 2 * np.pi * fpk
    best = None
    for z0 in (0.002, 0.01, 0.04):
        r = optimize.least_squares(resid, [-z0 * w0, w0], x_scale=[w0 * 0.01, w0 * 0.01])
        if best is None or r.cost < best.cost:
            best = r
    p = complex(best.x[0], best.x[1])
    return float(abs(p.imag) / (2 * np.pi)), float(-p.real / abs(p))


def _closed_loop(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``T = (I + P K)^-1 P``: excitation (A) -> sensor (m) for v = -K y + u."""
    eye = np.eye(P.shape[1])[None]
    return np.linalg.solve(eye + P @ K, P)


def env_comparison(data: FitData, cfgs: dict[str, Config]) -> list[dict[str, Any]]:
    """Closed-loop ENV resonance per speed: measured (the loop as it ran: the closed-loop
    estimate excitation -> sensor) against the models (model P with the designed K), the same
    local fit on the same lines.

    The measured response is a Welch estimate: the fit reads it through the estimate's own
    spectral kernel (:func:`hil.ident.frf.spectral_kernel`), without which the damping came out 28 %
    high at 5 Hz lines on rig data where the model is right (0.0068 against 0.0053 at
    standstill; 7 % at 2.5 Hz, 0.2 % at 0.625 Hz: window smoothing, not noise). The decision
    uses the weighted complex fit, not this number."""
    K = discrete_controller_ss(discretize(design_controller(data.cfg)))
    out = []
    for s in data.speeds:
        fr = s.frf
        band = (fr.f_hz >= 700) & (fr.f_hz <= 1600)
        f = fr.f_hz[band]
        Km = freqresp(K, f)
        kern = spectral_kernel(fr.nperseg, fr.fs_hz)
        f_m, z_m = env_mode(f, fr.T[band], kernel=kern)
        row = {"speed_rpm": s.speed_rpm, "measured_hz": f_m, "measured_damping": z_m}
        for name, c in cfgs.items():
            fp, zp = env_mode(f, _closed_loop(plant_freqresp(sampled_plant(c, s.speed_rpm), f), Km))
            row[f"{name}_hz"] = fp
            row[f"{name}_damping"] = zp
        out.append(row)
    return out


def design_effect(nominal: Config, extended: Config, speeds_rpm) -> dict[str, Any]:
    """Stable fc1 band and flag branch over speed, nominal next to extended (codegen.analysis)."""
    try:
        from codegen import analysis
    except ImportError:
        return {"note": "codegen.analysis not available: stable band and flag branch not computed"}
    out: dict[str, Any] = {}
    for name, c in (("nominal", nominal), ("extended", extended)):
        row: dict[str, Any] = {}
        try:
            lo, hi = analysis.stable_fc1_band(c, 0.0)
            row["stable_fc1_band_hz"] = [float(lo), float(hi)]
        except Exception as exc:  # noqa: BLE001 - reported, not hidden
            row["stable_fc1_band_hz"] = f"not computed: {exc}"
        flags = []
        for sp in speeds_rpm:
            try:
                m = analysis.flag_branch(c, sp)
                flags.append({"speed_rpm": sp, "freq_hz": float(m.freq_hz),
                              "damping_ratio": float(m.damping_ratio)})
            except Exception as exc:  # noqa: BLE001
                flags.append({"speed_rpm": sp, "error": str(exc)})
        row["flag_branch"] = flags
        out[name] = row
    return out


# ---------------------------------------------------------------------------- the decision
def diagnose(ms: MeasurementSet, cfg: Config, resolution_hz: float = 5.0,
             with_design_effect: bool = True) -> Diagnosis:
    """Fit every candidate to a measurement set and decide (see the module doc)."""
    with single_thread_blas():
        return _diagnose(ms, cfg, resolution_hz, with_design_effect)


def _diagnose(ms: MeasurementSet, cfg: Config, resolution_hz: float,
              with_design_effect: bool) -> Diagnosis:
    t0 = time.perf_counter()
    data = prepare(ms, cfg, resolution_hz)
    cache = _PlantCache(data)
    N = data.n_real
    chi2_nom = chi2_of(cache, cfg)
    err_nom = math.sqrt(chi2_nom / N)
    fits = [fit_candidate(c, cache, chi2_nom) for c in candidates(cfg)]
    fit_time = time.perf_counter() - t0
    fits.sort(key=lambda f: f.bic)
    best = fits[0]
    sig = [f for f in fits if f.significant]
    warnings: list[str] = []
    for s in data.speeds:
        if s.dropped_biased:
            warnings.append(f"{s.speed_rpm:g} rpm: {s.dropped_biased} lines dropped where the "
                            f"excitation within the estimate's kernel sits in a few bins (a "
                            f"line spectrum, a band edge) or a few segments (a burst): "
                            f"hil.ident.excitation_check")
    notes: list[str] = []
    ties: list[str] = []
    combination: CandidateFit | None = None
    if not sig:
        if err_nom ** 2 <= FIT_TOL:
            cause, params, ext, err_ext = "none", {}, cfg, err_nom
        else:
            cause, params, ext, err_ext = "unexplained", {}, cfg, err_nom
            warnings.append(f"the nominal model misfits (error {err_nom:.3g}) and no single "
                            f"candidate improves it significantly")
    else:
        top = sig[0]
        ties = [f.cause for f in sig[1:] if f.bic - top.bic < TIE_MARGIN]
        params, ext, err_ext = top.parameters, top.config, top.error
        if top.error ** 2 <= FIT_TOL:
            cause = top.cause
        else:
            cause = "unexplained"
            warnings.append(f"best single cause {top.cause} ({_fmt_params(top.parameters)}) "
                            f"leaves error {top.error:.3g} (> {math.sqrt(FIT_TOL):.3g}, noise level "
                            f"1): more than one effect, or one not in the list")
            combo = _best_combination(sig, cache, chi2_nom, cfg)
            if combo is not None:
                combination = combo
                if combo.error ** 2 <= FIT_TOL:
                    params, ext, err_ext = combo.parameters, combo.config, combo.error
                    warnings.append(f"two causes at once, {combo.cause.replace('+', ' and ')} "
                                    f"({_fmt_params(combo.parameters)}), fit within the noise "
                                    f"(error {combo.error:.3g}); extended.toml applies both")
                else:
                    warnings.append(f"no pair of causes fits either (best "
                                    f"{combo.cause.replace('+', ' and ')}: error {combo.error:.3g})")
        for t in ties:
            sep = SEPARATING_DATA.get(frozenset({top.cause, t}), "data at more speeds and lines")
            notes.append(f"tie: {top.cause} and {t} fit equally well; to separate them: {sep}")
        best = top
    if cause == "current_gain" or "current_gain" in ties or (
            cause == "unexplained" and sig and best.cause == "current_gain"):
        notes.append("current_gain: a sensor-gain error scales the plant the same way; the two "
                     "cannot be told apart from this data")
    d = Diagnosis(cause, params, err_nom, err_ext, err_nom / err_ext if err_ext > 0 else math.inf,
                  fits, ext, data, ties, warnings, notes, fit_time, best)
    d.combination = combination
    d.fit_time_s = time.perf_counter() - t0
    d.controller_check = controller_check(data)
    for cc in d.controller_check:
        if not cc["ok"]:
            warnings.append(f"the controller estimated at {cc['speed_rpm']:g} rpm differs from "
                            f"the design (median relative error {cc['median_rel_error']:.3g}, "
                            f"sign {cc['sign']:+d}): the board may not run this config")
    d.env = env_comparison(data, {"nominal": cfg, "extended": ext})
    if with_design_effect:
        d.design_effect = design_effect(cfg, ext, [s.speed_rpm for s in data.speeds])
    return d


def _best_combination(sig: list[CandidateFit], cache: _PlantCache, chi2_nom: float,
                      cfg: Config) -> CandidateFit | None:
    """Forward step: the best single cause plus each other significant one-parameter cause.

    The second cause's start is the best point of its grid with the first cause applied (its
    single-cause fit is no start: alone it compensates the first effect); then both are fitted
    jointly. The pair with the best BIC is returned."""
    by_name = {c.cause: c for c in candidates(cfg)}
    top = sig[0]
    ca = by_name[top.cause]
    best = None
    for fb in sig[1:]:
        cb = by_name[fb.cause]
        if cb.n_params != 1 and ca.n_params != 1:
            continue
        if cb.cause == "second_mode":
            continue                        # three more parameters: not in the forward step
        scored = []
        for g in cb.grid:
            try:
                c2 = chi2_of(cache, cb.apply(top.config, cb.from_x(g)))
            except Exception:  # noqa: BLE001 - a grid point outside the config's range
                continue
            scored.append((c2, g))
        if not scored:
            continue
        g = min(scored)[1]
        start = CandidateFit(cb.cause, {n: v for n, v in zip(cb.names, cb.from_x(g))}, 0.0,
                             cb.n_params, 0.0, 0.0, 0.0, False, 0, top.config)
        cf = fit_combination([ca, cb], [top, start], cache, chi2_nom)
        if best is None or cf.bic < best.bic:
            best = cf
    return best


def _fmt_params(p: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in p.items())


def diagnose_path(path, cfg: Config, resolution_hz: float = 5.0, **kw) -> Diagnosis:
    """Read, validate and diagnose a measurement set directory."""
    from .measurement import resolve_toml, _load_toml
    fs = _load_toml(resolve_toml(path)).get("fs_hz")
    nper = nperseg_for(float(fs), resolution_hz) if isinstance(fs, (int, float)) and fs > 0 else None
    ms = read_measurement(path, nperseg=nper, max_speed_rpm=max(cfg.rotor.max_speed_rpm, 1.0))
    return diagnose(ms, cfg, resolution_hz, **kw)


# ============================================================================ summary form
SUMMARY_WHATS = ("env_frequency_no_notch", "stable_fc1_band", "optimum_fc1_band", "flag_frequency",
                 "flag_amplitude_rise_db")
_SCAN_HZ = np.arange(700.0, 1400.0 + 1e-9, 5.0)     # fc1 scan for the bands (5 Hz, the table step)


@dataclass(frozen=True)
class Quantity:
    name: str
    what: str
    value: float
    sigma: float
    unit: str
    speed_rpm: float = 0.0
    grades: int = 2
    fc1_hz: float | None = None
    edge: str = ""
    speeds: tuple[float, ...] = ()
    note: str = ""


def read_summary(path) -> tuple[list[Quantity], dict[str, Any]]:
    """Read a summary TOML (``kind = "summary"``; schema in ``codegen/data/paper_measurements.toml``)."""
    from codegen.errors import InputError
    from .measurement import _load_toml, resolve_toml
    p = resolve_toml(path)
    data = _load_toml(p)
    qs = data.get("quantity")
    if not isinstance(qs, list) or not qs:
        raise InputError(f"{p}: a summary needs [[quantity]] tables (name, what, value, sigma)")
    out = []
    for k, q in enumerate(qs):
        where = f"{p}: quantity[{k}]"
        for key in ("name", "what", "value", "sigma"):
            if key not in q:
                raise InputError(f"{where}: missing key {key}")
        if q["what"] not in SUMMARY_WHATS:
            raise InputError(f"{where}.what = {q['what']!r}: allowed {', '.join(SUMMARY_WHATS)}")
        for key in ("value", "sigma"):
            v = q[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"{where}.{key} = {v!r}: expected a finite number")
        if q["sigma"] <= 0:
            raise InputError(f"{where}.sigma = {q['sigma']!r}: expected a number > 0")
        edge = q.get("edge", "")
        if q["what"] in ("stable_fc1_band", "optimum_fc1_band") and edge not in ("lo", "hi"):
            raise InputError(f"{where}.edge = {edge!r}: allowed 'lo' or 'hi'")
        speeds = tuple(float(s) for s in q.get("speeds", ()))
        if q["what"] == "flag_amplitude_rise_db" and len(speeds) != 2:
            raise InputError(f"{where}.speeds = {q.get('speeds')!r}: expected two speeds, rpm")
        grades = q.get("grades", 2)
        if not isinstance(grades, int) or not 0 <= grades <= 4:
            raise InputError(f"{where}.grades = {grades!r}: allowed an integer 0..4")
        out.append(Quantity(str(q["name"]), q["what"], float(q["value"]), float(q["sigma"]),
                            str(q.get("unit", "")), float(q.get("speed_rpm", 0.0)), grades,
                            float(q["fc1_hz"]) if "fc1_hz" in q else None, edge, speeds,
                            str(q.get("note", ""))))
    meta = {k: v for k, v in data.items() if k != "quantity"}
    return out, meta


class _SummaryModel:
    """Every summary quantity for one config, on the board (sampled) or the ideal continuous
    loop; results cached per call."""

    def __init__(self, sampled: bool):
        self.sampled = sampled

    def predict(self, cfg: Config, qs: list[Quantity]) -> list[float]:
        from codegen import analysis
        cache: dict[tuple, Any] = {}

        def band(grades: int, speed: float):
            key = ("band", grades, speed)
            if key not in cache:
                c = cfg.replace(notch={"grades": grades})
                sw = analysis.sweep(c, list(_SCAN_HZ), [speed], sampled=self.sampled)
                z = np.asarray(sw.flag_damping)[:, 0]
                cache[key] = (z, _edges(z, _SCAN_HZ))
            return cache[key]

        out = []
        for q in qs:
            try:
                if q.what == "env_frequency_no_notch":
                    c = cfg.replace(notch={"grades": 0})
                    v = analysis.env_pole(c, q.speed_rpm, None, self.sampled).freq_hz
                elif q.what == "stable_fc1_band":
                    lo, hi = band(q.grades, q.speed_rpm)[1]
                    v = lo if q.edge == "lo" else hi
                elif q.what == "optimum_fc1_band":
                    z, (lo, hi) = band(q.grades, q.speed_rpm)
                    if math.isnan(lo):
                        v = math.nan
                    else:
                        ok = (_SCAN_HZ >= lo) & (_SCAN_HZ <= hi)
                        good = ok & (z >= 0.9 * z[ok].max())
                        sel = _SCAN_HZ[good]
                        v = float(sel.min() if q.edge == "lo" else sel.max())
                elif q.what == "flag_frequency":
                    c = cfg.replace(notch={"grades": q.grades})
                    v = analysis.flag_branch(c, q.speed_rpm, q.fc1_hz, self.sampled).freq_hz
                else:                                   # flag_amplitude_rise_db
                    c = cfg.replace(notch={"grades": q.grades})
                    z0 = analysis.flag_branch(c, q.speeds[0], q.fc1_hz, self.sampled).damping_ratio
                    z1 = analysis.flag_branch(c, q.speeds[1], q.fc1_hz, self.sampled).damping_ratio
                    v = 20 * math.log10(z0 / z1) if z0 > 0 and z1 > 0 else math.nan
            except Exception:  # noqa: BLE001 - a model that cannot produce the number: NaN
                v = math.nan
            out.append(float(v))
        return out


def _edges(z: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """Edges (Hz) of the stable run (z > 0) holding the best damping, linearly interpolated."""
    if not (z > 0).any():
        return math.nan, math.nan
    a, b = stable_run(z)
    lo = f[a] if a == 0 else f[a - 1] + (f[a] - f[a - 1]) * (-z[a - 1]) / (z[a] - z[a - 1])
    hi = f[b] if b == len(z) - 1 else f[b] + (f[b + 1] - f[b]) * z[b] / (z[b] - z[b + 1])
    return float(lo), float(hi)


NAN_PENALTY = 30.0       # residual (in sigma) of a number a model cannot produce (no stable fc1)


def _z(pred: list[float], qs: list[Quantity]) -> np.ndarray:
    return np.array([(p - q.value) / q.sigma if math.isfinite(p) else NAN_PENALTY
                     for p, q in zip(pred, qs)])


@dataclass
class SummaryDiagnosis:
    quantities: list[Quantity]
    meta: dict[str, Any]
    predictions: dict[str, list[float]]          # model name -> value per quantity
    errors: dict[str, float]                     # model name -> sqrt(mean z^2)
    candidates: list[dict[str, Any]]
    cause: str
    parameters: dict[str, float]
    error_nominal: float
    error_extended: float
    extended: Config
    notes: list[str] = field(default_factory=list)
    fit_time_s: float = 0.0
    combination: dict[str, Any] | None = None

    def discrepancies(self, model: str = "board") -> list[tuple[str, float, float, float]]:
        """(name, measured, predicted, z) sorted by |z|, largest first."""
        rows = [(q.name, q.value, p, float(z)) for q, p, z in
                zip(self.quantities, self.predictions[model], _z(self.predictions[model],
                                                                  self.quantities))]
        return sorted(rows, key=lambda r: -abs(r[3]))

    def to_json(self) -> dict[str, Any]:
        return {
            "cause": self.cause, "parameters": self.parameters,
            "error_nominal": self.error_nominal, "error_extended": self.error_extended,
            "gain": self.error_nominal / self.error_extended if self.error_extended > 0 else None,
            "metric": SUMMARY_METRIC,
            "candidates": self.candidates,
            "kind": "summary",
            "quantities": [{"name": q.name, "what": q.what, "measured": q.value, "sigma": q.sigma,
                            "unit": q.unit,
                            **{f"predicted_{m}": self.predictions[m][i] for m in self.predictions}}
                           for i, q in enumerate(self.quantities)],
            "model_errors": self.errors,
            "largest_discrepancies": [{"name": n, "measured": v, "predicted": p, "z": z}
                                      for n, v, p, z in self.discrepancies()[:3]],
            "notes": self.notes, "fit_time_s": self.fit_time_s,
            **({"combination": self.combination} if self.combination else {}),
        }

    def text(self) -> str:
        L = [f"summary: {self.meta.get('source', '')}",
             f"{'quantity':32s} {'measured':>9s} {'board':>9s} {'ideal':>9s} {'extended':>9s}"]
        for i, q in enumerate(self.quantities):
            L.append(f"{q.name:32s} {q.value:9.1f} {self.predictions['board'][i]:9.1f} "
                     f"{self.predictions['continuous'][i]:9.1f} {self.predictions['extended'][i]:9.1f}"
                     f"  {q.unit}")
        L.append(f"error (rms z): board {self.errors['board']:.3g}, ideal continuous "
                 f"{self.errors['continuous']:.3g}, extended {self.errors['extended']:.3g}")
        p = ", ".join(f"{k} = {v:.5g}" for k, v in self.parameters.items())
        L.append(f"cause: {self.cause}" + (f" ({p})" if p else "") +
                 f"; gain {self.error_nominal / self.error_extended:.3g}")
        for c in self.candidates:
            pp = ", ".join(f"{k} = {v:.4g}" for k, v in c["parameters"].items())
            L.append(f"  {c['cause']:20s} error {c['error']:8.3g}  {pp}")
        L += [f"note: {n}" for n in self.notes]
        return "\n".join(L) + "\n"


SUMMARY_METRIC = ("sqrt(mean(z^2)), z = (predicted - measured) / sigma over the summary's numbers "
                  f"(a number a model cannot produce counts as z = {NAN_PENALTY:g})")


def diagnose_summary(path, cfg: Config) -> SummaryDiagnosis:
    """The summary form: what the design model on the board and the same rotor under an ideal
    continuous controller predict for every measured number; the one-parameter candidates
    fitted on the board model (the second mode is not fitted: a summary of ENV numbers does not
    constrain three mode parameters); the gain."""
    with single_thread_blas():
        return _diagnose_summary(path, cfg)


def _diagnose_summary(path, cfg: Config) -> SummaryDiagnosis:
    t0 = time.perf_counter()
    qs, meta = read_summary(path)
    board, cont = _SummaryModel(True), _SummaryModel(False)
    preds = {"board": board.predict(cfg, qs), "continuous": cont.predict(cfg, qs)}
    errs = {k: float(np.sqrt(np.mean(_z(v, qs) ** 2))) for k, v in preds.items()}
    n = len(qs)
    fits = []
    for cand in candidates(cfg):
        if cand.n_params != 1:
            continue
        lo, hi = cand.lo[0], cand.hi[0]

        def cost(x, cand=cand):
            x = min(max(x, lo), hi)
            try:
                c = cand.apply(cfg, cand.from_x((x,)))
            except Exception:  # noqa: BLE001 - out of the config's range
                return 1e9
            return float(np.sum(_z(board.predict(c, qs), qs) ** 2))

        grid = np.linspace(lo, hi, 9)
        costs = [cost(g) for g in grid]
        k = int(np.argmin(costs))
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        r = optimize.minimize_scalar(cost, bounds=(a, b), method="bounded",
                                     options={"xatol": 1e-3 * (hi - lo), "maxiter": 14})
        x, c2 = (r.x, r.fun) if r.fun <= costs[k] else (grid[k], costs[k])
        vals = cand.from_x((x,))
        fits.append({"cause": cand.cause, "parameters": {cand.names[0]: float(vals[0])},
                     "error": math.sqrt(c2 / n), "chi2": c2,
                     "score": c2 + math.log(n), "config": cand.apply(cfg, vals)})
    fits.sort(key=lambda f: f["score"])
    chi2_nom = float(np.sum(_z(preds["board"], qs) ** 2))
    best = fits[0]
    notes = []
    combination = None
    # Significance for a handful of numbers: the likelihood-ratio test (chi2_1, 5 %: 3.84; 2.71
    # for a one-sided parameter); "explains" = the remaining rms z is at most 2 (numbers read
    # from figures).
    lr = chi2_nom - best["chi2"]
    if lr > 3.84 and best["error"] <= 2.0:
        cause, params, ext, e_ext = best["cause"], best["parameters"], best["config"], best["error"]
    elif errs["board"] <= 2.0:
        cause, params, ext, e_ext = "none", {}, cfg, errs["board"]
    else:
        cause, params, ext, e_ext = "unexplained", {}, cfg, errs["board"]
        if lr > 3.84:
            params, ext, e_ext = best["parameters"], best["config"], best["error"]
            notes.append(f"best single cause {best['cause']} ({_fmt_params(best['parameters'])}) "
                         f"leaves rms z = {best['error']:.3g}: no single candidate explains all "
                         f"the numbers")
            combo = _summary_pair(best, fits, cfg, board, qs)
            if combo is not None:
                combination = combo
                notes.append(f"forward step: {combo['cause'].replace('+', ' and ')} "
                             f"({_fmt_params(combo['parameters'])}) leave rms z = "
                             f"{combo['error']:.3g}" + (" (within 2: extended.toml applies both)"
                                                         if combo["error"] <= 2.0 else ""))
                if combo["at_bound"]:
                    notes.append(f"the pair's {combo['at_bound']} sits on its fit bound: not "
                                 f"adopted (extended.toml keeps the single cause)")
                elif combo["error"] <= 2.0 or combo["error"] ** 2 * n < best["chi2"] - 3.84:
                    params, ext, e_ext = combo["parameters"], combo["config"], combo["error"]
    ties = [f["cause"] for f in fits[1:] if f["score"] - best["score"] < 2.0]
    for t in ties:
        sep = SEPARATING_DATA.get(frozenset({best["cause"], t}), "more measured numbers")
        notes.append(f"tie: {best['cause']} and {t} explain the numbers about equally; to "
                     f"separate them: {sep}")
    preds["extended"] = board.predict(ext, qs)
    for model, vals in preds.items():
        for q, v in zip(qs, vals):
            if not math.isfinite(v):
                notes.append(f"{model}: cannot produce {q.name} (no stable fc1, or the flag branch "
                             f"is unstable at that speed: zeta <= 0)")
    for model, vals in preds.items():
        for q, v in zip(qs, vals):
            if q.what in ("stable_fc1_band", "optimum_fc1_band") and v in (_SCAN_HZ[0], _SCAN_HZ[-1]):
                notes.append(f"{model}: {q.name} = {v:g} Hz is the limit of the fc1 scan "
                             f"({_SCAN_HZ[0]:g}-{_SCAN_HZ[-1]:g} Hz): the band extends beyond it")
    errs["extended"] = float(np.sqrt(np.mean(_z(preds["extended"], qs) ** 2)))
    cands = [{k: v for k, v in f.items() if k != "config"} for f in fits]
    res = SummaryDiagnosis(qs, meta, preds, errs, cands, cause, params, errs["board"], e_ext,
                           ext, notes, time.perf_counter() - t0)
    if combination is not None:
        res.combination = {k: v for k, v in combination.items() if k != "config"}
    return res


def _summary_pair(best: dict, fits: list[dict], cfg: Config, board: "_SummaryModel",
                  qs: list[Quantity]) -> dict | None:
    """Forward step on the summary: the best single cause plus each other one-parameter cause
    (a 7-point grid of the second with the first applied), the best pair refined jointly."""
    by_name = {c.cause: c for c in candidates(cfg)}
    ca = by_name[best["cause"]]
    xa = ca.to_x(tuple(best["parameters"][n] for n in ca.names))[0]
    n = len(qs)

    def cost(cands, xs):
        c = cfg
        try:
            for cand, x in zip(cands, xs):
                x = min(max(x, cand.lo[0]), cand.hi[0])
                c = cand.apply(c, cand.from_x((x,)))
        except Exception:  # noqa: BLE001 - outside the config's range
            return 1e9, None
        return float(np.sum(_z(board.predict(c, qs), qs) ** 2)), c

    top = None
    for f in fits:
        if f["cause"] == best["cause"]:
            continue
        cb = by_name[f["cause"]]
        for xb in np.linspace(cb.lo[0], cb.hi[0], 7):
            c2, _ = cost((ca, cb), (xa, xb))
            if top is None or c2 < top[0]:
                top = (c2, cb, xb)
    if top is None:
        return None
    _, cb, xb = top
    r = optimize.minimize(lambda v: cost((ca, cb), v)[0], [xa, xb], method="Nelder-Mead",
                          options={"maxfev": 40, "xatol": 1e-3, "fatol": 1e-2,
                                   "initial_simplex": [[xa, xb],
                                                       [xa + 0.05 * (ca.hi[0] - ca.lo[0]), xb],
                                                       [xa, xb + 0.05 * (cb.hi[0] - cb.lo[0])]]})
    c2, c = cost((ca, cb), r.x)
    params = {ca.names[0]: float(ca.from_x((min(max(r.x[0], ca.lo[0]), ca.hi[0]),))[0]),
              cb.names[0]: float(cb.from_x((min(max(r.x[1], cb.lo[0]), cb.hi[0]),))[0])}
    at_bound = [cand.names[0] for cand, x in zip((ca, cb), r.x)
                if min(x - cand.lo[0], cand.hi[0] - x) <= 1e-4 * (cand.hi[0] - cand.lo[0])]
    return {"cause": f"{ca.cause}+{cb.cause}", "parameters": params, "error": math.sqrt(c2 / n),
            "chi2": c2, "score": c2 + 2 * math.log(n), "config": c,
            "at_bound": ", ".join(at_bound)}
