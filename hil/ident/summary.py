"""The summary form of the diagnosis: a summary of measured numbers (the paper's, or any file of
the same schema) against the design model on the board and the same rotor under an ideal
continuous controller; the one-parameter candidates fitted on the board model, a forward step to
a pair, the verdict and the gain."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize

from codegen.config import Config
from codegen.paper import Quantity
from codegen.progress import Progress

from .candidates import SEPARATING_DATA, candidates, fmt_params
from .summary_model import NAN_PENALTY, SummaryModel, read_summary, z_scores
from .threads import single_thread_blas

__all__ = ["SummaryDiagnosis", "diagnose_summary", "SUMMARY_METRIC"]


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
    extended_cause: str = "none"                 # what the extended model applies ("none": design)
    at_scan_limit: dict[str, list[bool]] = field(default_factory=dict)   # model -> per quantity

    def discrepancies(self, model: str = "board") -> list[tuple[str, float, float, float]]:
        """(name, measured, predicted, z) sorted by |z|, largest first."""
        rows = [(q.name, q.value, p, float(z)) for q, p, z in
                zip(self.quantities, self.predictions[model], z_scores(self.predictions[model],
                                                                  self.quantities))]
        return sorted(rows, key=lambda r: -abs(r[3]))

    def to_json(self) -> dict[str, Any]:
        return {
            "cause": self.cause, "parameters": self.parameters,
            **({"best_candidate": self.extended_cause}
               if self.cause == "unexplained" and self.extended_cause != "none" else {}),
            "error_nominal": self.error_nominal, "error_extended": self.error_extended,
            "gain": self.error_nominal / self.error_extended if self.error_extended > 0 else None,
            "metric": SUMMARY_METRIC,
            "candidates": self.candidates,
            "kind": "summary",
            "quantities": [{"name": q.name, "what": q.what, "measured": q.value, "sigma": q.sigma,
                            "unit": q.unit,
                            **{f"predicted_{m}": self.predictions[m][i] for m in self.predictions},
                            "at_scan_limit": [m for m, v in self.at_scan_limit.items() if v[i]]}
                           for i, q in enumerate(self.quantities)],
            "model_errors": self.errors,
            "largest_discrepancies": [{"name": n, "measured": v, "predicted": p, "z": z}
                                      for n, v, p, z in self.discrepancies()[:3]],
            "notes": self.notes, "fit_time_s": self.fit_time_s,
            **({"combination": self.combination} if self.combination else {}),
        }

    def cell(self, model: str, i: int, fmt: str = ".1f") -> str:
        """A prediction as text: ``-`` where the model cannot produce it, ``< v`` / ``> v``
        where a band edge is the fc1 scan's limit (the band extends beyond it)."""
        v = self.predictions[model][i]
        if not math.isfinite(v):
            return "-"
        if self.at_scan_limit.get(model, [False] * (i + 1))[i]:
            return f"{'<' if self.quantities[i].get('edge') == 'lo' else '>'} {v:{fmt}}"
        return format(v, fmt)

    def headline(self) -> str:
        """The verdict in one line: the cause, or what the best model found leaves."""
        p = ", ".join(f"{k} = {v:.5g}" for k, v in self.parameters.items())
        if self.cause == "unexplained" and self.extended_cause != "none":
            return (f"cause: unexplained; the best model found, {self.extended_cause} ({p}), "
                    f"leaves error {self.error_extended:.3g} (design model "
                    f"{self.error_nominal:.3g}, gain {self.error_nominal / self.error_extended:.3g})")
        if self.cause in ("none", "unexplained"):
            return f"cause: {self.cause} (design model error {self.error_nominal:.3g})"
        return (f"cause: {self.cause} ({p}): error {self.error_nominal:.3g} -> "
                f"{self.error_extended:.3g}, gain {self.error_nominal / self.error_extended:.3g}")

    def text(self) -> str:
        L = [f"summary: {self.meta.get('source', '')}",
             f"{'quantity':32s} {'measured':>9s} {'board':>9s} {'ideal':>9s} {'extended':>9s}"]
        for i, q in enumerate(self.quantities):
            L.append(f"{q.name:32s} {q.value:9.1f} {self.cell('board', i):>9s} "
                     f"{self.cell('continuous', i):>9s} {self.cell('extended', i):>9s}  {q.unit}")
        L.append(f"error (rms z): board {self.errors['board']:.3g}, ideal continuous "
                 f"{self.errors['continuous']:.3g}, extended {self.errors['extended']:.3g}")
        L.append(self.headline())
        for c in self.candidates:
            pp = ", ".join(f"{k} = {v:.4g}" for k, v in c["parameters"].items())
            L.append(f"  {c['cause']:20s} error {c['error']:8.3g}  {pp}")
        L += [f"note: {n}" for n in self.notes]
        return "\n".join(L) + "\n"


SUMMARY_METRIC = ("sqrt(mean(z^2)), z = (predicted - measured) / sigma over the summary's numbers "
                  f"(a number a model cannot produce counts as z = {NAN_PENALTY:g})")


def diagnose_summary(path, cfg: Config, progress: Progress | None = None) -> SummaryDiagnosis:
    """The summary form: what the design model on the board and the same rotor under an ideal
    continuous controller predict for every measured number; the one-parameter candidates
    fitted on the board model (the second mode is not fitted: a summary of ENV numbers does not
    constrain three mode parameters); the gain.

    ``path``: a summary TOML (or its directory), e.g. :data:`codegen.paper.MEASUREMENTS_PATH`.
    ``progress``: where to report the stages (:class:`codegen.progress.Progress`; default
    quiet)."""
    progress = Progress("diagnose", enabled=False) if progress is None else progress
    with single_thread_blas():
        return _diagnose_summary(path, cfg, progress)


def _diagnose_summary(path, cfg: Config, progress: Progress) -> SummaryDiagnosis:
    t0 = time.perf_counter()
    qs, meta = read_summary(path)
    board, cont = SummaryModel(True), SummaryModel(False)
    scans: dict[str, dict] = {"board": {}, "continuous": {}, "extended": {}}
    progress.update("summary: the design model on the board and under an ideal controller",
                    force=True)
    preds = {"board": board.predict(cfg, qs, scans["board"]),
             "continuous": cont.predict(cfg, qs, scans["continuous"])}
    errs = {k: float(np.sqrt(np.mean(z_scores(v, qs) ** 2))) for k, v in preds.items()}
    n = len(qs)
    fits = []
    singles = [c for c in candidates(cfg) if c.n_params == 1]
    for i, cand in enumerate(singles):
        lo, hi = cand.lo[0], cand.hi[0]
        progress.update(f"summary: fitting {cand.cause}", i + 1, len(singles), force=True)

        def cost(x, cand=cand):
            c = cand.apply(cfg, cand.from_x((min(max(x, lo), hi),)))
            return float(np.sum(z_scores(board.predict(c, qs), qs) ** 2))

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
    chi2_nom = float(np.sum(z_scores(preds["board"], qs) ** 2))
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
            notes.append(f"best single cause {best['cause']} ({fmt_params(best['parameters'])}) "
                         f"leaves rms z = {best['error']:.3g}: no single candidate explains all "
                         f"the numbers")
            combo = _summary_pair(best, fits, cfg, board, qs, progress)
            if combo is not None:
                combination = combo
                notes.append(f"forward step: {combo['cause'].replace('+', ' and ')} "
                             f"({fmt_params(combo['parameters'])}) leave rms z = "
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
    progress.update("summary: the extended model", force=True)
    preds["extended"] = board.predict(ext, qs, scans["extended"])
    for model, vals in preds.items():
        for q, v in zip(qs, vals):
            if not math.isfinite(v):
                notes.append(f"{model}: cannot produce {q.name} (no stable fc1, or the flag branch "
                             f"is unstable at that speed: zeta <= 0)")
    for model, vals in preds.items():
        for q, v in zip(qs, vals):
            scan = scans[model].get(q.name)
            if scan is not None and math.isfinite(v) and scan.at_limit(v):
                notes.append(f"{model}: {q.name} = {v:g} Hz is the limit of the fc1 scan "
                             f"({scan.f_hz[0]:g}-{scan.f_hz[-1]:g} Hz, the analysis's window "
                             f"around the free-free ENV): the band extends beyond it, and its z "
                             f"is a lower bound")
    errs["extended"] = float(np.sqrt(np.mean(z_scores(preds["extended"], qs) ** 2)))
    cands = [{k: v for k, v in f.items() if k != "config"} for f in fits]
    limit = {m: [bool(scans[m].get(q.name) is not None and math.isfinite(v)
                      and scans[m][q.name].at_limit(v)) for q, v in zip(qs, vals)]
             for m, vals in preds.items()}
    applied = ("none" if ext is cfg else
               combination["cause"] if combination is not None and ext is combination["config"]
               else best["cause"])
    res = SummaryDiagnosis(qs, meta, preds, errs, cands, cause, params, errs["board"], e_ext,
                           ext, notes, time.perf_counter() - t0, None, applied, limit)
    if combination is not None:
        res.combination = {k: v for k, v in combination.items() if k != "config"}
    progress.update(f"summary: cause {cause}", force=True)
    return res


def _summary_pair(best: dict, fits: list[dict], cfg: Config, board: SummaryModel,
                  qs: list[Quantity], progress: Progress) -> dict | None:
    """Forward step on the summary: the best single cause plus each other one-parameter cause
    (a 7-point grid of the second with the first applied), the best pair refined jointly."""
    by_name = {c.cause: c for c in candidates(cfg)}
    ca = by_name[best["cause"]]
    xa = ca.to_x(tuple(best["parameters"][n] for n in ca.names))[0]
    n = len(qs)

    def cost(cands, xs):
        c = cfg
        for cand, x in zip(cands, xs):
            c = cand.apply(c, cand.from_x((min(max(x, cand.lo[0]), cand.hi[0]),)))
        return float(np.sum(z_scores(board.predict(c, qs), qs) ** 2)), c

    top = None
    others = [f for f in fits if f["cause"] != best["cause"]]
    for i, f in enumerate(others):
        cb = by_name[f["cause"]]
        progress.update(f"summary: forward step {ca.cause} + {cb.cause}", i + 1, len(others),
                        force=True)
        for xb in np.linspace(cb.lo[0], cb.hi[0], 7):
            c2, _ = cost((ca, cb), (xa, xb))
            if top is None or c2 < top[0]:
                top = (c2, cb, xb)
    if top is None:
        return None
    _, cb, xb = top
    progress.update(f"summary: refining {ca.cause} + {cb.cause}", force=True)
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
