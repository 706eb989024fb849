"""Fitting candidate causes to a measurement set: one cause (weighted least squares from the best
points of its starting grid), several at once, and the forward step from the best single cause.

Each candidate is fitted by weighted least squares on the complex closed-loop residual of
:class:`hil.ident.response.PlantCache` (``scipy.optimize.least_squares``, bounded). Scores are
BIC (``chi2 + k ln N``, ``N`` real residuals). A candidate is *significant* when it beats the
nominal model by ``Delta BIC > BIC_MARGIN`` and its likelihood-ratio ``chi2_nom - chi2`` exceeds
the 5 % threshold (2.71 for a one-sided single parameter such as a delay >= 0, else the chi2_k
quantile), and it removes more than ``REL_FLOOR * N`` of chi2: with tens of thousands of
residuals a 0.1 % bias of the estimated variances (the weights estimated from the same data)
is "significant" by the first two tests alone; the floor sets the detection limit at a 1 % drop
of error^2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from codegen.config import Config
from codegen.model import sampled_plant

from .candidates import Candidate, candidates
from .response import PlantCache, chi2_of, plant_freqresp

__all__ = ["CandidateFit", "fit_candidate", "fit_combination", "best_combination", "BIC_MARGIN",
           "REL_FLOOR"]

BIC_MARGIN = 10.0       # "very strong" evidence (Kass & Raftery) beyond the parameter penalty
REL_FLOOR = 0.01        # systematic floor: Delta chi2 must exceed this fraction of N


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


def _lr_threshold(cand: Candidate) -> float:
    if cand.one_sided and cand.n_params == 1:
        return 2.71
    return float(stats.chi2.ppf(0.95, cand.n_params))


def fit_candidate(cand: Candidate, cache: PlantCache, chi2_nom: float, n_starts: int = 3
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


def _second_mode_starts(cand: Candidate, cache: PlantCache) -> list[np.ndarray]:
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


def fit_combination(cands: list[Candidate], singles: list[CandidateFit], cache: PlantCache,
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


def best_combination(sig: list[CandidateFit], cache: PlantCache, chi2_nom: float,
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
        if not cb.grid:
            continue
        scored = [(chi2_of(cache, cb.apply(top.config, cb.from_x(g))), g) for g in cb.grid]
        g = min(scored)[1]
        start = CandidateFit(cb.cause, {n: v for n, v in zip(cb.names, cb.from_x(g))}, 0.0,
                             cb.n_params, 0.0, 0.0, 0.0, False, 0, top.config)
        cf = fit_combination([ca, cb], [top, start], cache, chi2_nom)
        if best is None or cf.bic < best.bic:
            best = cf
    return best

