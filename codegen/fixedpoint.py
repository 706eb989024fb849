"""Python integer model of one ``amb_ctrl_step``: the reference the compiled C matches bit for bit.

Plain Python integers (unbounded) carry every value, and each int64 intermediate is checked
against its bound, so the model also proves that the C (which uses int64) cannot overflow on
the samples it is run on. The arithmetic is the contract of :mod:`codegen.quantize` (and of
``firmware/runtime/amb_ctrl.h``); the order of operations is the C's:

per step: adopt the pending notch entry and cross gains; then, a block, every channel's front
``x = clamp(adc) * 2**input_shift`` -> DF1 sections (node histories shared: the output history of
section k is the input history of section k+1) -> the notch output ``e`` and the derivative node
``w``; then every channel's output: PID on ``e`` and ``w`` plus the cross feedback, ``kc`` times
the other plane's ``w`` and ``kcp`` times its ``e`` (in antiphase), ``dac = -sat(out)``.

Speed: :meth:`FixedPointController.set_speed` (``amb_ctrl_set_speed``) takes whole rpm, selects
the band and computes its cross gains in integers; it sets the pending notch entry to the band's
(:meth:`set_notch` overrides it until the next ``set_speed``).

Notch switch: the DF1 node histories are *kept*. They are past input and output samples of
the cascade, valid signals in the same format whichever coefficients come next, so the new
filter starts from the signal's recent past (a transient bounded by the coefficient change)
instead of from zero, which would inject a step of the full signal amplitude into the PID.
"""
from __future__ import annotations

import numpy as np

from .quantize import NODE_BITS, QuantizedDesign

__all__ = ["FixedPointController"]

_I32 = 2 ** 31 - 1
_I64 = 2 ** 63


def _sat32(v: int) -> int:
    return _I32 if v > _I32 else (-_I32 - 1 if v < -_I32 - 1 else v)


def _node_out(acc: int, f: int) -> int:
    """High-word saturation (module doc of :mod:`codegen.quantize`): the accumulator's high word
    clamped to +-2**(NODE_BITS + f - 32), then bits f..f+31."""
    lim = 1 << (NODE_BITS + f - 32)
    h = min(max(acc >> 32, -lim), lim - 1)
    return h * (1 << (32 - f)) + ((acc & 0xFFFFFFFF) >> f)


def _chk(v: int) -> int:
    if not -_I64 <= v < _I64:
        raise OverflowError(f"int64 overflow in the fixed-point model: {v}")
    return v


class FixedPointController:
    """The firmware's controller in Python integers.

    Parameters
    ----------
    qd : QuantizedDesign
        From :func:`codegen.quantize.quantize`.
    """

    def __init__(self, qd: QuantizedDesign):
        self.qd = qd
        self._table = [[(s.b_int[0], s.b_int[1], -s.a_int[1], -s.a_int[2]) for s in e.sections]
                       for e in qd.notch_table]
        self._pid = [(p.kp_int, p.kd_int, p.ki_int, p.dfilt_na1_int, p.ilim_int) for p in qd.pid]
        self.reset()

    # -- API mirroring amb_ctrl_init / _set_notch / _set_speed / _step -------------------
    def reset(self) -> None:
        """Zero state, speed 0 (band 0, no cross gains), notch entry ``default_index``
        (``amb_ctrl_init``)."""
        n = self.qd.n_sections
        self.active = self.pending = self.qd.default_index
        self.kc = self.kc_pending = self.qd.kc_int(0, 0)
        self.kcp = self.kcp_pending = self.qd.kcp_int(0, 0)
        self.speed_rpm = 0
        self.band = 0
        self._z = [[[0, 0] for _ in range(n + 1)] for _ in self.qd.channels]
        self._w1 = [0] * len(self.qd.channels)
        self._integ = [0] * len(self.qd.channels)
        self.last_e = [0] * len(self.qd.channels)   # notch output of the last step (data LSB)
        self.last_u = [0] * len(self.qd.channels)   # PID sum before rounding (2**pid_frac_bits)

    def set_notch(self, index: int) -> int:
        """Request table entry ``index`` from the next step on; 0 ok, 1 out of range (ignored)."""
        if 0 <= index < len(self.qd.notch_table):
            self.pending = int(index)
            return 0
        return 1

    def set_speed(self, speed_rpm: int) -> int:
        """Select the band of ``speed_rpm`` (whole rpm) from the next step on: its notch entry
        and its cross gains at that speed; 0 ok, 1 (``AMB_ERR_RANGE``) outside 0 ..
        ``speed_max_rpm`` (nothing changed)."""
        s = int(speed_rpm)
        if s != speed_rpm or not 0 <= s <= self.qd.speed_max_rpm:
            return 1
        k = self.qd.band_of(s)
        kc, kcp = self.qd.kc_int(k, s), self.qd.kcp_int(k, s)
        idx = self.qd.schedule[k].notch_index
        # the firmware's own guards (never met by a design codegen.quantize made)
        if not 0 <= idx < len(self.qd.notch_table) or \
                any(abs(p[1]) + 2 * abs(kc) > 2 ** 31 - 1 or abs(p[0]) + 2 * abs(kcp) > 2 ** 31 - 1
                    for p in self._pid):
            return 1
        self.pending, self.kc_pending, self.kcp_pending = idx, kc, kcp
        self.speed_rpm, self.band = s, k
        return 0

    def step(self, adc) -> list[int]:
        """One sample of all channels: ADC counts in, DAC counts out (sign applied)."""
        self.active = self.pending
        self.kc, self.kcp = self.kc_pending, self.kcp_pending
        secs = self._table[self.active]
        ew = [self._front(j, int(a), secs) for j, a in enumerate(adc)]
        return [self._output(j, ew) for j in range(len(ew))]

    def run(self, adc_block, trace: bool = False):
        """Steps over ``adc_block[n, n_channels]``; returns ``dac_block[n, n_channels]`` int32.

        With ``trace=True`` returns ``(dac, e, u)``: also the notch output ``e`` (int64, data
        LSB) and the PID sum ``u`` before its final rounding, cross feedback included (float,
        DAC counts, positive controller sign), for comparisons against the float design.
        """
        blk = np.asarray(adc_block)
        out = np.empty(blk.shape, dtype=np.int32)
        if not trace:
            for k, row in enumerate(blk.tolist()):
                out[k] = self.step(row)
            return out
        e = np.empty(blk.shape, dtype=np.int64)
        u = np.empty(blk.shape, dtype=float)
        sc = 2.0 ** -self.qd.pid_frac_bits
        for k, row in enumerate(blk.tolist()):
            out[k] = self.step(row)
            e[k] = self.last_e
            u[k] = [v * sc for v in self.last_u]
        return out, e, u

    # -- one channel's front: notch cascade and derivative node ---------------------------
    def _front(self, j: int, adc: int, secs) -> tuple[int, int]:
        qd = self.qd
        a = min(max(adc, qd.adc_min), qd.adc_max)
        v = a << qd.input_shift
        z = self._z[j]
        f = qd.notch_frac_bits
        half = 1 << (f - 1)                 # rounding: the accumulator is pre-loaded with 2^(f-1)
        for k, (b0, b1, na1, na2) in enumerate(secs):
            hx, hy = z[k], z[k + 1]
            acc = _chk(half + b0 * v + b1 * hx[0] + b0 * hx[1] + na1 * hy[0] + na2 * hy[1])
            y = _node_out(acc, f)
            hx[1] = hx[0]
            hx[0] = v
            v = y
        e = v
        hn = z[-1]
        e1 = hn[0]
        hn[1] = hn[0]
        hn[0] = e
        fw = qd.dfilt_frac_bits
        na1 = self._pid[j][3]
        w = _chk((1 << (fw - 1)) + (e - e1) * (1 << (fw - 1)) + na1 * self._w1[j]) >> fw
        if fw < 32:
            w = _sat32(w)
        self._w1[j] = w
        return e, w

    # -- one channel's output: PID + cross feedback -----------------------------------------
    def _output(self, j: int, ew) -> int:
        qd = self.qd
        kp, kd, ki, _na1, ilim = self._pid[j]
        e, w = ew[j]
        # the other plane's derivative nodes and notch outputs, in antiphase (quantize module doc)
        p, q = (2, 3) if j < 2 else (0, 1)
        sgn = -1 if j in (0, 3) else 1
        cross = sgn * (self.kc * (ew[p][1] - ew[q][1]) + self.kcp * (ew[p][0] - ew[q][0]))
        F = qd.pid_frac_bits
        k_i = F + 32 - qd.int_frac_bits      # the integrator's high word, shifted into frame F
        lim_hi = ilim >> 32
        umax = qd.dac_max
        pd = _chk((1 << (F - 1)) + kp * e + kd * w + cross)
        i_old = self._integ[j]
        i_new = _chk(i_old + ki * e)
        if i_new >> 32 >= lim_hi:
            i_new = ilim
        elif i_new >> 32 < -lim_hi:
            i_new = -ilim
        u = _chk(pd + ((i_new >> 32) << k_i))
        out = u >> F
        if (out > umax and i_new > i_old) or (out < -umax and i_new < i_old):
            i_new = i_old
            u = _chk(pd + ((i_new >> 32) << k_i))
            out = u >> F
        self._integ[j] = i_new
        self.last_e[j] = e
        self.last_u[j] = u - (1 << (F - 1))
        return -(umax if out > umax else (-umax if out < -umax else out))
