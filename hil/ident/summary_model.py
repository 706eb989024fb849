"""The summary form's model side: a summary of measured numbers (``kind = "summary"``, the schema
in ``codegen/data/paper_measurements.toml``) read and validated, and what a model predicts for
each number (the ENV without notch, the stable and the optimum fc1 band, the flag branch and its
amplitude rise over speed), on the board (sampled) or under the ideal continuous controller.

A quantity is a :class:`codegen.paper.Quantity`, the type of the paper's numbers
(:data:`codegen.paper.MEASURED`, read from :data:`codegen.paper.MEASUREMENTS_PATH`)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from codegen import analysis
from codegen.analysis import stable_run
from codegen.config import Config
from codegen.errors import InputError
from codegen.paper import Quantity

from .measurement import _load_toml, resolve_toml

__all__ = ["read_summary", "SummaryModel", "Fc1Scan", "fc1_scan", "z_scores",
           "SUMMARY_WHATS", "NAN_PENALTY"]

SUMMARY_WHATS = ("env_frequency_no_notch", "stable_fc1_band", "optimum_fc1_band", "flag_frequency",
                 "flag_amplitude_rise_db")


def read_summary(path) -> tuple[list[Quantity], dict[str, Any]]:
    """Read and validate a summary TOML (``kind = "summary"``; the schema is in the header of
    ``codegen/data/paper_measurements.toml``): one :class:`codegen.paper.Quantity` per number,
    its conditions normalized (``speed_rpm`` default 0, ``grades`` default 2, ``fc1_hz`` None
    for the config's, ``edge``, ``speeds``; other keys such as ``amplitude_db`` kept as they are),
    and the file's other keys. Every defect is one :class:`codegen.errors.InputError` line
    naming the file, the quantity and the key."""
    p = resolve_toml(path)
    data = _load_toml(p)
    qs = data.get("quantity")
    if not isinstance(qs, list) or not qs:
        raise InputError(f"{p}: a summary needs [[quantity]] tables (name, what, value, sigma)")
    out = []
    for k, q in enumerate(qs):
        where = f"{p}: quantity[{k}]"
        if not isinstance(q, dict):
            raise InputError(f"{where}: expected a table with name, what, value, sigma")
        for key in ("name", "what", "value", "sigma"):
            if key not in q:
                raise InputError(f"{where}: missing key {key}")
        if q["what"] not in SUMMARY_WHATS:
            raise InputError(f"{where}.what = {q['what']!r}: allowed {', '.join(SUMMARY_WHATS)}")
        value = _number(f"{where}.value", q["value"])
        sigma = _number(f"{where}.sigma", q["sigma"], lo=0.0, lo_open=True)
        edge = q.get("edge", "")
        if q["what"] in ("stable_fc1_band", "optimum_fc1_band") and edge not in ("lo", "hi"):
            raise InputError(f"{where}.edge = {edge!r}: allowed 'lo' or 'hi'")
        speeds = q.get("speeds", [])
        if not isinstance(speeds, list):
            raise InputError(f"{where}.speeds = {speeds!r}: expected a list of speeds, rpm")
        speeds = tuple(_number(f"{where}.speeds", v, lo=0.0) for v in speeds)
        if q["what"] == "flag_amplitude_rise_db" and len(speeds) != 2:
            raise InputError(f"{where}.speeds = {q.get('speeds')!r}: expected two speeds, rpm")
        grades = q.get("grades", 2)
        if isinstance(grades, bool) or not isinstance(grades, int) or not 0 <= grades <= 4:
            raise InputError(f"{where}.grades = {grades!r}: allowed an integer 0..4")
        params = {kk: vv for kk, vv in q.items()
                  if kk not in ("name", "what", "value", "sigma", "unit", "note")}
        params.update(speed_rpm=_number(f"{where}.speed_rpm", q.get("speed_rpm", 0.0), lo=0.0),
                      grades=grades, edge=edge, speeds=speeds,
                      fc1_hz=(_number(f"{where}.fc1_hz", q["fc1_hz"], lo=0.0, lo_open=True)
                              if "fc1_hz" in q else None))
        out.append(Quantity(str(q["name"]), q["what"], value, sigma, str(q.get("unit", "")),
                            str(q.get("note", "")), params))
    meta = {k: v for k, v in data.items() if k != "quantity"}
    return out, meta


def _number(where: str, v: Any, lo: float = -math.inf, lo_open: bool = False) -> float:
    bad = isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
    if bad or v < lo or (lo_open and v == lo):
        rng = "" if lo == -math.inf else f" {'>' if lo_open else '>='} {lo:g}"
        raise InputError(f"{where} = {v!r}: expected a finite number{rng}")
    return float(v)


class SummaryModel:
    """Every summary quantity for one config, on the board (sampled) or the ideal continuous
    loop; the fc1 scans cached per call.

    A number the model cannot produce is NaN (scored ``NAN_PENALTY`` by :func:`z_scores`): a
    band or optimum when no notch centre of the scan keeps the ENV stable, an amplitude rise
    when the flag branch is unstable at either speed (zeta <= 0), a frequency when the loop has
    no ENV-dominated mode. Anything else that fails raises."""

    def __init__(self, sampled: bool):
        self.sampled = sampled

    def _flag(self, cfg: Config, speed_rpm: float, fc1_hz: float | None):
        """The flag branch (:class:`codegen.analysis.Mode`), None without an ENV-dominated mode."""
        lm = analysis.loop_modes(cfg, speed_rpm, fc1_hz, self.sampled)
        return lm.mode(lm.flag_index()) if lm.env_family().size else None

    def predict(self, cfg: Config, qs: list[Quantity],
                scans: dict[str, Fc1Scan] | None = None) -> list[float]:
        """The prediction for every quantity (NaN where the model cannot produce it); the fc1
        scans behind the band quantities go into ``scans`` by quantity name if given."""
        cache: dict[tuple, Fc1Scan] = {}

        def band(grades: int, speed: float) -> Fc1Scan:
            key = (grades, speed)
            if key not in cache:
                cache[key] = fc1_scan(cfg.replace(notch={"grades": grades}), speed, self.sampled)
            return cache[key]

        out = []
        for q in qs:
            speed, grades, fc1 = q.get("speed_rpm"), q.get("grades"), q.get("fc1_hz")
            lo_edge = q.get("edge") == "lo"
            if q.what == "env_frequency_no_notch":
                c = cfg.replace(notch={"grades": 0})
                v = analysis.env_pole(c, speed, None, self.sampled).freq_hz
            elif q.what in ("stable_fc1_band", "optimum_fc1_band"):
                scan = band(grades, speed)
                if scans is not None:
                    scans[q.name] = scan
                edges = scan.edges if q.what == "stable_fc1_band" else scan.optimum()
                v = edges[0 if lo_edge else 1]
            elif q.what == "flag_frequency":
                m = self._flag(cfg.replace(notch={"grades": grades}), speed, fc1)
                v = math.nan if m is None else m.freq_hz
            else:                                   # flag_amplitude_rise_db
                c = cfg.replace(notch={"grades": grades})
                m0, m1 = (self._flag(c, v_rpm, fc1) for v_rpm in q.get("speeds"))
                z0 = math.nan if m0 is None else m0.damping_ratio
                z1 = math.nan if m1 is None else m1.damping_ratio
                v = 20 * math.log10(z0 / z1) if z0 > 0 and z1 > 0 else math.nan
            out.append(float(v))
        return out


OPTIMUM_SHARE = 0.9     # the optimum band: damping within 10 % of its best over the stable band
SCAN_CHUNK = 8          # notch centres added per step when a scan walks outwards


@dataclass(frozen=True)
class Fc1Scan:
    """The flag-branch damping ``z`` over notch centres ``f_hz`` (the board's table step) at one
    speed; ``limits_hz`` the scan's range (the analysis's ``band_scan_hz``,
    :func:`codegen.analysis.windows`)."""
    f_hz: np.ndarray
    z: np.ndarray
    limits_hz: tuple[float, float]

    @property
    def edges(self) -> tuple[float, float]:
        """The stable band (Hz): edges of the stable run holding the best damping, linearly
        interpolated between scan points; (nan, nan) when no centre is stable."""
        return _edges(self.z, self.f_hz)

    def at_limit(self, v: float) -> bool:
        """True when a band edge ``v`` is the scan's first or last centre (the band extends
        beyond the scan)."""
        return bool(v == self.f_hz[0] or v == self.f_hz[-1])

    def optimum(self) -> tuple[float, float]:
        """(lo, hi) Hz of the centres in the stable band whose damping is within
        ``OPTIMUM_SHARE`` of its best there; (nan, nan) when no centre is stable."""
        lo, hi = self.edges
        if math.isnan(lo):
            return math.nan, math.nan
        ok = (self.f_hz >= lo) & (self.f_hz <= hi)
        sel = self.f_hz[ok & (self.z >= OPTIMUM_SHARE * self.z[ok].max())]
        return float(sel.min()), float(sel.max())


def fc1_scan(cfg: Config, speed_rpm: float, sampled: bool) -> Fc1Scan:
    """The flag-branch damping over notch centres at one speed.

    Starts on the board's table (``notch.table_fc1_hz()``, its step) and walks outwards in the
    same step, ``SCAN_CHUNK`` centres at a time, while the stable run holding the best damping
    reaches an end, up to the analysis's stable-band window (``band_scan_hz`` of
    :func:`codegen.analysis.windows`: around the rotor's own ENV, below Nyquist); when no centre
    of the table is stable the whole window is computed. The band is so found at the cost of its
    own width, for any rotor and table, on the centres the board can realize."""
    lim = analysis.windows(cfg).band_scan_hz
    step = cfg.notch.table_fc1_step_hz

    def z_of(f: np.ndarray) -> np.ndarray:
        if f.size == 0:
            return np.empty(0)
        return np.asarray(analysis.sweep(cfg, list(f), [speed_rpm], sampled=sampled)
                          .flag_damping)[:, 0]

    def room(edge: float, limit: float) -> int:
        return int(math.floor(abs(edge - limit) / step + 1e-9))

    f = np.asarray(cfg.notch.table_fc1_hz(), float)
    z = z_of(f)
    if not (z > 0).any():
        below = f[0] - step * np.arange(room(f[0], lim[0]), 0, -1)
        above = f[-1] + step * np.arange(1, room(f[-1], lim[1]) + 1)
        return Fc1Scan(np.concatenate([below, f, above]),
                       np.concatenate([z_of(below), z, z_of(above)]), lim)
    while True:
        a, b = stable_run(z)
        down = min(SCAN_CHUNK, room(f[0], lim[0])) if a == 0 else 0
        up = min(SCAN_CHUNK, room(f[-1], lim[1])) if b == len(z) - 1 else 0
        if not down and not up:
            return Fc1Scan(f, z, lim)
        below = f[0] - step * np.arange(down, 0, -1)
        above = f[-1] + step * np.arange(1, up + 1)
        f = np.concatenate([below, f, above])
        z = np.concatenate([z_of(below), z, z_of(above)])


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

