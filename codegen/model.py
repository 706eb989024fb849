"""The plant: the paper's eq. 6 rotor, the actuator, the amplifier, the DSP timing, the effects.

This is the one place that builds the plant for a speed. Design, analysis, SIL, the virtual rig
and the diagnosis all call it, so an extended model (a config with ``[effects]``) is usable
everywhere at once.

Conventions (interfaces.md section 2)
-------------------------------------
* Rotor states, the paper's order: ``X = [x, beta, y, -alpha, xd, betad, yd, -alphad,
  beta', -alpha', beta'd, -alpha'd]`` (SI: m, rad, m/s, rad/s). With a second mode
  (``effects.second_mode_hz > 0``) four modal states ``[q_x, q_y, q_x_dot, q_y_dot]`` follow.
* Inputs: the bearing forces ``[f_xa, f_xb, f_ya, f_yb]`` (N); outputs: the sensor displacements
  ``[x_xa, x_xb, x_ya, x_yb]`` (m). Bearing/sensor ``a`` sits at +lm/+ls on z, ``b`` at -lm/-ls.
* Actuator: ``f_j = ki * i_coil_j + kx * x_bearing_j``; the coil current follows the command
  through a first-order amplifier lag with corner ``amplifier_bandwidth_hz``.
* Timing: the command computed from sample k is held (ZOH) over ``[t_{k+d}, t_{k+d+1})``,
  ``d = compute_delay_samples``, then delayed by ``effects.delay_s``. The sampled-data plant
  below represents that total delay exactly (integer part as a delay line, fractional part by
  splitting the hold interval), not by a Pade approximation.
"""
from __future__ import annotations

import math
import numpy as np
from scipy.linalg import expm

from .config import Config, Effects, Rotor
from .lti import DelayLine, StateSpace

__all__ = [
    "CHANNELS", "ROTOR_STATES", "SENSOR_OUTPUTS", "FORCE_INPUTS", "StateSpace",
    "rpm_to_rad_s", "kk_at_speed", "rotor_model", "eq6_matrices", "continuous_plant",
    "sampled_plant", "loop_delay_s", "hold_integrals",
]

CHANNELS = ("xa", "xb", "ya", "yb")
ROTOR_STATES = ("x_m", "beta_rad", "y_m", "minus_alpha_rad",
                "xdot_m_per_s", "betadot_rad_per_s", "ydot_m_per_s", "minus_alphadot_rad_per_s",
                "beta_disk_rad", "minus_alpha_disk_rad",
                "betadot_disk_rad_per_s", "minus_alphadot_disk_rad_per_s")
SECOND_MODE_STATES = ("q_x", "q_y", "qdot_x", "qdot_y")
FORCE_INPUTS = ("f_xa_N", "f_xb_N", "f_ya_N", "f_yb_N")
SENSOR_OUTPUTS = ("x_xa_m", "x_xb_m", "x_ya_m", "x_yb_m")
CURRENT_INPUTS = ("i_xa_A", "i_xb_A", "i_ya_A", "i_yb_A")


def rpm_to_rad_s(speed_rpm: float) -> float:
    return float(speed_rpm) * 2.0 * math.pi / 60.0


def kk_at_speed(rotor: Rotor, effects: Effects, speed_rpm: float) -> float:
    """Disk-axis stiffness at a speed, with the speed-softening effect:
    ``kk(Omega) = kk * (1 - s * (Omega/Omega_rated)^2)``, in Nm/rad."""
    s = effects.kk_drop_at_rated
    kk = rotor.kk_Nm_per_rad * (1.0 - s * (speed_rpm / rotor.rated_speed_rpm) ** 2)
    if kk <= 0.0:       # the config allows it to max_speed_rpm; a model above that may not hold
        from .errors import InputError
        raise InputError(f"effects.kk_drop_at_rated = {s:g} makes kk <= 0 at {speed_rpm:g} rpm "
                         f"(above rotor.max_speed_rpm the softening law cannot be extrapolated "
                         f"that far): allowed below {(rotor.rated_speed_rpm / speed_rpm) ** 2:g}")
    return kk


def eq6_matrices(rotor: Rotor, speed_rpm: float, kk_Nm_per_rad: float | None = None):
    """The paper's eq. 6 in state-space form, derived from eqs. 2-6.

    Returns ``(A, B, C, Cb)``: 12x12, 12x4 (bearing forces in), 4x12 (sensor displacements out)
    and the 4x12 map to the displacements at the bearings (used by the actuator's ``kx``).
    The printed A of the paper has a spurious 13th column; this is the 12-state original.
    """
    m, J1, J2 = rotor.mass_kg, rotor.J1e_kgm2, rotor.J2e_kgm2
    kk = rotor.kk_Nm_per_rad if kk_Nm_per_rad is None else kk_Nm_per_rad
    kv = rotor.kv_Nms_per_rad
    omega = rpm_to_rad_s(speed_rpm)
    H1, H2 = rotor.J1z_kgm2 * omega, rotor.J2z_kgm2 * omega
    lm, ls = rotor.lm_m, rotor.ls_m
    A = np.zeros((12, 12))
    A[0:4, 4:8] = np.eye(4)
    A[8:10, 10:12] = np.eye(2)
    # axis tilt, x plane (state beta=1, betad=5, disk beta'=8, beta'd=10)
    A[5, [1, 5, 7, 8, 10]] = [-kk / J1, -kv / J1, -H1 / J1, kk / J1, kv / J1]
    # axis tilt, y plane in -alpha (states 3, 7; disk 9, 11)
    A[7, [3, 5, 7, 9, 11]] = [-kk / J1, H1 / J1, -kv / J1, kk / J1, kv / J1]
    # disk tilt
    A[10, [1, 5, 8, 10, 11]] = [kk / J2, kv / J2, -kk / J2, -kv / J2, -H2 / J2]
    A[11, [3, 7, 9, 10, 11]] = [kk / J2, kv / J2, -kk / J2, H2 / J2, -kv / J2]
    B = np.zeros((12, 4))
    B[4, :2] = 1.0 / m
    B[5, :2] = [lm / J1, -lm / J1]
    B[6, 2:] = 1.0 / m
    B[7, 2:] = [lm / J1, -lm / J1]
    C = np.zeros((4, 12))
    C[0, [0, 1]] = [1.0, ls]
    C[1, [0, 1]] = [1.0, -ls]
    C[2, [2, 3]] = [1.0, ls]
    C[3, [2, 3]] = [1.0, -ls]
    Cb = C.copy()
    Cb[:, [1, 3]] *= lm / ls
    return A, B, C, Cb


def rotor_model(cfg: Config, speed_rpm: float, effects: bool = True) -> tuple[StateSpace, np.ndarray]:
    """The free rotor (forces in, sensor displacements out) with the config's effects.

    ``effects=False`` gives the paper's eq. 6 alone. Returns the state space and the bearing
    displacement map ``Cb`` (n_outputs x n_states).
    """
    r, e = cfg.rotor, cfg.effects
    kk = kk_at_speed(r, e, speed_rpm) if effects else r.kk_Nm_per_rad
    A, B, C, Cb = eq6_matrices(r, speed_rpm, kk)
    states = ROTOR_STATES
    if effects and e.second_mode_hz > 0.0:
        # Per plane: q'' + 2 zeta w q' + w^2 q = phi_b (f_a + f_b); each sensor reads phi_s q.
        # Only phi_b*phi_s is observable: phi_b = 1, phi_s = second_mode_gain_per_kg.
        # The mode is not seen by the bearings' negative stiffness (documented simplification).
        w = 2.0 * math.pi * e.second_mode_hz
        z = e.second_mode_damping_ratio
        n = 16
        A2 = np.zeros((n, n))
        A2[:12, :12] = A
        A2[12:14, 14:16] = np.eye(2)
        A2[14:16, 12:14] = -w * w * np.eye(2)
        A2[14:16, 14:16] = -2.0 * z * w * np.eye(2)
        B2 = np.zeros((n, 4))
        B2[:12] = B
        B2[14, :2] = 1.0
        B2[15, 2:] = 1.0
        C2 = np.zeros((4, n))
        C2[:, :12] = C
        g = e.second_mode_gain_per_kg
        C2[0, 12] = C2[1, 12] = g
        C2[2, 13] = C2[3, 13] = g
        Cb2 = np.zeros((4, n))
        Cb2[:, :12] = Cb
        A, B, C, Cb = A2, B2, C2, Cb2
        states = ROTOR_STATES + SECOND_MODE_STATES
    ss = StateSpace(A, B, C, np.zeros((4, 4)), states, FORCE_INPUTS, SENSOR_OUTPUTS)
    return ss, Cb


def continuous_plant(cfg: Config, speed_rpm: float, effects: bool = True,
                     amplifier: bool = True) -> StateSpace:
    """Rotor + actuator (+ amplifier): coil-current command (A) in, sensor displacement (m) out.

    The plant is open-loop unstable (the bearings' negative stiffness ``kx``).
    """
    rot, Cb = rotor_model(cfg, speed_rpm, effects)
    b = cfg.bearing
    A = rot.A + b.kx_N_per_m * rot.B @ Cb
    if not amplifier:
        return StateSpace(A, b.ki_N_per_A * rot.B, rot.C, np.zeros((4, 4)), rot.states,
                          CURRENT_INPUTS, SENSOR_OUTPUTS)
    n = rot.n_states
    wa = 2.0 * math.pi * b.amplifier_bandwidth_hz
    Af = np.zeros((n + 4, n + 4))
    Af[:n, :n] = A
    Af[:n, n:] = b.ki_N_per_A * rot.B
    Af[n:, n:] = -wa * np.eye(4)
    Bf = np.zeros((n + 4, 4))
    Bf[n:, :] = wa * np.eye(4)
    Cf = np.zeros((4, n + 4))
    Cf[:, :n] = rot.C
    states = rot.states + tuple(f"i_coil_{c}_A" for c in CHANNELS)
    return StateSpace(Af, Bf, Cf, np.zeros((4, 4)), states, CURRENT_INPUTS, SENSOR_OUTPUTS)


def loop_delay_s(cfg: Config, effects: bool = True) -> float:
    """Delay from a sample instant to the start of the DAC hold that applies its command, plus
    the extra transport delay: ``d * Ts + delay_s`` (s)."""
    c = cfg.controller
    extra = cfg.effects.delay_s if effects else 0.0
    return c.compute_delay_samples / c.fs_hz + extra


def hold_integrals(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """``(exp(A t), int_0^t exp(A s) ds B)`` from one block exponential."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * t
    M[:n, n:] = B * t
    E = expm(M)
    return E[:n, :n], E[:n, n:]


def sampled_plant(cfg: Config, speed_rpm: float, effects: bool = True,
                  cont: StateSpace | None = None) -> StateSpace:
    """The exact sampled-data plant: command ``v[k]`` computed from sample k (A) in,
    sensor sample ``y[k]`` (m) out.

    The total delay ``tau = d*Ts + delay_s = N*Ts + theta`` (0 <= theta < Ts) is exact: the
    plant input over ``[jTs, jTs+theta)`` is ``v[j-N-1]`` and over ``[jTs+theta, (j+1)Ts)`` it is
    ``v[j-N]``, so ``x[j+1] = Phi x[j] + G1 v[j-N-1] + G0 v[j-N]``; the past commands are states.
    """
    cont = continuous_plant(cfg, speed_rpm, effects) if cont is None else cont
    ts = 1.0 / cfg.controller.fs_hz
    tau = loop_delay_s(cfg, effects)
    N = int(math.floor(tau / ts + 1e-9))
    theta = max(tau - N * ts, 0.0)
    if theta < 1e-12 * ts:
        theta = 0.0
    A, B = cont.A, cont.B
    n, m = B.shape
    if theta == 0.0:
        Phi, G0 = hold_integrals(A, B, ts)
        G1 = None
        L = N
    else:
        Phi_a, G0 = hold_integrals(A, B, ts - theta)
        Phi_b, Gb = hold_integrals(A, B, theta)
        Phi = Phi_a @ Phi_b
        G1 = Phi_a @ Gb
        L = N + 1
    nz = n + L * m
    Ad = np.zeros((nz, nz))
    Bd = np.zeros((nz, m))
    Ad[:n, :n] = Phi

    line = DelayLine(n, m, N, theta)
    past = line.block                   # the state slice holding v[j-k], k >= 1

    if N == 0:
        Bd[:n] += G0
    else:
        Ad[:n, past(N)] += G0
    if G1 is not None:
        Ad[:n, past(N + 1)] += G1
    if L >= 1:
        Bd[past(1)] = np.eye(m)
        for k in range(2, L + 1):
            Ad[past(k), past(k - 1)] = np.eye(m)
    Cd = np.zeros((4, nz))
    Cd[:, :n] = cont.C
    states = cont.states + tuple(f"v_{c}_A[k-{k}]" for k in range(1, L + 1) for c in CHANNELS)
    return StateSpace(Ad, Bd, Cd, np.zeros((4, m)), states, CURRENT_INPUTS, SENSOR_OUTPUTS, ts,
                      line)
