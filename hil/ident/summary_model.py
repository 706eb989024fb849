"""The summary form's model side: a summary of measured numbers (``kind = "summary"``, the schema
in ``codegen/data/paper_measurements.toml``) read and validated, and what a model predicts for
each number (the ENV without notch, the stable and the optimum fc1 band, the flag branch and its
amplitude rise over speed), on the board (sampled) or under the ideal continuous controller."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from codegen.analysis import stable_run
from codegen.config import Config

__all__ = ["Quantity", "read_summary", "SummaryModel", "z_scores", "SUMMARY_WHATS",
           "NAN_PENALTY", "SCAN_HZ"]

SUMMARY_WHATS = ("env_frequency_no_notch", "stable_fc1_band", "optimum_fc1_band", "flag_frequency",
                 "flag_amplitude_rise_db")
SCAN_HZ = np.arange(700.0, 1400.0 + 1e-9, 5.0)     # fc1 scan for the bands (5 Hz, the table step)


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


class SummaryModel:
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
                sw = analysis.sweep(c, list(SCAN_HZ), [speed], sampled=self.sampled)
                z = np.asarray(sw.flag_damping)[:, 0]
                cache[key] = (z, _edges(z, SCAN_HZ))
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
                        ok = (SCAN_HZ >= lo) & (SCAN_HZ <= hi)
                        good = ok & (z >= 0.9 * z[ok].max())
                        sel = SCAN_HZ[good]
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


def z_scores(pred: list[float], qs: list[Quantity]) -> np.ndarray:
    return np.array([(p - q.value) / q.sigma if math.isfinite(p) else NAN_PENALTY
                     for p, q in zip(pred, qs)])

