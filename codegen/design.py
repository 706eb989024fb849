"""Continuous controller design, per channel: a PID for the bearing stiffness K and damping
ratio xi of Table 2, and the passive notch of the paper's eq. 7, ``grades`` in series.

PID derivation
--------------
Each channel sees, at low frequency, half the rotor mass on its bearing (``m_eff = m/2``; the
rotor is symmetric, ``|OA| = |OB|``) and the actuator ``f = ki*i + kx*x``. With the control law
``i = -(Kp + Ki/s + Kd*s/(1 + s/wd)) x`` the bearing behaves, well below ``wd``, as a spring
and a dashpot:

* stiffness ``K = ki*Kp - kx``                 ->  ``Kp = (K + kx)/ki``  (A/m)
* damping   ``c = ki*Kd = 2*xi*sqrt(K*m_eff)``   ->  ``Kd = 2*xi*sqrt(K*m/2)/ki`` (A s/m)
* integral  ``Ki = Kp * 2*pi*integral_corner_hz`` (A/(m s)): removes the static offset under a
  constant load with a corner well below the suspension frequency ``sqrt(K/m_eff)/(2 pi)``.
* derivative roll-off ``wd = 2*pi*derivative_filter_hz`` keeps sensor noise out of the coil.

Sensors sit at ``ls`` and bearings at ``lm`` (non-collocated): in tilt the effective stiffness is
``ki*Kp*ls/lm - kx``, not K. The design keeps the translational K and xi of Table 2 and the
analysis reports the modes as they are.

Notch (eq. 7)
-------------
``G_nf(s) = (s^2 + w1^2) / (s^2 + (w2/Q)(1 - k) s + w2^2)``, ``w1 = 2 pi fc1``, ``w2 =
omega2_ratio * w1``. Its gain is ``(w1/w2)^2`` at DC and 1 at high frequency; the null is at w1.
If the circuit values are known, ``w1 = 1/(C sqrt(3 R1 R2))`` (:func:`fc1_from_circuit`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .config import Config
from .lti import StateSpace, block_diag, series, tf2ss_small
from .model import CHANNELS

__all__ = ["PidDesign", "NotchDesign", "ChannelDesign", "Design", "design_controller",
           "fc1_from_circuit", "pid_ss", "notch_tf", "channel_ss", "controller_ss"]


@dataclass(frozen=True)
class PidDesign:
    kp_A_per_m: float
    ki_A_per_ms: float          # integral gain, A/(m s)
    kd_As_per_m: float
    derivative_filter_hz: float
    integrator_limit_A: float

    def tf_at(self, f_hz: np.ndarray) -> np.ndarray:
        s = 2j * np.pi * np.asarray(f_hz, float)
        wd = 2 * np.pi * self.derivative_filter_hz
        with np.errstate(divide="ignore", invalid="ignore"):
            integ = np.where(s == 0, np.inf, self.ki_A_per_ms / np.where(s == 0, 1, s))
        return self.kp_A_per_m + integ + self.kd_As_per_m * s / (1 + s / wd)


@dataclass(frozen=True)
class NotchDesign:
    fc1_hz: float
    q_factor: float
    feedback_k: float
    omega2_ratio: float
    grades: int

    @property
    def w1_rad_s(self) -> float:
        return 2.0 * math.pi * self.fc1_hz

    @property
    def w2_rad_s(self) -> float:
        return self.omega2_ratio * self.w1_rad_s

    def with_fc1(self, fc1_hz: float) -> "NotchDesign":
        return replace(self, fc1_hz=float(fc1_hz))


@dataclass(frozen=True)
class ChannelDesign:
    name: str
    pid: PidDesign
    notch: NotchDesign


@dataclass(frozen=True)
class Design:
    """The continuous design of all four channels, with the config it came from."""
    config: Config
    channels: tuple[ChannelDesign, ...]

    def with_fc1(self, fc1_hz: float) -> "Design":
        return replace(self, channels=tuple(replace(c, notch=c.notch.with_fc1(fc1_hz))
                                            for c in self.channels))


def fc1_from_circuit(R1_ohm: float, R2_ohm: float, C_F: float) -> float:
    """Centre frequency of the passive notch of Fig. 10: ``w1 = 1/(C sqrt(3 R1 R2))`` (Hz)."""
    if min(R1_ohm, R2_ohm, C_F) <= 0:
        raise ValueError("R1_ohm, R2_ohm and C_F must be positive")
    return 1.0 / (C_F * math.sqrt(3.0 * R1_ohm * R2_ohm)) / (2.0 * math.pi)


def design_pid(cfg: Config) -> PidDesign:
    b, r, c = cfg.bearing, cfg.rotor, cfg.controller
    kp = (b.stiffness_N_per_m + b.kx_N_per_m) / b.ki_N_per_A
    kd = 2.0 * b.damping_ratio * math.sqrt(b.stiffness_N_per_m * r.mass_kg / 2.0) / b.ki_N_per_A
    ki = kp * 2.0 * math.pi * c.integral_corner_hz
    return PidDesign(kp, ki, kd, c.derivative_filter_hz, c.integrator_limit_A)


def design_notch(cfg: Config) -> NotchDesign:
    n = cfg.notch
    return NotchDesign(n.fc1_hz, n.q_factor, n.feedback_k, n.omega2_ratio, n.grades)


def design_controller(cfg: Config) -> Design:
    """PID + notch cascade for each channel (xa, xb, ya, yb); identical for a symmetric rotor."""
    pid, notch = design_pid(cfg), design_notch(cfg)
    return Design(cfg, tuple(ChannelDesign(ch, pid, notch) for ch in CHANNELS))


def notch_tf(notch: NotchDesign) -> tuple[np.ndarray, np.ndarray]:
    """One grade of eq. 7 as ``(num, den)`` in s (descending powers)."""
    w1, w2 = notch.w1_rad_s, notch.w2_rad_s
    return (np.array([1.0, 0.0, w1 * w1]),
            np.array([1.0, w2 / notch.q_factor * (1.0 - notch.feedback_k), w2 * w2]))


def pid_ss(pid: PidDesign) -> StateSpace:
    """Continuous PID, sensor displacement (m) in, current (A) out, positive sign
    (the loop applies ``v = -K y``). States: integrator (if Ki > 0), derivative filter."""
    wd = 2.0 * math.pi * pid.derivative_filter_hz
    kd = pid.kd_As_per_m
    if pid.ki_A_per_ms > 0:
        A = np.diag([0.0, -wd])
        B = np.array([[1.0], [1.0]])
        C = np.array([[pid.ki_A_per_ms, -kd * wd * wd]])
        states = ("pid.int", "pid.dfilt")
    else:
        A = np.array([[-wd]])
        B = np.array([[1.0]])
        C = np.array([[-kd * wd * wd]])
        states = ("pid.dfilt",)
    D = np.array([[pid.kp_A_per_m + kd * wd]])
    return StateSpace(A, B, C, D, states, ("x_m",), ("i_A",))


def channel_ss(ch: ChannelDesign) -> StateSpace:
    """One channel, continuous: the notch cascade then the PID."""
    sys = pid_ss(ch.pid)
    if ch.notch.grades > 0:
        num, den = notch_tf(ch.notch)
        cascade = tf2ss_small(num, den, name="notch0.")
        for g in range(1, ch.notch.grades):
            cascade = series(cascade, tf2ss_small(num, den, name=f"notch{g}."))
        sys = series(cascade, sys)
    return sys


def controller_ss(design: Design) -> StateSpace:
    """All four channels (decentralized), continuous, sensors (m) in, currents (A) out."""
    return block_diag([channel_ss(c) for c in design.channels], [c.name for c in design.channels])
