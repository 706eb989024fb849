"""``firmware``: render the fixed-point controller (C tables, coefficients, report)."""
from __future__ import annotations

import math

from .cli_basic import add_config_arg
from .synthesis.resolve import load_design_config

DEFAULT_OUT = "firmware/generated"


def register(sub) -> None:
    p = sub.add_parser("firmware", help="generate the fixed-point firmware tables "
                                        "(what `make firmware` runs)")
    add_config_arg(p)
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                   help=f"output directory (default {DEFAULT_OUT})")
    p.set_defaults(func=_firmware)


def schedule_line(qd) -> str:
    """The speed schedule in one line: per band its first whole rpm, notch centre and cross
    shares (rate, angle), and the largest cross gains (kc / kd, kcp / kp at their bands' tops)."""
    bands = " | ".join(f"{b.speed_min_rpm_int} rpm: {b.fc1_hz:g} Hz, cross {b.cross_fraction:g} "
                       f"+ {b.cross_stiffness_per_s:g}/s" for b in qd.schedule)
    parts = []
    for name, gain, ref in (("kc/kd", qd.kc_int, "kd_int"), ("kcp/kp", qd.kcp_int, "kp_int")):
        k = max(abs(getattr(p, ref)) for p in qd.pid)
        top = max(qd.schedule, key=lambda b: abs(gain(b.index, b.speed_max_rpm_int)))
        ratio = abs(gain(top.index, top.speed_max_rpm_int)) / k if k else 0.0
        if ratio:
            parts.append(f"{name} {ratio:.3g} at {top.speed_max_rpm_int} rpm")
    cross = f"largest cross gains {', '.join(parts)}" if parts else "no cross feedback"
    return f"schedule: {len(qd.schedule)} band(s) to {qd.speed_max_rpm} rpm ({bands}); {cross}"


def _firmware(args) -> int:
    from .render import render_firmware
    cfg = load_design_config(args.config)
    qd = render_firmware(cfg, args.out)
    print("\n".join(summary_lines(qd, args.out)))
    return 0


def summary_lines(qd, out: str) -> list[str]:
    """What ``firmware`` prints about a rendered design: the files, the fixed-point formats,
    the notch table's quantization (worst null shift, Hz; shallowest null, dB; largest pole
    radius), the speed schedule (:func:`schedule_line`) and the headroom to node saturation at
    full-scale input (bits, dB)."""
    from .render import GENERATED_FILES
    rep = qd.report
    lines = [f"wrote {', '.join(GENERATED_FILES)} to {out} (config {qd.config_hash})",
             f"formats: input x2^{qd.input_shift}, {qd.n_sections} notch section(s) with "
             f"{qd.notch_frac_bits} fraction bits, PID frame 2^{qd.pid_frac_bits}, integrator "
             f"2^{qd.int_frac_bits}"]
    if qd.n_sections:
        shift = max(abs(r.null_shift_hz) for r in rep)
        depth = max(r.null_depth_db for r in rep)
        lines.append(f"notch table: {len(rep)} entries, fc1 {rep[0].fc1_hz:g}..{rep[-1].fc1_hz:g}"
                     f" Hz, default [{qd.default_index}] {rep[qd.default_index].fc1_hz:g} Hz; "
                     f"worst null shift {shift:.3g} Hz, shallowest null {depth:.1f} dB, largest "
                     f"pole radius {max(r.pole_radius for r in rep):.6f}")
    lines.append(schedule_line(qd))
    head = min(r.headroom_bits for r in rep)
    l1 = max(r.l1_gain for r in rep)
    lines.append(f"largest internal gain (l1) {l1:.4g}, headroom {head:.2f} bits "
                 f"({20 * math.log10(2.0) * head:.1f} dB) at full-scale input")
    return lines
