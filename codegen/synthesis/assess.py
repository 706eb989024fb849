"""What a design does, computed once for the report and the tests: the Campbell diagram, the
least damping and the sensitivity peak vs speed for the nominal model and each uncertainty
corner, each channel's loop margins, the goal, and what the board must deliver.

The per-channel sensitivity and the margins come from the full 4x4 sampled-data loop
(:func:`codegen.model.sampled_plant`, :func:`codegen.discretize.discrete_controller_ss`,
:func:`codegen.lti.freqresp`), the Campbell diagram from the analysis's whirl modes
(:func:`codegen.analysis.loop_modes`): a second computation beside the fast modal evaluator
that the synthesis optimizes on (:mod:`codegen.synthesis.evaluate`), whose numbers are also
reported.

Loop-at-a-time margins of channel j: the loop broken at that channel's command with the other
three closed, ``L_j = 1/(S_i)_jj - 1`` from the input sensitivity ``S_i = (I + K P)^-1``. The
disk margin is the balanced one (skew 0): ``alpha = 1 / max_w |S_j - 1/2|`` with
``S_j = 1/(1 + L_j)``, which guarantees simultaneous gain factors in
``[(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)]`` and phase ``+-2 atan(alpha/2)``. The
classic margins: the gain factors at the crossings of the negative real axis nearest 1
(an AMB loop is open-loop unstable: there is a lower and an upper one) and the phase margin at
the gain crossovers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import analysis
from ..config import Config
from ..design import design_controller
from ..discretize import discrete_controller_ss, discretize
from ..lti import freqresp
from ..model import CHANNELS, sampled_plant
from . import evaluate as E
from .params import params_of_config

__all__ = ["ChannelMargins", "CampbellPoint", "Assessment", "assess", "channel_margins",
           "margin_speeds", "GOAL_ZONES"]

GOAL_ZONES = ((3.0, "A"), (4.0, "B"), (5.0, "C"))    # ISO 14839-3 peak limits A/B, B/C, C/D


@dataclass(frozen=True)
class ChannelMargins:
    """Loop-at-a-time margins of one channel at one speed (module doc)."""
    channel: str
    speed_rpm: float
    peak: float
    disk_margin: float
    disk_gain_margin: tuple[float, float]
    disk_phase_margin_deg: float
    gain_margin: tuple[float, float]
    phase_margin_deg: float


@dataclass(frozen=True)
class CampbellPoint:
    """The nominal loop's oscillatory modes at one speed: frequency (Hz), damping ratio,
    whirl sense (+1 forward, -1 backward, 0 standstill) and dominant group."""
    speed_rpm: float
    freq_hz: np.ndarray
    zeta: np.ndarray
    whirl: np.ndarray
    kind: tuple[str, ...]


@dataclass(frozen=True)
class Assessment:
    """One design on the speed grid: arrays ``[corner, speed]`` from the fast evaluator,
    ``peak_channels [channel, speed]`` on the nominal model from the full 4x4 loop."""
    label: str
    config: Config
    speeds_rpm: np.ndarray
    corners: tuple[E.Corner, ...]
    zeta_min: np.ndarray
    zeta_hz: np.ndarray
    peak: np.ndarray
    peak_hz: np.ndarray
    peak_channels: np.ndarray
    campbell: tuple[CampbellPoint, ...]
    margins: tuple[ChannelMargins, ...]

    @property
    def peak_nominal(self) -> float:
        return float(self.peak[0].max())

    @property
    def peak_uncertain(self) -> float:
        return float(self.peak.max())

    @property
    def zeta_worst(self) -> float:
        return float(self.zeta_min.min())

    def goal(self) -> dict:
        """The synthesis goal on this grid: nominal peak below ``peak_nominal_max``, every
        model below ``peak_uncertain_max``, no mode with negative damping."""
        s = self.config.synthesis
        return {"nominal_zone_A": self.peak_nominal < s.peak_nominal_max,
                "uncertain_zone_B": self.peak_uncertain < s.peak_uncertain_max,
                "all_damped": self.zeta_worst > 0.0}

    def met(self) -> bool:
        return all(self.goal().values())


def margin_speeds(cfg: Config) -> tuple[float, ...]:
    """Standstill, rated, max and the schedule's top."""
    r = cfg.rotor
    return tuple(sorted({0.0, r.rated_speed_rpm, r.max_speed_rpm, cfg.schedule.top_rpm}))


def _grid(cfg: Config) -> np.ndarray:
    """A fine grid for the full-loop checks: the evaluator's, four times denser at the ENV."""
    return E.frequency_grid(cfg, n_log=400, env_step_rel=5e-4)


def channel_margins(cfg: Config, speed_rpm: float, f_hz: np.ndarray | None = None,
                    dd=None) -> tuple[ChannelMargins, ...]:
    """Every channel's loop margins at one speed (module doc), on the nominal model."""
    f = _grid(cfg) if f_hz is None else f_hz
    dd = discretize(design_controller(cfg)) if dd is None else dd
    P = freqresp(sampled_plant(cfg, speed_rpm), f)
    K = freqresp(discrete_controller_ss(dd, speed_rpm=speed_rpm), f)
    eye = np.eye(4)[None]
    Si = np.linalg.inv(eye + K @ P)
    So = np.linalg.inv(eye + P @ K)
    out = []
    for j, ch in enumerate(CHANNELS):
        s = Si[:, j, j]
        L = 1.0 / s - 1.0
        alpha = 1.0 / float(np.max(np.abs(s - 0.5)))
        dgm = ((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha) if alpha < 2 else math.inf)
        dpm = math.degrees(2 * math.atan(alpha / 2))
        out.append(ChannelMargins(ch, float(speed_rpm), float(np.abs(So[:, j, j]).max()), alpha,
                                  dgm, dpm, *_classic(L)))
    return tuple(out)


def _classic(L: np.ndarray) -> tuple[tuple[float, float], float]:
    """Lower/upper gain margin factors and the phase margin (deg) of a loop on a grid."""
    im = L.imag
    cross = np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:]))
    factors = []
    for i in cross:
        t = im[i] / (im[i] - im[i + 1])
        re = L[i].real + t * (L[i + 1].real - L[i].real)
        if re < 0:
            factors.append(-1.0 / re)
    lo = max([k for k in factors if k < 1.0], default=0.0)
    hi = min([k for k in factors if k > 1.0], default=math.inf)
    mag = np.abs(L)
    gc = np.flatnonzero(np.sign(mag[:-1] - 1.0) != np.sign(mag[1:] - 1.0))
    pms = []
    for i in gc:
        t = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        Lc = L[i] + t * (L[i + 1] - L[i])
        pms.append(180.0 - abs(math.degrees(np.angle(Lc))))
    return (lo, hi), (min(pms) if pms else math.inf)


def _campbell(cfg: Config, speeds) -> tuple[CampbellPoint, ...]:
    out = []
    for v in speeds:
        lm = analysis.loop_modes(cfg, float(v))
        osc = np.abs(lm.s.imag) > 2 * math.pi * 0.5
        idx = np.flatnonzero(osc)
        modes = [lm.mode(i) for i in idx]
        whirl = np.array([0 if v == 0 else (1 if m.s.imag > 0 else -1) for m in modes])
        out.append(CampbellPoint(float(v), np.array([m.freq_hz for m in modes]),
                                 np.array([m.damping_ratio for m in modes]), whirl,
                                 tuple(m.kind for m in modes)))
    return tuple(out)


def assess(cfg: Config, label: str, speeds_rpm=None, grid: E.PlantGrid | None = None,
           campbell: bool = True) -> Assessment:
    """Assess the design ``cfg`` pins (its controller keys) on its model (see the module doc).

    ``speeds_rpm`` defaults to 0 .. ``synthesis.speed_factor x max_speed_rpm`` in steps of
    ``synthesis.speed_step_rpm``; a prebuilt ``grid`` (same config model) is reused.
    """
    s = cfg.synthesis
    if grid is None:
        if speeds_rpm is None:
            top = s.speed_factor * cfg.rotor.max_speed_rpm
            n = max(1, int(math.ceil(top / s.speed_step_rpm - 1e-9)))
            speeds_rpm = np.linspace(0.0, top, n + 1)
        grid = E.build_plant_grid(cfg, speeds_rpm, E.uncertainty_corners(cfg))
    speeds = np.unique(grid.speeds_rpm)
    corners = tuple(dict.fromkeys(p.corner for p in grid.points))
    ev = E.evaluate_params(grid, params_of_config(cfg))

    def mat(a):
        m = np.empty((len(corners), len(speeds)))
        for i, p in enumerate(grid.points):
            m[corners.index(p.corner), int(np.searchsorted(speeds, p.speed_rpm))] = a[i]
        return m

    dd = discretize(design_controller(cfg))
    f = _grid(cfg)
    pk = np.empty((4, len(speeds)))
    nominal_hz = mat(ev.peak_hz)[0]
    for k, v in enumerate(speeds):
        ff = np.unique(np.concatenate([f, [nominal_hz[k]]]))
        P = freqresp(sampled_plant(cfg, float(v)), ff)
        K = freqresp(discrete_controller_ss(dd, speed_rpm=float(v)), ff)
        S = np.linalg.inv(np.eye(4)[None] + P @ K)
        pk[:, k] = np.abs(np.diagonal(S, axis1=1, axis2=2)).max(axis=0)
    margins = tuple(m for v in margin_speeds(cfg) for m in channel_margins(cfg, v, f, dd))
    camp = _campbell(cfg, speeds) if campbell else ()
    return Assessment(label, cfg, speeds, corners, mat(ev.zeta_min), mat(ev.zeta_hz),
                      mat(ev.peak), mat(ev.peak_hz), pk, camp, margins)
