"""Checks of a diagnosis beside the fit: the controller the board ran against the design, the
closed-loop ENV resonance measured against predicted, and what an extended model changes for
the design (stable notch band, flag branch). They fill the report; the decision does not use
them."""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy import optimize

from codegen.config import Config
from codegen.design import design_controller
from codegen.discretize import discrete_controller_ss, discretize
from codegen.lti import freqresp
from codegen.model import sampled_plant

from .fitdata import FitData
from .frf import spectral_kernel
from .response import closed_loop_response, plant_freqresp

__all__ = ["controller_check", "env_mode", "env_comparison", "design_effect"]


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
            fp, zp = env_mode(f, closed_loop_response(plant_freqresp(sampled_plant(c, s.speed_rpm), f), Km))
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

