"""The Python API for a control engineer: config -> plant -> design -> controller -> loops and
margins, as python-control systems.

A thin layer over :mod:`codegen.config`, :mod:`codegen.model` (the one place that builds the
plant), :mod:`codegen.design` and :mod:`codegen.discretize` (the one function that builds the
discrete controller, :func:`codegen.discretize.discrete_controller_ss`); nothing here computes a
model of its own. docs/python_api.md shows it in use (its example runs in a test).

Signs and units: the plant takes the coil-current commands ``i_xa_A ... i_yb_A`` (A) and gives
the sensor displacements ``x_xa_m ... x_yb_m`` (m); the controller maps the sensors to the
commands with a positive sign and the loop closes ``v = -K y`` (the firmware applies the sign).
The loop is broken at the plant input (the actuator command): ``L = K P``, ``S = (I + L)^-1``,
``T = L (I + L)^-1``. Margins are loop-at-a-time: channel ``j`` opened, the other three closed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from .config import Config, load_config, with_overrides
from .design import design_controller
from .discretize import DiscreteDesign, discrete_controller_ss, discretize
from .errors import InputError
from .lti import StateSpace
from .model import CHANNELS, CURRENT_INPUTS, SENSOR_OUTPUTS, continuous_plant, sampled_plant

__all__ = ["load", "plant", "design", "controller", "to_control", "Loops", "loops", "Margins",
           "margins", "margin_frequencies_hz"]


def load(path: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """A config from a TOML file (None: the built-in default) with ``SECTION.KEY=VALUE``
    overrides, validated (:class:`codegen.errors.ConfigError` names a bad key)."""
    cfg = load_config(path)
    return with_overrides(cfg, list(overrides)) if overrides else cfg


def _check_speed(cfg: Config, speed_rpm: float) -> float:
    top = cfg.rotor.max_speed_rpm
    if not (math.isfinite(speed_rpm) and 0.0 <= speed_rpm <= top):
        raise InputError(f"speed_rpm = {speed_rpm:g}: allowed 0 .. rotor.max_speed_rpm = {top:g}")
    return float(speed_rpm)


def _name(s: str) -> str:
    # python-control reads "sys.signal" in signal names: keep ours free of dots
    return s.replace(".", "_")


def to_control(ss: StateSpace) -> control.StateSpace:
    """A :class:`codegen.lti.StateSpace` as a python-control system with its signal names
    (``dt`` = the sample time, s, for a discrete system; 0 for a continuous one)."""
    return control.ss(ss.A, ss.B, ss.C, ss.D, 0 if ss.dt_s is None else ss.dt_s,
                      inputs=[_name(n) for n in ss.inputs], outputs=[_name(n) for n in ss.outputs],
                      states=[_name(n) for n in ss.states])


def plant(cfg: Config, speed_rpm: float, sampled: bool = True,
          effects: bool = True) -> control.StateSpace:
    """The plant at a speed: commands (A) in, sensors (m) out.

    ``sampled=True``: the exact sampled-data plant of the DSP loop
    (:func:`codegen.model.sampled_plant`: actuator, amplifier, ZOH, compute delay, extra delay,
    effects; ``dt = 1/fs``). ``sampled=False``: the continuous rotor + actuator + amplifier.
    ``effects=False`` leaves out the config's ``[effects]``.
    """
    speed = _check_speed(cfg, speed_rpm)
    ss = sampled_plant(cfg, speed, effects) if sampled else continuous_plant(cfg, speed, effects)
    return to_control(ss)


def design(cfg: Config) -> DiscreteDesign:
    """The controller design of a config: PID + eq. 7 notch per channel, discretized (the same
    object the firmware is quantized from)."""
    return discretize(design_controller(cfg))


def controller(dd: DiscreteDesign, speed_rpm: float = 0.0) -> control.StateSpace:
    """The linear discrete controller at a speed, sensors (m) in, commands (A) out, positive
    sign (the loop closes ``v = -K y``), from :func:`codegen.discretize.discrete_controller_ss`:
    the speed schedule's band of that speed (its notch entry and cross feedback), as the firmware
    runs after ``amb_ctrl_set_speed``. The saturations (DAC, integrator clamp) are not part of
    the linear system."""
    k = discrete_controller_ss(dd, speed_rpm=_check_speed(dd.config, speed_rpm))
    return control.ss(k.A, k.B, k.C, k.D, k.dt_s, inputs=list(SENSOR_OUTPUTS),
                      outputs=list(CURRENT_INPUTS), states=[_name(n) for n in k.states])


@dataclass(frozen=True)
class Loops:
    """The loop at one speed, broken at the plant input, all python-control systems (4x4,
    discrete): ``L = K P`` (command in, controller output back), ``S = (I + L)^-1``,
    ``T = L (I + L)^-1``; ``P`` and ``K`` the plant and the controller."""
    speed_rpm: float
    P: control.StateSpace
    K: control.StateSpace
    L: control.StateSpace
    S: control.StateSpace
    T: control.StateSpace

    def channel_loop(self, channel: str) -> control.StateSpace:
        """The SISO loop of one channel with the other three closed (loop-at-a-time)."""
        if channel not in CHANNELS:
            raise InputError(f"channel {channel!r}: allowed {', '.join(CHANNELS)}")
        j = CHANNELS.index(channel)
        others = np.diag([0.0 if k == j else 1.0 for k in range(len(CHANNELS))])
        closed = control.feedback(self.L, control.ss([], [], [], others, self.L.dt))
        return control.ss(closed.A, closed.B[:, [j]], closed.C[[j], :], closed.D[[j]][:, [j]],
                          self.L.dt)


def loops(cfg: Config, speed_rpm: float, dd: DiscreteDesign | None = None) -> Loops:
    """The sampled-data loop of ``cfg`` (designed from ``cfg`` unless ``dd`` is given) at a
    speed: :class:`Loops`."""
    speed = _check_speed(cfg, speed_rpm)
    dd = design(cfg) if dd is None else dd
    P = plant(cfg, speed)
    K = controller(dd, speed)
    L = control.series(P, K)                 # v -> y -> u: K P
    eye = control.ss([], [], [], np.eye(len(CHANNELS)), L.dt)
    S = control.feedback(eye, L)
    T = control.feedback(L, eye)
    return Loops(speed, P, K, L, S, T)


@dataclass(frozen=True)
class Margins:
    """Loop-at-a-time margins of one channel (the other three closed).

    ``gain_margin_low`` / ``gain_margin_high``: the loop gain factors below 1 and above 1 at
    which the closed loop first loses stability (the plant is open-loop unstable, so the gain
    can fall as well as rise; inf / 0 when there is no such crossing); ``phase_margin_deg`` the
    smallest phase margin over the gain crossovers at ``gain_crossover_hz``; the balanced disk
    margin ``disk_margin = 1 / max_w |S - T| / 2`` (skew 0) and the simultaneous gain (dB) and
    phase (deg) variations it guarantees.
    """
    channel: str
    gain_margin_low: float
    gain_margin_high: float
    phase_margin_deg: float
    gain_crossover_hz: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float


def margin_frequencies_hz(fs_hz: float, n: int = 4000) -> np.ndarray:
    """The grid the margins are computed on: 0.1 Hz to just below Nyquist, log-spaced."""
    return np.logspace(-1.0, math.log10(0.4999 * fs_hz), n)


def margins(lp: Loops, channel: str | None = None, n_freq: int = 4000) -> list[Margins]:
    """Gain, phase and disk margins of each channel (or one) of a loop, on
    :func:`margin_frequencies_hz` (crossings interpolated between grid points by
    python-control's ``stability_margins`` on the frequency response)."""
    fs = 1.0 / lp.L.dt
    w = 2.0 * math.pi * margin_frequencies_hz(fs, n_freq)
    out = []
    for ch in ([channel] if channel else CHANNELS):
        Lj = lp.channel_loop(ch)
        gm, pm, _, _, wcp, _ = control.stability_margins(control.frd(Lj, w), returnall=True)
        gm = np.atleast_1d(np.asarray(gm, float))
        low = gm[gm < 1.0]
        high = gm[gm > 1.0]
        pm = np.atleast_1d(np.asarray(pm, float))
        wcp = np.atleast_1d(np.asarray(wcp, float))
        k = int(np.argmin(np.abs(pm))) if pm.size else -1
        dm, dgm, dpm = control.disk_margins(Lj, w)
        out.append(Margins(ch, float(low.max()) if low.size else 0.0,
                           float(high.min()) if high.size else math.inf,
                           float(pm[k]) if k >= 0 else math.inf,
                           float(wcp[k] / (2 * math.pi)) if k >= 0 else math.nan,
                           float(dm), float(dgm), float(dpm)))
    return out
