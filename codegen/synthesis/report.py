"""The synthesis report (Markdown + PNG): the paper's design beside the synthesized one.

Renders what :mod:`codegen.synthesis.assess`, :mod:`codegen.synthesis.optimize` and
:mod:`codegen.synthesis.board` computed; nothing is computed here but plot coordinates.

* ``campbell.png``: the nominal loop's mode frequencies vs speed with the 1X line, coloured by
  damping ratio (forward whirl up-triangles, backward down-triangles);
* ``damping.png``: the least damping ratio vs speed, nominal model and each uncertainty corner;
* ``sensitivity.png``: the largest sensitivity peak of each channel vs speed (nominal, the full
  4x4 loop) and over the uncertainty set, with the ISO 14839-3 zones;
* ``report.md``: the goal, what was reached and what binds, each channel's loop margins, the
  board requirements, the schedule.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from .. import plots  # noqa: E402
from ..config import config_hash  # noqa: E402
from .assess import GOAL_ZONES, Assessment  # noqa: E402

__all__ = ["render_report", "campbell_figure", "damping_figure", "sensitivity_figure"]

ZONE_COLOURS = ("tab:green", "gold", "tab:orange", "tab:red")
CAMPBELL_ZETA_MAX = 0.3          # the Campbell diagram shows the modes damped less than this
CAMPBELL_F_MAX_ENV = 1.6         # ... up to this x the free-free ENV frequency


def campbell_figure(assessments: list[Assessment], path: Path) -> Path:
    fig, axes = plt.subplots(1, len(assessments), figsize=(6.5 * len(assessments), 5.2),
                             squeeze=False, sharey=True)
    norm = Normalize(vmin=-0.02, vmax=CAMPBELL_ZETA_MAX)
    cmap = plt.get_cmap("RdYlGn")
    sc = None
    r = assessments[0].config.rotor
    f_env = math.sqrt(r.kk_Nm_per_rad * (1 / r.J1e_kgm2 + 1 / r.J2e_kgm2)) / (2 * math.pi)
    fmax = CAMPBELL_F_MAX_ENV * f_env
    for ax, a in zip(axes[0], assessments):
        top = float(a.speeds_rpm[-1])
        for cp in a.campbell:
            for sense, marker in ((1, "^"), (-1, "v"), (0, "o")):
                m = (cp.whirl == sense) & (cp.zeta < CAMPBELL_ZETA_MAX) & (cp.freq_hz <= fmax)
                if m.any():
                    sc = ax.scatter(np.full(m.sum(), cp.speed_rpm), cp.freq_hz[m],
                                    c=np.clip(cp.zeta[m], -0.02, 0.2), cmap=cmap, norm=norm,
                                    marker=marker, s=14, edgecolors="none")
            unstable = (cp.zeta < 0) & (cp.freq_hz <= fmax)
            if unstable.any():
                ax.scatter(np.full(unstable.sum(), cp.speed_rpm), cp.freq_hz[unstable],
                           facecolors="none", edgecolors="k", s=40, lw=0.8)
        v = np.array([0.0, top])
        ax.plot(v, v / 60.0, "k--", lw=1, label="1X (rotor speed)")
        ax.set_xlim(0, top)
        ax.set_title(f"{a.label}: nominal model")
        ax.set_xlabel("rotor speed (rpm)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[0, 0].set_ylabel("mode frequency (Hz)")
    axes[0, 0].set_ylim(0, min(fmax, 0.5 * assessments[0].config.controller.fs_hz))
    cb = fig.colorbar(sc, ax=list(axes[0]), fraction=0.03, pad=0.02)
    cb.set_label(f"damping ratio (clipped below -0.02; circled: unstable)")
    fig.suptitle(f"Campbell diagram: closed-loop modes with damping below {CAMPBELL_ZETA_MAX:g} vs "
                 f"speed (\u25b2 forward, \u25bc backward whirl)")
    return plots.save(fig, path)


def damping_figure(assessments: list[Assessment], path: Path) -> Path:
    fig, axes = plt.subplots(1, len(assessments), figsize=(6.5 * len(assessments), 4.8),
                             squeeze=False, sharey=True)
    lo = min(float(np.nanmin(a.zeta_min)) for a in assessments)
    hi = max(float(np.nanmax(a.zeta_min)) for a in assessments)
    for ax, a in zip(axes[0], assessments):
        cmap = plt.get_cmap("tab10")
        for i, c in enumerate(a.corners):
            ax.plot(a.speeds_rpm, a.zeta_min[i], "-" if c.nominal else ":",
                    lw=2.2 if c.nominal else 1.0, color="k" if c.nominal else cmap(i % 10),
                    label=c.name)
        ax.axhspan(min(lo * 1.1, -1e-4), 0.0, color="tab:red", alpha=0.1, lw=0,
                   label="unstable")
        ax.axhline(0.0, color="tab:red", lw=0.8)
        ax.set_title(f"{a.label}")
        ax.set_xlabel("rotor speed (rpm)")
        ax.set_ylim(min(lo * 1.1, -1e-4), hi * 1.1)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("least damping ratio of any mode")
    axes[0, -1].legend(fontsize=7, loc="best")
    fig.suptitle("Least modal damping vs speed: nominal model (black) and every corner of the "
                 "uncertainty set")
    return plots.save(fig, path)


def sensitivity_figure(assessments: list[Assessment], path: Path) -> Path:
    fig, axes = plt.subplots(1, len(assessments), figsize=(6.5 * len(assessments), 4.8),
                             squeeze=False, sharey=True)
    top = max(max(float(a.peak.max()), float(a.peak_channels.max())) for a in assessments)
    ymax = min(max(6.0, top * 1.2), 1000.0)
    styles = (("-", "tab:blue"), ("--", "tab:orange"), ("-.", "tab:green"), (":", "tab:purple"))
    for ax, a in zip(axes[0], assessments):
        edges = [1.0] + [z for z, _ in GOAL_ZONES] + [ymax]
        for (y0, y1), col, name in zip(zip(edges[:-1], edges[1:]), ZONE_COLOURS, "ABCD"):
            ax.axhspan(y0, y1, color=col, alpha=0.12, lw=0)
            ax.text(a.speeds_rpm[-1], math.sqrt(y0 * min(y1, ymax)), f"zone {name} ",
                    ha="right", va="center", fontsize=8)
        for j, (ls, col) in enumerate(styles):
            ax.plot(a.speeds_rpm, np.minimum(a.peak_channels[j], ymax), ls, color=col, lw=1.4,
                    label=f"{('xa', 'xb', 'ya', 'yb')[j]}, nominal (4x4 loop)")
        ax.plot(a.speeds_rpm, np.minimum(a.peak.max(axis=0), ymax), "k.", ms=5,
                label="worst over the uncertainty set")
        ax.set_title(a.label)
        ax.set_xlabel("rotor speed (rpm)")
        ax.set_yscale("log")
        ax.set_ylim(1.0, ymax)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("sensitivity peak  max |S_jj|")
    axes[0, -1].legend(fontsize=7, loc="upper left")
    fig.suptitle("ISO 14839-3 sensitivity peak per channel vs speed (the four channels coincide "
                 "by symmetry)")
    return plots.save(fig, path)


def _fmt_speed(a: Assessment, i: int) -> str:
    return f"{a.speeds_rpm[i]:.0f} rpm"


def _summary_rows(a: Assessment) -> list[str]:
    s = a.config.synthesis
    kz = np.unravel_index(np.argmin(a.zeta_min), a.zeta_min.shape)
    kpn = int(np.argmax(a.peak[0]))
    kpu = np.unravel_index(np.argmax(a.peak), a.peak.shape)
    g = a.goal()
    yes = {True: "met", False: "**not met**"}
    return [
        f"| nominal peak (goal < {s.peak_nominal_max:g}, zone A) | {a.peak_nominal:.2f} at "
        f"{_fmt_speed(a, kpn)} ({a.peak_hz[0, kpn]:.1f} Hz) | {yes[g['nominal_zone_A']]} |",
        f"| worst peak over the uncertainty set (goal < {s.peak_uncertain_max:g}, zone B) | "
        f"{a.peak_uncertain:.2f} at {_fmt_speed(a, kpu[1])}, {a.corners[kpu[0]].name} "
        f"({a.peak_hz[kpu]:.1f} Hz) | {yes[g['uncertain_zone_B']]} |",
        f"| least damping anywhere (goal > 0) | {a.zeta_worst:+.4f} at {_fmt_speed(a, kz[1])}, "
        f"{a.corners[kz[0]].name} ({a.zeta_hz[kz]:.1f} Hz mode) | {yes[g['all_damped']]} |",
    ]


def render_report(out_dir: Path, paper: Assessment, synth: Assessment, result=None,
                  board=None, variants=None) -> Path:
    """Write the figures and ``report.md`` into ``out_dir`` (an existing directory)."""
    out = Path(out_dir)
    both = [paper, synth]
    campbell_figure(both, out / "campbell.png")
    damping_figure(both, out / "damping.png")
    sensitivity_figure(both, out / "sensitivity.png")
    cfg = synth.config
    L = []
    P = L.append
    P("# Synthesis: a controller for the whole speed range and the model's uncertainty\n")
    P(f"Design config `{config_hash(cfg)}` (model hash `{cfg.design.model_hash or '-'}`), "
      f"speed grid 0 .. {synth.speeds_rpm[-1]:.0f} rpm in {len(synth.speeds_rpm)} points "
      f"({cfg.synthesis.speed_factor:g} x rotor.max_speed_rpm), {len(synth.corners)} models: "
      f"the nominal one and kk x(1 +- {cfg.uncertainty.kk_rel:g}), kv x "
      f"{cfg.uncertainty.kv_factor_min:g} .. {cfg.uncertainty.kv_factor_max:g}, with the "
      f"config's `[effects]`.\n")
    P("## The goal, the paper's design and the synthesized one\n")
    for a in both:
        P(f"**{a.label}**\n")
        P("| quantity | value | goal |\n|---|---|---|")
        L.extend(_summary_rows(a))
        P("")
    P(f"**Control gain** of {synth.label} over {paper.label}, on this model: nominal peak "
      f"{paper.peak_nominal:.2f} -> {synth.peak_nominal:.2f} (x{paper.peak_nominal / synth.peak_nominal:.2f}), "
      f"worst peak over the uncertainty set {paper.peak_uncertain:.2f} -> "
      f"{synth.peak_uncertain:.2f}, least damping {paper.zeta_worst:+.4f} -> "
      f"{synth.zeta_worst:+.4f}.\n")
    if result is not None:
        P(f"Synthesis: score min(m_S, m_zeta) = {result.margins.score:+.3f} (sensitivity "
          f"margin m_S = {result.margins.m_peak:+.3f}, damping margin m_zeta = "
          f"{result.margins.m_zeta:+.3f} in units of the ENV's structural damping); "
          f"{result.n_evaluations} evaluations in {result.time_s:.0f} s; best notch grades "
          f"{result.params.grades} (search scores: "
          + ", ".join(f"{g}: {s:+.3f}" for g, s in sorted(result.grades_scores.items())) + ").\n")
        P(f"**What binds:** {result.binding()}.")
        if result.at_bounds:
            P(" Parameters on a bound of the search: " + "; ".join(result.at_bounds) + ".")
        P("")
    P("## The synthesized controller\n")
    p = cfg.schedule
    n = cfg.notch
    c = cfg.controller
    P(f"Shared by every band: {n.grades} notch grade(s) of eq. 7 with Q = {n.q_factor:.3f}, "
      f"k = {n.feedback_k:.3f} (pole Q = {n.q_factor / (1 - n.feedback_k):.2f}), omega2/omega1 "
      f"= {n.omega2_ratio:.4f}; PID derivative roll-off {c.derivative_filter_hz:.0f} Hz, "
      f"integral corner {c.integral_corner_hz:.3f} Hz.\n")
    P("| band | speeds (rpm) | notch fc1 (Hz) | cross rate share c | cross stiffness g (1/s) |")
    P("|---|---|---|---|---|")
    for k in range(p.n_bands):
        P(f"| {k} | {p.band_edges_rpm[k]:.0f} - {p.band_edges_rpm[k + 1]:.0f} | "
          f"{n.fc1_hz + p.fc1_offset_hz[k]:g} | {p.cross_fraction[k]:.3f} | "
          f"{p.cross_stiffness_per_s[k]:.2f} |")
    P("")
    P("## Figures\n")
    P("![Campbell diagram](campbell.png)\n")
    P("![least damping](damping.png)\n")
    P("![sensitivity peaks](sensitivity.png)\n")
    P("## Loop margins per channel (nominal model, loop broken at one channel's command)\n")
    for a in both:
        P(f"**{a.label}**\n")
        P("| speed (rpm) | channel | peak | disk margin | disk gain range | disk phase (deg) | "
          "gain margin (lower, upper) | phase margin (deg) |")
        P("|---|---|---|---|---|---|---|---|")
        for m in a.margins:
            gm_hi = "inf" if math.isinf(m.gain_margin[1]) else f"{m.gain_margin[1]:.2f}"
            dg_hi = "inf" if math.isinf(m.disk_gain_margin[1]) else f"{m.disk_gain_margin[1]:.2f}"
            P(f"| {m.speed_rpm:.0f} | {m.channel} | {m.peak:.2f} | {m.disk_margin:.3f} | "
              f"{m.disk_gain_margin[0]:.2f} - {dg_hi} | {m.disk_phase_margin_deg:.1f} | "
              f"{m.gain_margin[0]:.2f}, {gm_hi} | {m.phase_margin_deg:.1f} |")
        P("")
    if variants:
        P("## What each part of the structure buys (the design with one part removed)\n")
        P("Same grid, same goal, not re-optimized (codegen.synthesis.variants).\n")
        P("| variant | nominal peak | worst peak | least damping | score |")
        P("|---|---|---|---|---|")
        for v in variants:
            P(f"| {v.name} | {v.peak_nominal:.2f} | {v.peak_uncertain:.2f} | "
              f"{v.zeta_min:+.4f} | {v.score:+.3f} |")
        P("")
    if board is not None:
        P("## What the board must deliver (the synthesized design re-discretized)\n")
        if board.goal_met_at_board:
            P(f"- Sample rate: the goal holds down to **{board.min_fs_hz:.0f} Hz** (to "
              f"{board.fs_tol_hz:.0f} Hz; the board runs {board.fs_hz:.0f} Hz; below "
              f"{board.fs_floor_hz:.0f} Hz the design is not representable).")
            P(f"- Latency: on top of the board's {board.compute_delay_samples} sample(s) of "
              f"compute delay, the goal holds with up to **{1e6 * board.max_extra_delay_s:.1f} "
              f"us** of extra loop delay (to {1e6 * board.delay_tol_s:.0f} us).")
        else:
            P("- The design does not meet the goal on the board as configured: no requirement "
              "can be stated.")
        P("")
    P("## Notes\n")
    P("- The sensitivity peak is taken over the whole frequency range, from 1 Hz: at speed the "
      "backward precession (a few Hz) is the lightly damped mode of a decentralized PID, and a "
      "sweep that starts at 10 Hz does not see it.")
    P("- Numbers from two computations: the table's peaks and damping come from the modal "
      "evaluator the synthesis optimizes on (codegen.synthesis.evaluate); the figure's "
      "per-channel curves and the margins from the full 4x4 sampled-data loop. Their agreement "
      "is tested (tests/test_synthesis_*.py).")
    text = "\n".join(L) + "\n"
    (out / "report.md").write_text(text, encoding="utf-8")
    return out / "report.md"
