"""Fixed-point formats of the firmware, chosen from the discrete design, with a report.

The fixed-point contract (the same text is in ``firmware/runtime/amb_ctrl.h``)
------------------------------------------------------------------------------
* **Rounding** ``rround(v, f)``: round half up of ``v / 2**f``, i.e. ``floor((v + 2**(f-1)) /
  2**f)``. In C the accumulator is *pre-loaded* with ``2**(f-1)`` and the products are added to
  it, so the rounding costs one constant and the floor is one arithmetic right shift (where the
  compiler defines ``>>`` of negatives so: GCC, Clang, ...; else a ``uint64`` computation with a
  ``2**63`` bias, no shift of a negative value; both paths are tested bit-exact).
* **Node saturation** ``satn``: every notch section output (and so the PID input ``e``) is
  saturated to the node range ``[-2**NODE_BITS, 2**NODE_BITS - 1]``, ``NODE_BITS = 30``.
  ``input_shift`` is the largest shift for which every internal node stays within
  ``NODE_LIMIT = 2**30`` for any full-scale input: ``L1 * 2**(adc_bits-1) * 2**input_shift <=
  2**30``, ``L1`` the largest l1 norm (sum of |impulse response|) from the input to a node over
  the whole notch table (the report's headroom is what is left; ``amb-codesign firmware``
  prints it). A notch switch has no l1 bound (a switched filter): its transient is saturated.
* **Notch sections.** Direct form 1, ``y = satn(rround(b0 x + b1 x1 + b0 x2 - a1 y1 - a2 y2,
  f))``, products ``int32 x int32`` summed in ``int64``. One format ``f = notch_frac_bits`` for
  the whole table (switching entries never changes the scaling; the shift is a compile-time
  constant on the board): the largest ``f <= 30`` for which every coefficient fits in int32 and
  every section's ``2|b0| + |b1| + |a1| + |a2| < 2**32 / 2**f`` so that ``|acc| < 2**63`` for
  *any* int32 data (no overflow is possible, not merely unlikely). ``b0`` is quantized once
  and used for ``b2`` (the zeros stay exactly on the unit circle). The saturation test looks at
  the accumulator's high word only (``y`` is in range iff ``acc`` is in ``[-2**(30+f),
  2**(30+f))``).
* **PID.** ``e`` is the notch output, ``e1`` its previous sample, both in the node range, so
  ``e - e1`` fits in int32.
  Derivative filter on the half difference, pole in ``fw = dfilt_frac_bits`` fraction bits (32
  when ``|d_a1| < 1/2``, else 31): ``w = rround((e - e1) 2**(fw-1) - d_a1 w1 2**fw, fw)``, i.e.
  ``w[n] = (e - e1)/2 - d_a1 w[n-1]`` (``kd`` carries the factor 2). With ``fw = 32`` ``w`` is
  the high word of the accumulator and needs no saturation: ``|(e - e1) 2**31| <= 2**62 -
  2**31`` and ``|na1 w1| < 2**62`` (``|na1| < 2**31``), so ``|acc| < 2**63`` and its high word
  is an int32 (proved, not tested). With ``fw = 31`` ``w`` is saturated to int32.
  P and D: ``kp e + kd w`` (frame ``2**pid_frac_bits = 2**F`` per DAC count, ``F >= 32``);
  integrator: its own wide int64 state ``I`` in frame ``2**int_frac_bits = 2**FI`` per DAC
  count (``F + 2 <= FI <= F + 32``), ``I' = clamp(I + ki e, +-ilim)`` with ``ilim`` a multiple of
  ``2**32`` (so the clamp looks at the high word only: ``ilim_hi = ilim / 2**32``);
  ``u = kp e + kd w + floor(I' / 2**32) 2**(F + 32 - FI)`` (the integrator enters through its
  high word, truncated to ``2**(32 - FI)`` DAC counts, times the int32 ``i_scale = 2**(F + 32 -
  FI)``: one more multiply-accumulate), ``out = rround(u, F)``: the high word of
  the pre-loaded accumulator shifted by ``F - 32``. Anti-windup: if ``out`` exceeds
  ``+-dac_max`` and ``I'`` moved further in that direction, ``I'`` is discarded (I held) and
  ``out`` recomputed with ``I``. ``out`` is saturated to ``+-dac_max = 2**(dac_bits-1) - 1`` and
  ``dac = -out`` (the firmware applies the feedback sign: positive displacement, negative
  command).

Bounds that make every int64 sum safe are checked here (kp, kd int32, ki < 2**30, ``ilim <=
2**62``, ``F <= 60``);
a design that does not fit is refused with :class:`codegen.errors.InputError` naming the table
entry and the reason.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from . import __version__
from .config import config_hash
from .discretize import Biquad, DiscreteDesign
from .errors import InputError

__all__ = ["QSection", "QEntry", "QPid", "EntryReport", "QuantizedDesign", "quantize",
           "quantize_coefficient", "rround", "NOTCH_FRAC_MAX", "NOTCH_FRAC_MIN", "DFILT_FRAC_BITS",
           "NODE_LIMIT", "NODE_BITS", "NODE_MIN", "NODE_MAX"]

NOTCH_FRAC_MAX = 30          # Q2.30 at best
NOTCH_FRAC_MIN = 20          # below this the null moves by more than ~0.1 Hz: refuse
DFILT_FRAC_BITS = 32         # derivative-filter pole (31 when |d_a1| >= 1/2)
NODE_BITS = 30               # node range [-2**30, 2**30 - 1]: e - e1 fits in int32
NODE_MIN = -(2 ** NODE_BITS)
NODE_MAX = 2 ** NODE_BITS - 1
NODE_LIMIT = 2 ** NODE_BITS  # every internal node stays in range for any full-scale input
INT32_MAX = 2 ** 31 - 1
GAIN_LIMIT = 2 ** 30 - 1     # integral gain: |ki e| < 2**60
PD_GAIN_LIMIT = 2 ** 31 - 1  # kp, kd: any int32 (|kd w| <= 2**62, |kp e| <= 2**61, see quantize)
PID_FRAC_MAX = 60            # rounding pre-load 2**(F-1) <= 2**59
ILIM_LIMIT = 2 ** 62         # integrator clamp in its frame: |I + ki e| <= 2**62 + 2**60


def rround(v: int, f: int) -> int:
    """Round half up of ``v / 2**f`` (``f >= 1``): ``floor((v + 2**(f-1)) / 2**f)``, on Python
    integers (the C pre-loads its accumulator with ``2**(f-1)`` and shifts)."""
    return (v + (1 << (f - 1))) >> f


def quantize_coefficient(c: float, f: int) -> int:
    """``c * 2**f`` rounded half away from zero (explicitly; Python's round() is half-even)."""
    x = c * 2.0 ** f                       # exact: scaling by a power of two
    r = math.floor(abs(x) + 0.5)
    return int(r) if x >= 0 else -int(r)


@dataclass(frozen=True)
class QSection:
    """One notch section: designed floats and the integers the firmware uses
    (``b_int / 2**frac_bits``, ``a_int / 2**frac_bits``; ``a_int[0]`` is ``2**frac_bits``)."""
    b: tuple[float, float, float]
    a: tuple[float, float, float]
    b_int: tuple[int, int, int]
    a_int: tuple[int, int, int]
    frac_bits: int


@dataclass(frozen=True)
class QEntry:
    index: int
    fc1_hz: float
    sections: tuple[QSection, ...]


@dataclass(frozen=True)
class EntryReport:
    """Quantization report of one table entry.

    null_hz: realized null of the quantized sections (Hz); null_shift_hz = null_hz - fc1_hz;
    null_depth_db: |H_q| of the quantized cascade at fc1 (dB; the float design has -inf);
    pole_radius: largest |pole| of the quantized sections; l1_gain: largest l1 norm from the
    input to an internal node; headroom_bits: log2(2**NODE_BITS / (l1_gain * full-scale
    input)), the margin to the node saturation.
    """
    index: int
    fc1_hz: float
    null_hz: float
    null_shift_hz: float
    null_depth_db: float
    pole_radius: float
    l1_gain: float
    headroom_bits: float


@dataclass(frozen=True)
class QPid:
    """One channel's PID in integers (see the module doc); the *_cpe floats are the designed
    gains in DAC counts per internal data LSB, before rounding."""
    kp_int: int
    kd_int: int
    ki_int: int
    dfilt_na1_int: int          # -d_a1 * 2**dfilt_frac_bits
    ilim_int: int               # integrator clamp, frame 2**int_frac_bits, a multiple of 2**32
    kp_cpe: float
    kd_cpe: float
    ki_cpe: float


@dataclass(frozen=True)
class QuantizedDesign:
    """The frozen, serializable design object the firmware is rendered from."""
    generator_version: str
    config_hash: str
    fs_hz: float
    channels: tuple[str, ...]
    adc_bits: int
    adc_m_per_lsb: float
    dac_bits: int
    dac_A_per_lsb: float
    dac_max: int
    input_shift: int
    n_sections: int
    notch_frac_bits: int
    dfilt_frac_bits: int
    pid_frac_bits: int
    int_frac_bits: int
    default_index: int
    notch_table: tuple[QEntry, ...]
    pid: tuple[QPid, ...]
    report: tuple[EntryReport, ...]

    @property
    def adc_min(self) -> int:
        return -(2 ** (self.adc_bits - 1))

    @property
    def adc_max(self) -> int:
        return 2 ** (self.adc_bits - 1) - 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def coefficients_dict(self) -> dict:
        """``coefficients.json`` (docs/formats.md)."""
        return {"fs_hz": self.fs_hz, "channels": list(self.channels),
                "default_index": self.default_index,
                "notch_table": [{"index": e.index, "fc1_hz": e.fc1_hz,
                                 "sections": [{"b": list(s.b), "a": list(s.a),
                                               "b_int": list(s.b_int), "a_int": list(s.a_int),
                                               "frac_bits": s.frac_bits} for s in e.sections]}
                                for e in self.notch_table]}


def _notch_frac_bits(dd: DiscreteDesign) -> int:
    """Largest f <= 30 for which every section of the table fits (see the module doc)."""
    for f in range(NOTCH_FRAC_MAX, NOTCH_FRAC_MIN - 1, -1):
        ok = True
        for e in dd.notch_table:
            for s in e.sections:
                ints = [quantize_coefficient(c, f) for c in (s.b[0], s.b[1], s.a[1], s.a[2])]
                if max(abs(v) for v in ints) > INT32_MAX or \
                        2 * abs(ints[0]) + sum(abs(v) for v in ints[1:]) >= 2 ** 32:
                    ok = False
                    break
            if not ok:
                break
        if ok:
            return f
    worst = max(dd.notch_table, key=lambda e: max((2 * abs(s.b[0]) + abs(s.b[1]) + abs(s.a[1])
                                                   + abs(s.a[2])) for s in e.sections))
    s = worst.sections[0]
    l1 = 2 * abs(s.b[0]) + abs(s.b[1]) + abs(s.a[1]) + abs(s.a[2])
    raise InputError(f"notch table entry {worst.index} (fc1 = {worst.fc1_hz:g} Hz): coefficient "
                     f"sum 2|b0|+|b1|+|a1|+|a2| = {l1:.4g} needs fewer than {NOTCH_FRAC_MIN} "
                     f"fraction bits to keep the 64-bit accumulator from overflowing: not "
                     f"representable (allowed: the sum below {2 ** (32 - NOTCH_FRAC_MIN):g})")


def _quantize_section(s: Biquad, f: int, where: str) -> QSection:
    if s.b[2] != s.b[0]:
        raise InputError(f"{where}: b2 != b0 ({s.b[2]!r} vs {s.b[0]!r}); the firmware stores b0 "
                         f"once for both (symmetric notch numerator)")
    b0 = quantize_coefficient(s.b[0], f)
    b1 = quantize_coefficient(s.b[1], f)
    a1 = quantize_coefficient(s.a[1], f)
    a2 = quantize_coefficient(s.a[2], f)
    return QSection(tuple(float(v) for v in s.b), tuple(float(v) for v in s.a),
                    (b0, b1, b0), (1 << f, a1, a2), f)


def _sec_float(q: QSection) -> tuple[np.ndarray, np.ndarray]:
    sc = 2.0 ** -q.frac_bits
    return np.array(q.b_int, float) * sc, np.array(q.a_int, float) * sc


def _pole_radius(q: QSection) -> float:
    _, a = _sec_float(q)
    return float(np.max(np.abs(np.roots(a))))


def _impulse_len(radius: float) -> int:
    if radius <= 0.0:
        return 64
    return int(min(2 ** 20, max(64, math.ceil(math.log(1e-14) / math.log(radius)) + 16)))


def _node_l1(sections: tuple[QSection, ...], dfilt_a1: float) -> tuple[float, list[float]]:
    """l1 norms from the input to each section output and to the derivative-filter node."""
    r = max([_pole_radius(q) for q in sections] + [abs(dfilt_a1)])
    n = _impulse_len(r)
    h = np.zeros(n)
    h[0] = 1.0
    norms = []
    for q in sections:
        b, a = _sec_float(q)
        h = signal.lfilter(b, a, h)
        norms.append(float(np.sum(np.abs(h))))
    w = signal.lfilter([1.0, -1.0], [1.0, dfilt_a1], h)
    norms.append(float(np.sum(np.abs(w))))
    return max(norms + [1.0]), norms


def _null_report(e_index: int, fc1_hz: float, secs: tuple[QSection, ...], fs_hz: float
                 ) -> tuple[float, float]:
    if not secs:
        return math.nan, 0.0
    nulls = []
    for q in secs:
        b0, b1 = q.b_int[0], q.b_int[1]
        c = -b1 / (2.0 * b0)
        if abs(c) > 1.0:
            raise InputError(f"notch table entry {e_index} (fc1 = {fc1_hz:g} Hz): quantized zeros "
                             f"left the unit circle (|b1| > 2|b0|): not representable")
        nulls.append(math.acos(c) * fs_hz / (2 * math.pi))
    w = 2 * math.pi * fc1_hz / fs_hz
    z1 = complex(math.cos(w), -math.sin(w))
    mag = 1.0
    for q in secs:
        b, a = _sec_float(q)
        # on |z| = 1 the symmetric numerator is z^-1 (2 b0 cos w + b1): no cancellation
        num = abs(2.0 * b[0] * math.cos(w) + b[1])
        mag *= num / abs(a[0] + a[1] * z1 + a[2] * z1 * z1)
    depth = 20.0 * math.log10(mag) if mag > 0 else -math.inf
    return max(nulls, key=lambda v: abs(v - fc1_hz)), depth


def quantize(dd: DiscreteDesign) -> QuantizedDesign:
    """Choose the fixed-point formats, quantize the table and PID, and report.

    Parameters
    ----------
    dd : DiscreteDesign
        From :func:`codegen.discretize.discretize`.

    Returns
    -------
    QuantizedDesign

    Raises
    ------
    InputError
        A table entry or a PID gain that cannot be represented (pole on/outside the unit
        circle, accumulator overflow, no headroom), naming the entry and why.
    """
    cfg = dd.config
    c = cfg.controller
    fs = dd.fs_hz
    nsec = len(dd.notch_table[0].sections)
    f = _notch_frac_bits(dd) if nsec else NOTCH_FRAC_MAX

    table = []
    for e in dd.notch_table:
        where = f"notch table entry {e.index} (fc1 = {e.fc1_hz:g} Hz)"
        secs = tuple(_quantize_section(s, f, where) for s in e.sections)
        for q in secs:
            one, a1, a2 = q.a_int
            r = _pole_radius(q)
            # exact (integer) stability triangle: |a2| < 1 and |a1| < 1 + a2
            if not (abs(a2) < one and abs(a1) < one + a2) or not r < 1.0:
                raise InputError(f"{where}: quantized pole radius {max(r, 1.0):.9f} >= 1 (pole on or outside "
                                 f"the unit circle): not representable; allowed: radius < 1")
        table.append(QEntry(e.index, float(e.fc1_hz), secs))

    # derivative-filter pole, identical in every channel for a symmetric design but kept per channel
    d_a1s = [ch.pid.d_a1 for ch in dd.channels]
    for ch in dd.channels:
        if not abs(ch.pid.d_a1) < 1.0 - 2.0 ** -31:
            raise InputError(f"channel {ch.name}: derivative filter pole d_a1 = {ch.pid.d_a1:g} must "
                             f"satisfy |d_a1| < 1 (controller.derivative_filter_hz below Nyquist)")
    # Q0.32 pole (w is the accumulator's high word, no saturation) when every pole fits
    fw = DFILT_FRAC_BITS if all(abs(quantize_coefficient(-a, DFILT_FRAC_BITS)) < 2 ** 31
                                for a in d_a1s) else DFILT_FRAC_BITS - 1
    l1s = [max(_node_l1(q.sections, a)[0] for a in sorted(set(d_a1s))) for q in table]
    l1_max = max(l1s)
    x_fs = float(-c.adc_min)           # full-scale input magnitude, ADC counts
    s_shift = math.floor(math.log2(NODE_LIMIT / (l1_max * x_fs)))
    if s_shift < 0:
        worst = table[int(np.argmax(l1s))]
        raise InputError(f"controller.adc_bits = {c.adc_bits}: with the largest internal gain "
                         f"l1 = {l1_max:.4g} (notch table entry {worst.index}, fc1 = "
                         f"{worst.fc1_hz:g} Hz) a full-scale input overflows the 32-bit data "
                         f"format; allowed: adc_bits <= {c.adc_bits + s_shift}")
    # guard against a floor() landing one step high from rounding in log2
    while s_shift > 0 and l1_max * x_fs * 2.0 ** s_shift > NODE_LIMIT:
        s_shift -= 1

    dac_max = c.dac_max
    to_counts = c.adc_m_per_lsb / c.dac_A_per_lsb / 2.0 ** s_shift
    gains = [(ch.pid.kp_A_per_m * to_counts, 2.0 * ch.pid.d_b_A_per_m * to_counts,
              ch.pid.ki_ts_A_per_m * to_counts, ch.pid.integrator_limit_A / c.dac_A_per_lsb)
             for ch in dd.channels]
    big = max(max(abs(g[0]), abs(g[1])) for g in gains)
    ilim_max = max(g[3] for g in gains)
    # |u| <= |kd w| + |kp e| + |I 2**(F-FI)| + 2**(F-1) <= 2**62 + 2**61 + 2**60 + 2**59 < 2**63
    F = min(PID_FRAC_MAX, math.floor(math.log2(PD_GAIN_LIMIT / big)) if big > 0 else PID_FRAC_MAX,
            math.floor(math.log2(ILIM_LIMIT / ilim_max)))
    while F > 1 and (big * 2.0 ** F > PD_GAIN_LIMIT or ilim_max * 2.0 ** F > ILIM_LIMIT):
        F -= 1
    if F < 32:
        raise InputError(f"PID gains (largest {big:.4g} DAC counts per data LSB) or "
                         f"controller.integrator_limit_A leave {F} < 32 fraction bits in the "
                         f"64-bit PID frame (the output is the accumulator's high word): not "
                         f"representable; allowed: gains below {PD_GAIN_LIMIT / 2.0 ** 32:.3g} "
                         f"counts per LSB")
    ki_max = max(abs(g[2]) for g in gains)
    FI = F
    if ki_max > 0:
        FI = min(62, math.floor(math.log2(GAIN_LIMIT / ki_max)),
                 math.floor(math.log2(ILIM_LIMIT / ilim_max)))
        while FI > F and (ki_max * 2.0 ** FI > GAIN_LIMIT or ilim_max * 2.0 ** FI > ILIM_LIMIT):
            FI -= 1
        FI = max(FI, F)
    FI = min(FI, F + 32)        # the integrator's high word enters the PID frame shifted left
    if FI < F + 2:              # ... by 2**(F + 32 - FI), an int32 multiplier (one SMLAL)
        F = FI - 2
        if F < 32:
            raise InputError(f"controller.integral_corner_hz: the integral gain (largest "
                             f"{ki_max:.4g} DAC counts per data LSB per sample) leaves the "
                             f"integrator frame 2^{FI} less than 2^34: not representable")
    pids = []
    for ch, (kp, kd, ki, il) in zip(dd.channels, gains):
        pids.append(QPid(quantize_coefficient(kp, F), quantize_coefficient(kd, F),
                         quantize_coefficient(ki, FI),
                         quantize_coefficient(-ch.pid.d_a1, fw),
                         min(ILIM_LIMIT >> 32, quantize_coefficient(il, FI - 32)) << 32,
                         kp, kd, ki))
        p = pids[-1]
        if max(abs(p.kp_int), abs(p.kd_int)) > PD_GAIN_LIMIT or abs(p.ki_int) > GAIN_LIMIT:
            raise InputError(f"channel {ch.name}: a PID gain overflows its limit (kp, kd int32, "
                             f"ki below 2^30)")

    reports = []
    for q, l1 in zip(table, l1s):
        null_hz, depth = _null_report(q.index, q.fc1_hz, q.sections, fs)
        radius = max([_pole_radius(s) for s in q.sections] + [0.0])
        reports.append(EntryReport(q.index, q.fc1_hz, null_hz, null_hz - q.fc1_hz, depth, radius,
                                   l1, math.log2(2.0 ** NODE_BITS / (l1 * x_fs * 2.0 ** s_shift))))

    return QuantizedDesign(
        generator_version=__version__, config_hash=config_hash(cfg), fs_hz=float(fs),
        channels=tuple(ch.name for ch in dd.channels), adc_bits=c.adc_bits,
        adc_m_per_lsb=c.adc_m_per_lsb, dac_bits=c.dac_bits, dac_A_per_lsb=c.dac_A_per_lsb,
        dac_max=dac_max, input_shift=s_shift, n_sections=nsec, notch_frac_bits=f,
        dfilt_frac_bits=fw, pid_frac_bits=F, int_frac_bits=FI,
        default_index=dd.default_index, notch_table=tuple(table), pid=tuple(pids),
        report=tuple(reports))
