"""The decision on a measurement set: the nominal model, every candidate fitted, the selection,
the diagnosis object and its JSON (docs/formats.md).

Metric (``metric`` in the JSON)
-------------------------------
``error = sqrt(chi2 / dof)``: the weighted RMS of the complex residual of the closed-loop
response from the excitation to the sensors (:mod:`hil.ident.response`), over every used line
(:mod:`hil.ident.fitdata`), channel pair and speed, each normalized by its standard uncertainty,
``chi2 = sum 2 |d|^2 / var``, ``dof`` = number of real residuals (2 per complex value); a model
that is right gives ``E[error^2] = 1``.

Selection
---------
Every candidate is fitted (:mod:`hil.ident.fit`, which also says when a candidate is
*significant*). The decision:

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

import math
import time
from dataclasses import dataclass, field
from typing import Any

from codegen.config import Config
from codegen.progress import Progress

from .candidates import SEPARATING_DATA, candidates, fmt_params
from .checks import controller_check, design_effect, env_comparison
from .fit import CandidateFit, best_combination, fit_candidate
from .fitdata import FitData
from .response import PlantCache, chi2_of

__all__ = ["Diagnosis", "decide", "METRIC", "FIT_TOL", "TIE_MARGIN"]

METRIC = ("sqrt(chi2/dof) of the complex closed-loop residual S_meas (P_meas - P_model) "
          "Si_model = T_meas - T_model (excitation -> sensor with the design controller, from the "
          "plant estimate current command -> sensor; all 16 channel pairs, all speeds, informative "
          "lines) normalized by its standard uncertainty; 1 = within the noise")
FIT_TOL = 1.25          # error^2 up to this counts as "within the noise"
TIE_MARGIN = 10.0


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


def decide(data: FitData, with_design_effect: bool = True, t0: float | None = None,
           progress: Progress | None = None) -> Diagnosis:
    """Fit every candidate to prepared data and decide (see the module doc). ``t0``: the
    ``time.perf_counter()`` the diagnosis started at (default now), for ``fit_time_s``;
    ``progress``: where to report the stages (default: quiet)."""
    t0 = time.perf_counter() if t0 is None else t0
    progress = Progress("diagnose", enabled=False) if progress is None else progress
    cfg = data.cfg
    cache = PlantCache(data)
    N = data.n_real
    chi2_nom = chi2_of(cache, cfg)
    err_nom = math.sqrt(chi2_nom / N)
    cands = candidates(cfg)
    fits = []
    for i, c in enumerate(cands):
        progress.update(f"fitting {c.cause}", i + 1, len(cands), force=True)
        fits.append(fit_candidate(c, cache, chi2_nom))
    fit_time = time.perf_counter() - t0
    fits.sort(key=lambda f: f.bic)
    best = fits[0]
    sig = [f for f in fits if f.significant]
    warnings: list[str] = list(data.converter_warnings)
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
            warnings.append(f"best single cause {top.cause} ({fmt_params(top.parameters)}) "
                            f"leaves error {top.error:.3g} (> {math.sqrt(FIT_TOL):.3g}, noise level "
                            f"1): more than one effect, or one not in the list")
            progress.update(f"forward step from {top.cause}", force=True)
            combo = best_combination(sig, cache, chi2_nom, cfg)
            if combo is not None:
                combination = combo
                if combo.error ** 2 <= FIT_TOL:
                    params, ext, err_ext = combo.parameters, combo.config, combo.error
                    warnings.append(f"two causes at once, {combo.cause.replace('+', ' and ')} "
                                    f"({fmt_params(combo.parameters)}), fit within the noise "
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
    progress.update("board check and ENV resonance", force=True)
    d.controller_check = controller_check(data)
    for cc in d.controller_check:
        if not cc["ok"]:
            warnings.append(f"the controller estimated at {cc['speed_rpm']:g} rpm differs from "
                            f"the design (median relative error {cc['median_rel_error']:.3g}, "
                            f"sign {cc['sign']:+d}): the board may not run this config")
    d.env = env_comparison(data, {"nominal": cfg, "extended": ext})
    if with_design_effect:
        progress.update("design effect (stable fc1 band, flag branch)", force=True)
        d.design_effect = design_effect(cfg, ext, [s.speed_rpm for s in data.speeds])
    progress.update(f"cause {cause}", force=True)
    return d

