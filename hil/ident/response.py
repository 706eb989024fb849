"""Model evaluation for the fit: the sampled plant's frequency response (fast), the model as the
Welch estimate forms it, and the weighted closed-loop residual, cached per config.

The residual (the ``metric`` of :mod:`hil.ident.decision`) is the complex closed-loop residual
``S_meas (P_meas - P_model) Si_model = T_meas - T_model`` of the response from the excitation to
the sensors, ``T = (I + P K)^-1 P`` with the controller K that ran (:mod:`hil.ident.board`), normalized per line and
channel pair by its standard uncertainty (the weights of :class:`hil.ident.fitdata.SpeedData`).
The plant residual alone is not used: the open-loop plant has undamped poles (the free rotor's
whirl at speed), and where a model pole sweeps across a line the plant residual spikes, which
makes the fit's landscape rugged. ``P_model`` is the model as the estimate forms it
(:func:`model_estimate`: the Welch image of its closed loop, smoothed by the window's kernel
like the data) on every line but the lowest, for every model alike, so the smoothing of a sharp
peak is not a residual: around the 12 Hz wide ENV peak it grew with the record length and was
named ``env_damping`` for a correct model at 64 s per speed; read as an image only around a
candidate's own mode, the switch alone was named ``second_mode``.
"""
from __future__ import annotations

import numpy as np

from codegen.config import Config
from codegen.lti import freqresp
from codegen.model import sampled_plant

from .fitdata import FitData, SpeedData

__all__ = ["plant_freqresp", "model_estimate", "closed_loop_response", "PlantCache", "chi2_of"]


def plant_freqresp(ss, f_hz: np.ndarray) -> np.ndarray:
    """Frequency response of a :func:`codegen.model.sampled_plant` (nf, 4, 4), fast.

    The delay-line states (``v_*[k-j]``) form a nilpotent shift whose eigenvectors are
    degenerate, so the general :func:`codegen.lti.freqresp` falls back to one solve per line.
    Here the shift is eliminated exactly, ``B(z) = B_x + sum_j A_x,j z^-j``, and the physical
    part is diagonalized once: ``H = C V diag(1/(z - lam)) V^-1 B(z)``. Falls back to
    :func:`codegen.lti.freqresp` when ``V`` is ill-conditioned."""
    f = np.asarray(f_hz, float)
    line = ss.delay
    if line is None or ss.dt_s is None:
        return freqresp(ss, f)
    n, m, L = line.n_physical, line.n_inputs, line.blocks
    lam, V = np.linalg.eig(ss.A[:n, :n])
    if np.linalg.cond(V) > 1e8:
        return freqresp(ss, f)
    z = np.exp(2j * np.pi * f * ss.dt_s)
    # V^-1 B(z) = V^-1 B_x + sum_j z^-j V^-1 A_x,j: the L + 1 blocks solved once, not per line
    blocks = np.concatenate([ss.B[:n]] + [ss.A[:n, line.block(j)] for j in range(1, L + 1)],
                            axis=1)
    VB = np.linalg.solve(V, blocks.astype(complex)).reshape(n, L + 1, m).transpose(1, 0, 2)
    zpow = z[:, None] ** (-np.arange(L + 1))[None, :]                   # (nf, L + 1)
    VBf = (zpow @ VB.reshape(L + 1, n * m)).reshape(len(f), n, m)      # V^-1 B(z), per line
    CVg = (ss.C[:, :n] @ V)[None] / (z[:, None] - lam[None])[:, None, :]   # (nf, out, n)
    return CVg @ VBf + ss.D[None]



def model_estimate(plant, s: SpeedData) -> np.ndarray:
    """The model plant as the measurement estimates it, (nf, 4, 4) at ``s.f_hz``: on the
    ``s.dense`` lines (all but the lowest, :mod:`hil.ident.fitdata`) the Welch image
    ``T_hat Ti_hat^-1`` of the model's closed loop with the controller that ran (T = (I + P K)^-1
    P excitation -> sensor, Ti = I - K T excitation -> command, both smoothed by the estimate's
    kernel), as P_hat = G_xu G_iu^-1 forms it from the data; its response elsewhere. Without
    it a 12 Hz wide ENV peak smoothed by the 5 Hz estimate reads as extra ENV damping once
    records are long enough (a correct model was diagnosed ``env_damping`` from 64 s
    records)."""
    dense, image, K_fine = s.dense, s.image, s.K_fine
    if image is None:
        return plant_freqresp(plant, s.f_hz)
    rest = np.ones(len(s.f_hz), bool)
    rest[dense] = False
    H = plant_freqresp(plant, np.concatenate([s.f_hz[rest], image.f_fine_hz]))
    P = np.empty((len(s.f_hz),) + H.shape[1:], complex)
    P[rest] = H[:rest.sum()]
    Pf = H[rest.sum():]
    eye = np.eye(Pf.shape[1])
    Tf = np.linalg.solve(eye + Pf @ K_fine, Pf)
    T_hat = image.apply(Tf)
    Ti_hat = eye - image.apply(K_fine @ Tf)
    P[dense] = T_hat @ np.linalg.inv(Ti_hat)
    return P


class PlantCache:
    """Sampled-plant responses at the used lines, cached by (config, speed)."""

    def __init__(self, data: FitData):
        self.data = data
        self.cache: dict[tuple, list[np.ndarray]] = {}
        self.n_evals = 0

    def responses(self, cfg: Config) -> list[np.ndarray]:
        key = _cfg_key(cfg)
        hit = self.cache.get(key)
        if hit is None:
            self.n_evals += 1
            hit = [model_estimate(sampled_plant(cfg, s.speed_rpm), s)
                   for s in self.data.speeds]
            if len(self.cache) > 4000:
                self.cache.clear()
            self.cache[key] = hit
        return hit

    def residual(self, cfg: Config) -> np.ndarray:
        """Weighted closed-loop residual ``S_meas (P_meas - P_model) Si_model``, which is
        exactly ``T_meas - T_model`` for ``T = (I + P K)^-1 P`` (excitation -> sensor) with the
        controller K: bounded where the open-loop plant has undamped poles (the free
        rotor's whirl modes), so the fit's landscape stays smooth in the parameters."""
        parts = []
        for s, Pm in zip(self.data.speeds, self.responses(cfg)):
            Si = np.linalg.inv(np.eye(Pm.shape[1]) + s.K @ Pm)
            d = (s.S @ (s.P - Pm) @ Si) * s.w
            parts.append(d.real.ravel())
            parts.append(d.imag.ravel())
        return np.concatenate(parts)


def _cfg_key(cfg: Config) -> tuple:
    return tuple(tuple(getattr(cfg, sec).__dict__.values()) for sec in
                 ("rotor", "bearing", "controller", "effects"))


def chi2_of(cache: PlantCache, cfg: Config) -> float:
    r = cache.residual(cfg)
    return float(r @ r)


def closed_loop_response(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``T = (I + P K)^-1 P``: excitation (A) -> sensor (m) for v = -K y + u."""
    eye = np.eye(P.shape[1])[None]
    return np.linalg.solve(eye + P @ K, P)
