"""The analysis report: the paper's evaluation, figures and Table 1 reproduced on this loop.

:func:`build_report` computes everything from a config (nothing here is a stored result),
writes the PNG figures, ``report.md``, ``table1.md`` and the calibrated config
``calibrated.toml`` into a folder (atomically).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import analysis as an
from . import plots
from .config import Config, config_hash, to_toml
from .fileio import atomic_dir, write_text_atomic

__all__ = ["build_report", "table1_rows", "whirl_variants", "PAPER_TABLE1"]

TWO_PI = 2.0 * math.pi
TABLE1_FC1 = (1040.0, 1090.0, 1140.0, 1190.0)
PAPER_TABLE1 = {   # the paper's Table 1 (fc1: flag branch, f1 tendency, ENV stability)
    1190.0: ("branch 4", "f1 < fp1, downward", "unstable"),
    1140.0: ("branch 4", "f1 < fp1, downward", "stable below 8400 rpm"),
    1090.0: ("branch 4 -> 2 at 15000 rpm", "downward -> upward", "stable over the whole range"),
    1040.0: ("branch 2", "f1 > fp1, upward", "stable below 19500 rpm"),
}
MEASURED = {"f_p1_hz": 1140.0, "band_hz": (1046.0, 1120.0), "notched_1095_hz": 1119.0,
            "notched_1095_10krpm_hz": 1076.0}
PAPER_KK, PAPER_KV = 540000.0, 0.8


@dataclass(frozen=True)
class Grids:
    speed_step_rpm: float = 1200.0
    fig11_step_rpm: float = 2400.0
    fc1_step_hz: float = 10.0
    n_kv: int = 41
    n_kk: int = 50
    whirl_step_rpm: float = 1200.0

    @staticmethod
    def quick() -> "Grids":
        return Grids(2400.0, 4800.0, 20.0, 11, 15, 4800.0)


# --------------------------------------------------------------------------- helpers

def _f(s: complex) -> float:
    return abs(s.imag) / TWO_PI


def _z(s: complex) -> float:
    return -s.real / abs(s) if abs(s) > 0 else 1.0


def _fmt_range(r: tuple[float, float], top: float) -> str:
    lo, hi = r
    if math.isnan(lo):
        return "unstable at standstill"
    if hi >= top:
        return f"0 - {top:.0f} rpm (whole range)"
    return f"0 - {hi:.0f} rpm"


def branch_history(cfg: Config, fc1: float, speeds: np.ndarray, sampled: bool = True):
    """Track the ENV family over speed and name its branches.

    Branch names: ``F<k>``/``B<k>`` for forward/backward whirl, k the rank (1 = lowest) of the
    branch's frequency at standstill among the family. Returns ``(tracked (n_speed, n_branch),
    names, flag_column per speed, flag Mode per speed)``.
    """
    sw = an.sweep(cfg, [fc1], speeds, sampled=sampled, keep_family=True)
    tr = an.track_branches(sw.family_s[0])
    ref = 1 if len(speeds) > 1 else 0
    names = []
    sign = np.sign(tr[ref].imag)
    f0 = np.abs(tr[0].imag)
    for k in range(tr.shape[1]):
        same = [j for j in range(tr.shape[1]) if sign[j] == sign[k] and not np.isnan(f0[j])]
        rank = 1 + sum(f0[j] < f0[k] for j in same)
        names.append(("F" if sign[k] > 0 else "B") + str(rank))
    flag_col = [int(np.nanargmin(np.abs(tr[j] - sw.flag_s[0, j]))) for j in range(len(speeds))]
    modes = [an.flag_branch(cfg, v, fc1, sampled) for v in speeds]
    return tr, names, flag_col, modes, sw


def table1_rows(cfg: Config, fc1_list=TABLE1_FC1, step_rpm: float = 1200.0,
                sampled: bool = True):
    """The Table 1 equivalent: per fc1 the flag branch (with jumps), f1 tendency, the ENV-stable
    and loop-stable speed ranges."""
    top = cfg.rotor.max_speed_rpm
    speeds = an.speed_grid(cfg, step_rpm)
    fp1 = an.env_pole(cfg.replace(notch={"grades": 0}), 0.0, sampled=sampled).freq_hz
    rows = []
    for fc1 in fc1_list:
        tr, names, col, modes, sw = branch_history(cfg, fc1, speeds, sampled)
        seq, jumps = [], []
        for j in range(1, len(speeds)):
            lab = f"{names[col[j]]} ({modes[j].kind})"
            if not seq or seq[-1] != lab:
                if seq:
                    jumps.append(speeds[j])
                seq.append(lab)
        env_r = an.stable_speed_range(cfg, fc1, step_rpm=step_rpm, tol_rpm=10.0,
                                      sampled=sampled)
        loop_r = an.stable_speed_range(cfg, fc1, step_rpm=step_rpm, tol_rpm=10.0,
                                       sampled=sampled, criterion="loop")
        f1 = sw.flag_freq_hz[0]
        v_end = env_r[1] if not math.isnan(env_r[1]) else top
        j_end = max(1, int(np.searchsorted(speeds, v_end, side="right")) - 1)
        trend = "upward" if f1[j_end] > f1[0] + 0.5 else (
            "downward" if f1[j_end] < f1[0] - 0.5 else "flat")
        rel = "f1 > fp1" if f1[min(j_end, len(f1) - 1)] > fp1 else "f1 < fp1"
        flag_txt = " -> ".join(s if k == 0 else f"{s} from {jumps[k - 1]:.0f} rpm"
                               for k, s in enumerate(seq))
        rows.append(dict(fc1=fc1, rel_fp1=("<" if fc1 < fp1 else ">") + " fp1", flag=flag_txt,
                         f1_0=f1[0], f1_end=f1[j_end], v_end=speeds[j_end], trend=trend,
                         rel=rel, env_range=env_r, loop_range=loop_r, fp1=fp1,
                         worst_zeta=float(sw.flag_damping[0].min()), tracked=tr, names=names,
                         flag_col=col, speeds=speeds, flag_s=sw.flag_s[0]))
    return rows


def whirl_variants(cfg: Config, step_rpm: float = 1200.0):
    """Rigid-body whirl onset speeds for the board as configured and for candidate fixes."""
    c = cfg.controller
    variants = [
        ("board as configured", cfg),
        ("no notch (notch.grades = 0)", cfg.replace(notch={"grades": 0})),
        ("compute_delay_samples = 0", cfg.replace(controller={"compute_delay_samples": 0})),
        (f"fs_hz = {2 * c.fs_hz:.0f}", cfg.replace(controller={"fs_hz": 2 * c.fs_hz})),
        (f"derivative_filter_hz = {2 * c.derivative_filter_hz:.0f}",
         cfg.replace(controller={"derivative_filter_hz": min(2 * c.derivative_filter_hz,
                                                             0.45 * c.fs_hz)})),
        ("integral_corner_hz = 1", cfg.replace(controller={"integral_corner_hz": 1.0})),
        ("integral_corner_hz = 0 (PD)", cfg.replace(controller={"integral_corner_hz": 0.0})),
    ]
    top = cfg.rotor.max_speed_rpm
    out = []
    for name, v in variants:
        def margin(kind, vv=v):
            def m(speed):
                w = an.whirl_modes(vv, speed)
                return -w[kind].s.real if kind in w else 1.0
            return m
        nut = an.first_unstable_speed(margin("nutation"), top, step_rpm, 20.0)
        pre = an.first_unstable_speed(margin("precession"), top, step_rpm, 20.0)
        loop = an.stable_speed_range(v, None, step_rpm=step_rpm, tol_rpm=20.0, criterion="loop")
        flag0 = an.flag_branch(v, 0.0)
        out.append(dict(name=name, nutation=nut, precession=pre, loop=loop,
                        env0_zeta=flag0.damping_ratio, cfg=v))
    return out


def _notch_gain_phase(cfg: Config, fc1_hz: float, f_hz: float) -> tuple[float, float]:
    """Gain (dB) and phase (deg) of the eq. 7 cascade (``grades`` in series) at ``f_hz``."""
    n = cfg.notch
    w1 = TWO_PI * fc1_hz
    w2 = n.omega2_ratio * w1
    s = 1j * TWO_PI * f_hz
    g = (s * s + w1 * w1) / (s * s + w2 / n.q_factor * (1 - n.feedback_k) * s + w2 * w2)
    h = g ** n.grades
    return 20 * math.log10(abs(h)), math.degrees(np.angle(h))


def _max_integral_corner(cfg: Config, step_rpm: float, lo: float = 0.01) -> float | None:
    """Largest ``integral_corner_hz`` (Hz, to ~2 %) keeping the precession stable over
    0..max_speed_rpm; None if even ``lo`` does not."""
    top = cfg.rotor.max_speed_rpm
    spd = an.speed_grid(cfg, step_rpm)

    def ok(corner: float) -> bool:
        c = cfg.replace(controller={"integral_corner_hz": corner})
        for v in spd[::-1]:                 # the precession is worst at top speed
            w = an.whirl_modes(c, v)
            if "precession" in w and w["precession"].s.real >= 0:
                return False
        return True

    if not ok(lo):
        return None
    a, b = lo, cfg.controller.integral_corner_hz
    if ok(b):
        return b
    while b / a > 1.02:
        m = math.sqrt(a * b)
        a, b = (m, b) if ok(m) else (a, m)
    return a


# --------------------------------------------------------------------------- figures

def _fig6(cfg: Config, g: Grids, path: Path) -> dict:
    base = cfg.replace(rotor={"kk_Nm_per_rad": 700000.0}, notch={"grades": 0})
    kvs = np.linspace(0.0, 20.0, g.n_kv)
    loop = np.array([an.env_pole(base.replace(rotor={"kv_Nms_per_rad": k}), 0.0).s for k in kvs])
    free = np.array([an.free_rotor_env_pole(base, 0.0, None, k) for k in kvs])
    fig, axes = plots.locus_figure("Fig. 6: ENV pole, kv 0 -> 20 Nms/rad, kk = 700000 Nm/rad, "
                                   "0 rpm (no notch)")
    ax = axes[0, 0]
    plots.draw_locus(ax, loop, "tab:blue", "closed loop (sampled-data DSP loop)")
    plots.draw_locus(ax, free, "tab:gray", "free rotor (eq. 6 alone)", dashed=True)
    plots.shade_unstable(ax)
    ax.legend(fontsize=8)
    plots.save(fig, path)
    k0 = int(np.argmin(np.abs(loop.real)))
    return dict(kv=kvs, loop=loop, free=free,
                kv_cross=(kvs[k0] if np.any(loop.real > 0) and np.any(loop.real < 0) else None))


def _fig7(cfg: Config, g: Grids, path: Path) -> dict:
    base = cfg.replace(rotor={"kv_Nms_per_rad": 3.0}, notch={"grades": 0})
    kks = np.geomspace(7000.0, 6.3e6, g.n_kk)
    loop = np.array([an.env_pole(base.replace(rotor={"kk_Nm_per_rad": k}), 0.0).s for k in kks])
    free = np.array([an.free_rotor_env_pole(base, 0.0, k) for k in kks])
    fig, axes = plots.locus_figure("Fig. 7: ENV pole, kk 7000 -> 6.3e6 Nm/rad, kv = 3 Nms/rad, "
                                   "0 rpm (no notch)")
    ax = axes[0, 0]
    plots.draw_locus(ax, loop, "tab:blue", "closed loop (sampled-data DSP loop)")
    plots.draw_locus(ax, free, "tab:gray", "free rotor (eq. 6 alone)", dashed=True)
    ax.axhline(MEASURED["f_p1_hz"], color="k", ls=":", lw=1)
    ax.text(ax.get_xlim()[0], MEASURED["f_p1_hz"], " measured f_p1 = 1140 Hz", va="bottom",
            fontsize=8)
    ax.set_yscale("log")
    plots.shade_unstable(ax)
    ax.legend(fontsize=8)
    plots.save(fig, path)
    return dict(kk=kks, loop=loop, free=free)


def _fig8(cfg: Config, cal_cfg: Config, g: Grids, path: Path) -> list[dict]:
    fc1 = np.arange(1040.0, 1240.0 + 1e-9, g.fc1_step_hz)
    fig, axes = plots.locus_figure("Fig. 8: flag branch, fc1 1040 -> 1240 Hz, 0 rpm, 2 grades",
                                   ncols=2)
    rows = []
    for ax, (title, kk) in zip(axes[0], (("paper kk = 540000 Nm/rad", PAPER_KK),
                                         (f"calibrated kk = {cal_cfg.rotor.kk_Nm_per_rad:.0f}"
                                          " Nm/rad", cal_cfg.rotor.kk_Nm_per_rad))):
        for kv, col in ((0.4, "tab:blue"), (0.8, "tab:orange"), (1.2, "tab:green")):
            c = cfg.replace(rotor={"kk_Nm_per_rad": kk, "kv_Nms_per_rad": kv})
            sw = an.sweep(c, fc1, [0.0])
            plots.draw_locus(ax, sw.flag_s[:, 0], col, f"kv = {kv}")
            band = an.stable_fc1_band(c, 0.0, step_hz=10.0, tol_hz=0.05)
            rows.append(dict(kk=kk, kv=kv, band=band))
        ax.set_title(title + " (arrows: fc1 rising)", fontsize=9)
        plots.shade_unstable(ax)
        ax.legend(fontsize=8)
    plots.save(fig, path)
    return rows


def _fig13(cfgs: dict[str, Config], g: Grids, path: Path) -> None:
    import matplotlib.pyplot as plt
    fc1 = np.arange(900.0, 1300.0 + 1e-9, g.fc1_step_hz / 2)
    fig, ax = plt.subplots(figsize=(8.0, 4.8))
    ax.axvspan(*MEASURED["band_hz"], color="tab:green", alpha=0.15,
               label="measured stable band 1046-1120 Hz")
    ax.axhspan(-1.0, 0.0, color="tab:red", alpha=0.08, label="ENV unstable")
    lo_all, hi_all = 0.0, 0.0
    for name, c in cfgs.items():
        sw = an.sweep(c, fc1, [0.0])
        z = sw.flag_damping[:, 0]
        lo_all, hi_all = min(lo_all, float(z.min())), max(hi_all, float(z.max()))
        ax.plot(fc1, z, marker=".", label=f"{name} (kk {c.rotor.kk_Nm_per_rad:.0f}, "
                                          f"kv {c.rotor.kv_Nms_per_rad:.3g})")
    ax.axhline(0.0, color="tab:red", lw=0.8)
    ax.set_ylim(1.1 * lo_all - 1e-4, 1.15 * hi_all + 1e-4)
    ax.set_xlabel("notch centre  f_c1  (Hz)")
    ax.set_ylabel("flag-branch damping ratio  \u03b6  at 0 rpm")
    ax.set_title("ENV damping at standstill against the notch centre (2 grades)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    plots.save(fig, path)


def _loci_panel(ax, row, title, symlog: bool = True):
    tr, names, col = row["tracked"], row["names"], row["flag_col"]
    cmap = matplotlib_colors(tr.shape[1])
    for k in range(tr.shape[1]):
        seg = tr[:, k]
        plots.draw_locus(ax, seg, cmap[k], names[k], dashed=names[k].startswith("B"), arrows=2,
                         lw=1.0)
    fl = row["flag_s"]
    ax.plot(fl.real, np.abs(fl.imag) / TWO_PI, "o", ms=8, mfc="none", mec="k", mew=1.2,
            label="flag branch")
    if not math.isnan(row["fc1"]):
        ax.plot([0.0], [row["fc1"]], "o", ms=7, mfc="white", mec="tab:purple",
                label="notch zero (fc1)")
    ax.set_title(title, fontsize=9)
    if symlog:
        ax.set_xscale("symlog", linthresh=100.0)
        ax.set_xlabel("real part  Re s  (1/s, symlog: linear within +-100)")
    plots.shade_unstable(ax, label=False)
    ax.legend(fontsize=6, ncol=2)


def matplotlib_colors(n: int):
    import matplotlib.pyplot as plt
    cm = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cm(i % cm.N) for i in range(n)]


def _fig9(cfgs: dict[str, Config], g: Grids, path: Path) -> dict:
    fig, axes = plots.locus_figure("Fig. 9: ENV without notch, 0 -> 24000 rpm "
                                   f"(step {g.speed_step_rpm:.0f} rpm); F = forward, "
                                   "B = backward whirl", ncols=len(cfgs))
    out = {}
    for ax, (name, c) in zip(axes[0], cfgs.items()):
        c0 = c.replace(notch={"grades": 0})
        speeds = an.speed_grid(c0, g.speed_step_rpm)
        tr, names, col, modes, sw = branch_history(c0, c0.notch.fc1_hz, speeds)
        row = dict(tracked=tr, names=names, flag_col=col, flag_s=sw.flag_s[0], fc1=math.nan)
        _loci_panel(ax, row, f"{name} (kk = {c.rotor.kk_Nm_per_rad:.0f}, "
                             f"kv = {c.rotor.kv_Nms_per_rad:.3g})", symlog=False)
        out[name] = dict(speeds=speeds, flag=[modes[j] for j in range(len(speeds))],
                         names=names, col=col)
    plots.save(fig, path)
    return out


def _fig11(rows: list[dict], name: str, path: Path) -> None:
    fig, axes = plots.locus_figure(f"Fig. 11 ({name}): ENV family with 2-grade notch, "
                                   "0 -> 24000 rpm; F = forward, B = backward whirl",
                                   ncols=2, nrows=2, size=(6.5, 4.8))
    for ax, row in zip(axes.flat, rows):
        _loci_panel(ax, row, f"fc1 = {row['fc1']:.0f} Hz")
        ax.set_ylim(850, 1650)
    plots.save(fig, path)


# --------------------------------------------------------------------------- report

def build_report(cfg: Config, out_dir: str | Path, quick: bool = False) -> Path:
    """Compute the analysis of ``cfg`` and write the report folder. Returns ``out_dir``."""
    g = Grids.quick() if quick else Grids()
    out_dir = Path(out_dir)
    t_start = time.perf_counter()
    lines: list[str] = []
    P = lines.append
    top = cfg.rotor.max_speed_rpm
    with atomic_dir(out_dir) as tmp:
        # --- calibration
        t0 = time.perf_counter()
        cal = an.calibrate(cfg, MEASURED["f_p1_hz"], MEASURED["band_hz"])
        t_cal = time.perf_counter() - t0
        ccfg = cal.config
        write_text_atomic(tmp / "calibrated.toml", to_toml(ccfg, header=(
            "amb-codesign calibrated config (analysis: the paper's parameter evaluation)\n"
            f"from config {config_hash(cfg)}: kk from f_p1 = {cal.f_p1_target_hz:g} Hz, "
            f"kv from the stable fc1 band {cal.band_target_hz[0]:g}-{cal.band_target_hz[1]:g} Hz"
            "\n(sampled-data loop, standstill, 2 grades)")))
        cfgs = {"Table 2 (default)": cfg, "calibrated": ccfg}

        P("# ENV analysis report\n")
        P(f"Config `{config_hash(cfg)}` (Table 2 rotor on the configured board: fs = "
          f"{cfg.controller.fs_hz:g} Hz, compute delay {cfg.controller.compute_delay_samples} "
          f"sample(s), amplifier {cfg.bearing.amplifier_bandwidth_hz:g} Hz, notch fc1 = "
          f"{cfg.notch.fc1_hz:g} Hz x {cfg.notch.grades} grades, Q = {cfg.notch.q_factor:g}, "
          f"k = {cfg.notch.feedback_k:g}, omega2/omega1 = {cfg.notch.omega2_ratio:g}). "
          f"Calibrated config `{config_hash(ccfg)}` in `calibrated.toml`.\n")
        P("All loci are closed-loop poles of the **sampled-data DSP loop** (exact ZOH + compute "
          "delay, the discrete controller) unless a line says *continuous* (the continuous "
          "plant and the ideal continuous controller, the paper's simulation setup) or *free "
          "rotor* (eq. 6 alone). Poles are mapped to s by s = fs ln z. Whirl: the loop is "
          "rotationally symmetric, so in the complex coordinate x + jy each pole is a forward "
          "(Im s > 0) or backward (Im s < 0) whirl; the ENV family and the flag branch are "
          "picked by modal participation of the disk-axis relative tilt (delta = theta - "
          "theta') and the notch states, not by a frequency window.\n")
        if quick:
            P("*Quick mode: coarse grids.*\n")

        # --- 1. parameter evaluation
        P("## 1. Parameter evaluation (the paper's kk, kv method on this loop)\n")
        kk_free = an.kk_for_env_frequency(cfg, MEASURED["f_p1_hz"], loop=False)
        kk_cont = an.kk_for_env_frequency(cfg, MEASURED["f_p1_hz"], sampled=False)
        kk_samp = an.kk_for_env_frequency(cfg, MEASURED["f_p1_hz"], sampled=True)
        P("kk that puts the un-notched standstill ENV at the measured f_p1 = 1140 Hz, by model "
          "(kv = the config's):\n")
        P("| model | kk (Nm/rad) | vs paper's 540000 |")
        P("|---|---:|---:|")
        for name, v in (("free rotor (eq. 6 alone)", kk_free),
                        ("continuous loop (ideal PID, no DSP timing)", kk_cont),
                        ("sampled-data DSP loop (used for the calibration)", kk_samp)):
            P(f"| {name} | {v:.0f} | {100 * (v / PAPER_KK - 1):+.1f} % |")
        P("")
        P("The paper's 540000 Nm/rad lies within 2 % of the free-rotor value: the paper's "
          "Fig. 7 mapping behaves like the free rotor (or a loop that barely stiffens the ENV). "
          "Our loop adds stiffness at 1.1 kHz (the PID's proportional and derivative action "
          "through the bearings), so a softer joint is needed to reach 1140 Hz.\n"
          if abs(kk_free / PAPER_KK - 1) < 0.02 else
          "The paper's 540000 Nm/rad is not within 2 % of any of these mappings.\n")

        P(f"Calibration result (sampled-data loop, standstill; {t_cal:.1f} s):\n")
        P(f"* kk = **{cal.kk:.0f} Nm/rad** (f_p1 model {cal.f_p1_model_hz:.2f} Hz, residual "
          f"{cal.residual_f_p1_hz:+.3f} Hz)")
        P(f"* kv = **{cal.kv:.4f} Nms/rad**; model stable fc1 band "
          f"{cal.band_model_hz[0]:.1f} - {cal.band_model_hz[1]:.1f} Hz against the measured "
          f"{cal.band_target_hz[0]:g} - {cal.band_target_hz[1]:g} Hz: residuals "
          f"{cal.residual_band_hz[0]:+.1f} Hz (lower edge), {cal.residual_band_hz[1]:+.2f} Hz "
          f"(upper edge).")
        lo_matched = abs(cal.residual_band_hz[0]) < 5.0
        if not lo_matched:
            c_l = ccfg.replace(notch={"grades": 2})
            m_l = an.flag_branch(c_l, 0.0, cal.band_target_hz[0] - 6.0)
            w_l = TWO_PI * m_l.freq_hz
            z_struct = ccfg.rotor.kv_Nms_per_rad * w_l / (2 * ccfg.rotor.kk_Nm_per_rad)
            P(f"* The lower edge cannot be matched by any kv in 0..20 Nms/rad, so kv is fitted "
              f"to the upper edge alone and the lower-edge mismatch "
              f"({cal.residual_band_hz[0]:+.0f} Hz) is reported as is. Why: just below the "
              f"measured edge (fc1 = {cal.band_target_hz[0] - 6:g} Hz) the calibrated model's "
              f"flag is the ENV at {m_l.freq_hz:.1f} Hz with zeta = {m_l.damping_ratio:+.5f}, "
              f"while the joint's structural damping alone is kv*w/(2 kk) = {z_struct:+.5f}: "
              f"the notch leaves the loop nearly blind at the ENV, which keeps (almost) only its "
              f"structural damping and stays weakly stable. Further down the notch turns into a "
              f"phase lead at the ENV (section 4) and the ENV is damped more, until below "
              f"~{cal.band_model_hz[0]:.0f} Hz that lead is gone. On the real board the ENV was "
              f"unstable below 1046 Hz: the real loop keeps more destabilizing phase/gain near "
              f"1 kHz than this model (unmodelled sensor/amplifier dynamics or a second mode "
              f"would do it), or a barely damped ENV was already judged unstable on the rig.")
        P("")
        # side-by-side
        P("Both configs side by side (standstill):\n")
        P("| quantity | Table 2 (default) | calibrated | measured / paper |")
        P("|---|---:|---:|---:|")
        vals = {}
        for name, c in cfgs.items():
            c0 = c.replace(notch={"grades": 0})
            es = an.env_pole(c0, 0.0)
            ec = an.env_pole(c0, 0.0, sampled=False)
            fr = an.free_rotor_env_pole(c)
            fl = an.flag_branch(c, 0.0)
            band = an.stable_fc1_band(c, 0.0)
            fl10 = an.flag_branch(c, 10000.0)
            vals[name] = (c, es, ec, fr, fl, band, fl10)
        d, k = vals["Table 2 (default)"], vals["calibrated"]
        P(f"| kk (Nm/rad) | {d[0].rotor.kk_Nm_per_rad:.0f} | {k[0].rotor.kk_Nm_per_rad:.0f} | "
          f"540000 (paper) |")
        P(f"| kv (Nms/rad) | {d[0].rotor.kv_Nms_per_rad:.4g} | {k[0].rotor.kv_Nms_per_rad:.4g}"
          f" | 0.8 (paper) |")
        P(f"| free-rotor ENV (Hz) | {_f(d[3]):.1f} | {_f(k[3]):.1f} | - |")
        P(f"| un-notched ENV, DSP loop (Hz, zeta) | {d[1].freq_hz:.1f}, {d[1].damping_ratio:+.4f}"
          f" | {k[1].freq_hz:.1f}, {k[1].damping_ratio:+.4f} | 1140, unstable (Fig. 2) |")
        P(f"| un-notched ENV, continuous loop (Hz, zeta) | {d[2].freq_hz:.1f}, "
          f"{d[2].damping_ratio:+.4f} | {k[2].freq_hz:.1f}, {k[2].damping_ratio:+.4f} | - |")
        P(f"| notched ENV at fc1 = {cfg.notch.fc1_hz:g} Hz, flag (Hz, zeta) | {d[4].freq_hz:.1f}, "
          f"{d[4].damping_ratio:+.4f} | {k[4].freq_hz:.1f}, {k[4].damping_ratio:+.4f} | 1119 Hz "
          f"(Fig. 14a) |")
        P(f"| same at 10000 rpm (Hz, zeta) | {d[6].freq_hz:.1f}, {d[6].damping_ratio:+.4f} | "
          f"{k[6].freq_hz:.1f}, {k[6].damping_ratio:+.4f} | 1076 Hz (Fig. 14b) |")
        P(f"| stable fc1 band, 2 grades (Hz) | {d[5][0]:.1f} - {d[5][1]:.1f} | "
          f"{k[5][0]:.1f} - {k[5][1]:.1f} | 1046 - 1120 (measured) |")
        P("")
        verdict0 = ("unstable, as measured" if d[1].damping_ratio < 0
                    else "STABLE: disagrees with the measurement")
        P(f"Un-notched ENV at standstill, default board: zeta = {d[1].damping_ratio:+.4f} "
          f"({verdict0}). "
          f"The continuous loop at the same kk gives zeta = {d[2].damping_ratio:+.4f}" + (
              f": the DSP timing (ZOH + {cfg.controller.compute_delay_samples} sample compute "
              f"delay) is what destabilizes the ENV here.\n"
              if d[2].damping_ratio > 0 > d[1].damping_ratio else ".\n"))
        P(f"No single kk reproduces both measured frequencies in this loop: with Table 2's kk the "
          f"notched ENV ({d[4].freq_hz:.0f} Hz) is close to the measured 1119 Hz but the "
          f"un-notched one ({d[1].freq_hz:.0f} Hz) is {d[1].freq_hz - 1140:+.0f} Hz off; the "
          f"calibrated kk fixes f_p1 and moves the notched ENV to {k[4].freq_hz:.0f} Hz "
          f"({k[4].freq_hz - 1119:+.0f} Hz). The model's loop stiffens the ENV by "
          f"{d[1].freq_hz - d[4].freq_hz:.0f} Hz (un-notched minus notched) where the board "
          f"shows 21 Hz (1140 - 1119): this suggests the real controller has much less gain at "
          f"1.1 kHz than the Table 2 PID with a {cfg.controller.derivative_filter_hz:g} Hz "
          f"derivative filter "
          f"and a {cfg.bearing.amplifier_bandwidth_hz:g} Hz amplifier.\n")

        verdict = []
        for name, v in vals.items():
            m10 = v[6]
            ok = m10.damping_ratio > 0
            verdict.append(f"'{name}' predicts the ENV at fc1 = {cfg.notch.fc1_hz:g} Hz and 10000 "
                           f"rpm {'stable' if ok else 'UNSTABLE'} at {m10.freq_hz:.0f} Hz")
        P("Check against the 10000 rpm measurement (Fig. 14b: stable, 1076 Hz): " +
          "; ".join(verdict) + ". A config that contradicts a measured stable point is not a "
          "trustworthy basis for speed predictions, whatever its standstill fit.\n")

        # --- 2. Figs 6, 7, 8
        P("## 2. Figs. 6, 7, 8 (standstill)\n")
        P("The paper calls these 'ENV poles'. We draw both: the ENV pole of the closed loop "
          "(sampled-data, no notch, the one the measurement sees) and the free rotor's "
          "(eq. 6 alone). The paper's reading 'frequency set by kk, stability by kv' holds for "
          "both; the paper's kk = 540000 <-> 1140 Hz matches the free rotor (section 1).\n")
        f6 = _fig6(cfg, g, tmp / "fig6_kv_locus.png")
        P("![Fig. 6](fig6_kv_locus.png)\n")
        kvc = f6["kv_cross"]
        P(f"Fig. 6: kv 0 -> 20 at kk = 700000. Loop ENV from {_f(f6['loop'][0]):.0f} Hz, "
          f"zeta {_z(f6['loop'][0]):+.4f} to {_f(f6['loop'][-1]):.0f} Hz, zeta "
          f"{_z(f6['loop'][-1]):+.4f}" + (f"; it becomes stable near kv = {kvc:.1f} Nms/rad."
                                          if kvc is not None else ".") + "\n")
        f7 = _fig7(cfg, g, tmp / "fig7_kk_locus.png")
        P("![Fig. 7](fig7_kk_locus.png)\n")
        P(f"Fig. 7: kk 7000 -> 6.3e6 at kv = 3: loop ENV {_f(f7['loop'][0]):.0f} -> "
          f"{_f(f7['loop'][-1]):.0f} Hz, free rotor {_f(f7['free'][0]):.0f} -> "
          f"{_f(f7['free'][-1]):.0f} Hz.\n")
        f8 = _fig8(cfg, ccfg, g, tmp / "fig8_fc1_locus.png")
        P("![Fig. 8](fig8_fc1_locus.png)\n")
        _fig13(cfgs, g, tmp / "fig13_damping_vs_fc1.png")
        P("![ENV damping vs fc1](fig13_damping_vs_fc1.png)\n")
        P("Flag-branch damping against fc1 at standstill (the model's counterpart of the "
          "measured Fig. 13 amplitude curve); the measured stable band is shaded green.\n")
        P("Fig. 8 stable fc1 bands at standstill (2 grades; paper: 1040-1150 Hz at kv = 0.8):\n")
        P("| kk (Nm/rad) | kv (Nms/rad) | stable fc1 band (Hz) |")
        P("|---:|---:|---:|")
        for r in f8:
            P(f"| {r['kk']:.0f} | {r['kv']:g} | {r['band'][0]:.1f} - {r['band'][1]:.1f} |")
        P("")

        # --- 3. speed: Fig 9, Fig 11, Table 1
        P("## 3. Speed: Figs. 9 and 11, Table 1\n")
        f9 = _fig9(cfgs, g, tmp / "fig9_speed_no_notch.png")
        P("![Fig. 9](fig9_speed_no_notch.png)\n")
        for name, r in f9.items():
            fl = r["flag"]
            P(f"* {name}, no notch: flag branch {r['names'][r['col'][-1]]} "
              f"({fl[-1].whirl}); f1 {fl[0].freq_hz:.0f} Hz at 0 rpm -> {fl[-1].freq_hz:.0f} Hz"
              f" at {r['speeds'][-1]:.0f} rpm, zeta {fl[0].damping_ratio:+.4f} -> "
              f"{fl[-1].damping_ratio:+.4f} (paper: the descending branch is the flag, "
              f"unstable throughout).")
        P("")
        t1 = {}
        for name, c in cfgs.items():
            t1[name] = table1_rows(c, TABLE1_FC1, g.speed_step_rpm)
            slug = "default" if c is cfg else "calibrated"
            rows11 = table1_rows(c, TABLE1_FC1, g.fig11_step_rpm)
            _fig11(rows11, name, tmp / f"fig11_{slug}.png")
            P(f"![Fig. 11 {name}](fig11_{slug}.png)\n")
        t1["Table 2, continuous loop"] = table1_rows(cfg, TABLE1_FC1, g.speed_step_rpm,
                                                     sampled=False)
        P("The third group of rows is the continuous loop (ideal PID and notch, no DSP timing: "
          "the paper's simulation setup) with Table 2's values.\n")
        P("Branch names: F/B = forward/backward whirl, the number ranks the branch's "
          "standstill frequency within the ENV family (1 = lowest of five); (env)/(notch) is "
          "the dominant participation of the flag mode. The paper numbers its ten branches "
          "differently; its 'branch 4' is the descending (backward) ENV branch and "
          "'branch 2' the ascending (forward) one.\n")
        table_md = ["| config | fc1 (Hz) | fc1 vs fp1 | flag branch (speed > 0) | f1 tendency "
                    "| ENV stable | whole loop stable | paper (Table 1) |",
                    "|---|---:|---|---|---|---|---|---|"]
        for name, rows in t1.items():
            for r in rows:
                p = PAPER_TABLE1.get(r["fc1"], ("-", "-", "-"))
                table_md.append(
                    f"| {name} (fp1 = {r['fp1']:.0f} Hz) | {r['fc1']:.0f} | {r['rel_fp1']} | "
                    f"{r['flag']} | {r['rel']}, {r['trend']} ({r['f1_0']:.0f} -> "
                    f"{r['f1_end']:.0f} Hz at {r['v_end']:.0f} rpm) | "
                    f"{_fmt_range(r['env_range'], top)} | {_fmt_range(r['loop_range'], top)} | "
                    f"{p[0]}; {p[1]}; {p[2]} |")
        P("\n".join(table_md) + "\n")
        write_text_atomic(tmp / "table1.md", "# Table 1 equivalent (ENV with a 2-grade notch)\n\n"
                          + "\n".join(table_md) + "\n")
        P("ENV-stable top speed against the paper's Table 1 (difference in rpm, model minus "
          "paper; 'unstable' counts as 0 rpm, 'whole range' as the max speed):\n")
        paper_top = {1190.0: 0.0, 1140.0: 8400.0, 1090.0: top, 1040.0: 19500.0}
        P("| fc1 (Hz) | paper | " + " | ".join(t1) + " |")
        P("|---:|---:|" + "---:|" * len(t1))
        for i, fc1 in enumerate(TABLE1_FC1):
            cells = []
            for name, rows in t1.items():
                lo, hi = rows[i]["env_range"]
                v = 0.0 if math.isnan(lo) else hi
                cells.append(f"{v:.0f} ({v - paper_top[fc1]:+.0f})")
            P(f"| {fc1:.0f} | {paper_top[fc1]:.0f} | " + " | ".join(cells) + " |")
        P("")
        fp1s = {name: rows[0]["fp1"] for name, rows in t1.items()}
        why = ["Why they differ: which branch is the flag, and how fast it loses damping, is set "
               "by fc1 relative to the ENV and by the loop's phase at ~1.1 kHz. " +
               "; ".join(f"{n}: fp1 = {v:.0f} Hz" for n, v in fp1s.items()) +
               " (paper: 1140 Hz)."]
        for n, rows in t1.items():
            below = [r["fc1"] for r in rows if r["fc1"] < r["fp1"]]
            if len(below) == len(rows):
                why.append(f"In '{n}' all four fc1 lie below fp1, so it can only show the "
                           f"paper's 'fc1 < fp1' behaviour.")
            unst0 = [f"{r['fc1']:.0f}" for r in rows if math.isnan(r["env_range"][0])]
            if unst0:
                why.append(f"In '{n}' fc1 = {', '.join(unst0)} Hz is ENV-unstable already at "
                           f"standstill (its standstill band ends at "
                           f"{vals.get(n, (None,) * 6)[5][1]:.0f} Hz)." if n in vals else
                           f"In '{n}' fc1 = {', '.join(unst0)} Hz is ENV-unstable already at "
                           f"standstill.")
        dz = vals["Table 2 (default)"]
        like = "stable, unlike the paper" if dz[2].damping_ratio > 0 else "unstable, like the paper"
        why.append(f"The continuous loop is no closer to the paper: without notch its ENV has "
                   f"zeta = {dz[2].damping_ratio:+.4f} at standstill "
                   f"({like}"
                   f"'s Fig. 9), against {dz[1].damping_ratio:+.4f} in the DSP loop. The "
                   f"paper's own model must have had more phase lag at the ENV than an ideal "
                   f"continuous PID (its un-notched ENV was unstable); its controller details "
                   f"are not "
                   f"given, so the speeds of Table 1 are not reproducible to the rpm from the "
                   f"paper alone.")
        P(" ".join(why) + "\n")

        # heat maps (the whole Table 1 sweep)
        fc1g = np.arange(1040.0, 1240.0 + 1e-9, 10.0 if not quick else 20.0)
        spdg = an.speed_grid(cfg, g.speed_step_rpm)
        for name, c in cfgs.items():
            slug = "default" if c is cfg else "calibrated"
            t0 = time.perf_counter()
            sw = an.sweep(c, fc1g, spdg)
            dt = time.perf_counter() - t0
            if c is cfg:
                t_sweep = (dt, sw.flag_damping.size)
            fig = plots.heatmap_figure(f"ENV flag damping, {name}: fc1 x speed (black: "
                                       "stability boundary)", fc1g, spdg, sw.flag_damping,
                                       {f"config fc1 {c.notch.fc1_hz:g}": c.notch.fc1_hz})
            plots.save(fig, tmp / f"sweep_{slug}.png")
            P(f"![sweep {name}](sweep_{slug}.png)\n")

        # --- 4. chosen fc1 and optimum
        P("## 4. The chosen fc1 and the optimum\n")
        P("| config | fc1 (Hz) | ENV stable speed range | whole loop stable | optimum fc1 (Hz) "
          "| worst ENV zeta at optimum (0..max speed) | worst ENV zeta at chosen fc1 |")
        P("|---|---:|---|---|---:|---:|---:|")
        opt_notes = []
        for name, c in cfgs.items():
            er = an.stable_speed_range(c, None, step_rpm=g.speed_step_rpm)
            lr = an.stable_speed_range(c, None, step_rpm=g.speed_step_rpm, criterion="loop")
            fopt, zopt, _ = an.optimum_fc1(c, step_hz=g.fc1_step_hz,
                                           speed_step_rpm=g.speed_step_rpm)
            zc = min(an.flag_branch(c, v).damping_ratio for v in spdg)
            P(f"| {name} | {c.notch.fc1_hz:g} | {_fmt_range(er, top)} | {_fmt_range(lr, top)} |"
              f" {fopt:.1f} | {zopt:+.5f} | {zc:+.5f} |")
            if fopt <= c.notch.table_fc1_min_hz + g.fc1_step_hz:
                w_lo = 0.5 * c.notch.table_fc1_min_hz
                fw, zw, _ = an.optimum_fc1(c, lo_hz=w_lo, hi_hz=c.notch.table_fc1_max_hz,
                                           step_hz=2 * g.fc1_step_hz,
                                           speed_step_rpm=g.speed_step_rpm)
                fp1 = an.env_pole(c.replace(notch={"grades": 0}), 0.0).freq_hz
                (gw, pw), (gc, pc) = (_notch_gain_phase(c, f, fp1) for f in (fw, c.notch.fc1_hz))
                lw = an.stable_speed_range(c, fw, step_rpm=g.speed_step_rpm, criterion="loop")
                opt_notes.append(
                    f"* {name}: the optimum lies on the table's lower bound "
                    f"({c.notch.table_fc1_min_hz:g} Hz). Searching {w_lo:g}-"
                    f"{c.notch.table_fc1_max_hz:g} Hz gives **{fw:.1f} Hz** (worst ENV zeta "
                    f"{zw:+.5f}; whole loop stable {_fmt_range(lw, top)}). Mechanism: at fp1 = "
                    f"{fp1:.0f} Hz the {c.notch.grades}-grade eq. 7 cascade centred at {fw:.0f} Hz "
                    f"has gain {gw:+.1f} dB and phase {pw:+.1f} deg, i.e. above its omega2 it is a "
                    f"phase-lead filter that offsets the DSP delay's lag at the ENV; centred at "
                    f"{c.notch.fc1_hz:g} Hz it has {gc:+.1f} dB (phase {pc:+.1f} deg) there and "
                    f"cuts the loop at the ENV instead. Such a 'notch' no longer notches the "
                    f"ENV and sits outside the board's table.")
        P("")
        P("The optimum maximises the worst ENV damping over 0..max_speed_rpm (grid over the "
          "board's notch table, then a bounded scalar refinement). Paper: 'a bit lower than "
          "f_p1'; measured optimum 1060-1120 Hz (Fig. 13).\n")
        if opt_notes:
            P("\n".join(opt_notes) + "\n")

        # --- 5. rigid-body whirl
        P("## 5. Rigid-body whirl (nutation, precession)\n")
        spw = an.speed_grid(cfg, g.whirl_step_rpm)
        ser = {}
        for name, c in (("board", cfg), ("board, no notch", cfg.replace(notch={"grades": 0}))):
            w = [an.whirl_modes(c, v) for v in spw]
            ser[f"nutation (forward), {name}"] = np.array([x["nutation"].s.real for x in w])
            ser[f"precession (backward), {name}"] = np.array(
                [x["precession"].s.real if "precession" in x else np.nan for x in w])
        nut_f = [an.whirl_modes(cfg, v)["nutation"].freq_hz for v in (spw[-1],)]
        plots.save(plots.whirl_figure("Rigid-body tilt whirl of the DSP loop: real part over "
                                      "speed", spw, ser), tmp / "whirl.png")
        P("![whirl](whirl.png)\n")
        var = whirl_variants(cfg, g.whirl_step_rpm)
        P("Onset speeds (first speed with Re s > 0, bisected to 20 rpm; '-' = stable up to "
          f"{top:.0f} rpm), for the board and for candidate fixes (one change each):\n")
        P("| variant | nutation unstable from | precession unstable from | whole loop stable "
          "| ENV zeta at 0 rpm |")
        P("|---|---:|---:|---|---:|")
        f = lambda v: "-" if v is None else f"{v:.0f} rpm"
        fw_ = lambda v: f"none up to {top:.0f} rpm" if v is None else f"from {v:.0f} rpm"
        for v in var:
            P(f"| {v['name']} | {f(v['nutation'])} | {f(v['precession'])} | "
              f"{_fmt_range(v['loop'], top)} | {v['env0_zeta']:+.4f} |")
        P("")
        ic = _max_integral_corner(cfg, g.whirl_step_rpm)
        if ic is not None:
            P(f"The largest integral corner that keeps the precession stable up to {top:.0f} rpm"
              f" is about **{ic:.2f} Hz** (bisected). Combined fixes with that corner:\n")
            P("| combined variant | nutation unstable from | whole loop stable | ENV zeta at 0 "
              "rpm | worst ENV zeta 0..max |")
            P("|---|---:|---|---:|---:|")
            combos = [
                (f"integral_corner_hz = {ic:.2f}", {}, {}),
                (f"integral_corner_hz = {ic:.2f}, compute_delay_samples = 0",
                 {"compute_delay_samples": 0}, {}),
                (f"integral_corner_hz = {ic:.2f}, notch.q_factor = {2 * cfg.notch.q_factor:g}",
                 {}, {"q_factor": 2 * cfg.notch.q_factor}),
                (f"integral_corner_hz = {ic:.2f}, notch.q_factor = {2 * cfg.notch.q_factor:g}, "
                 "compute_delay_samples = 0", {"compute_delay_samples": 0},
                 {"q_factor": 2 * cfg.notch.q_factor}),
            ]
            for name, ctl, nt in combos:
                c = cfg.replace(controller={"integral_corner_hz": ic, **ctl}, notch=nt)
                m = lambda v, cc=c: -an.whirl_modes(cc, v)["nutation"].s.real
                nut = an.first_unstable_speed(m, top, g.whirl_step_rpm, 20.0)
                cl = an.stable_speed_range(c, None, step_rpm=g.whirl_step_rpm, tol_rpm=20.0,
                                           criterion="loop")
                z0 = an.flag_branch(c, 0.0).damping_ratio
                zw = min(an.flag_branch(c, v).damping_ratio for v in spw)
                P(f"| {name} | {f(nut)} | {_fmt_range(cl, top)} | {z0:+.4f} | {zw:+.4f} |")
            P("")
        b = var[0]
        P(f"Findings: the forward nutation (the rigid conical mode whose frequency tends to "
          f"(J1z+J2z)/(J1e+J2e)*Omega, {nut_f[0]:.0f} Hz at {spw[-1]:.0f} rpm) loses its "
          f"damping from {f(b['nutation'])}; the backward precession (a few Hz) from "
          f"{f(b['precession'])}. Neither is an ENV mode, so Table 1's 'ENV stable' ranges do "
          f"not include them; the 'whole loop stable' column does.\n")
        best_n = max(var[1:], key=lambda v: (v["nutation"] is None, v["nutation"] or 0))
        best_p = max(var[1:], key=lambda v: (v["precession"] is None, v["precession"] or 0))
        P(f"* Nutation: its phase budget at 0.3-0.6 kHz is eaten by the DSP delay and by the "
          f"notch's phase lag below fc1. Of the single changes tried, '{best_n['name']}' helps "
          f"most (nutation unstable {fw_(best_n['nutation'])}). Measured fixes: a shorter loop "
          f"delay and a narrower notch (higher Q: less phase lag at 0.3-0.6 kHz), see the "
          f"combined table; not evaluated here: a speed-scheduled cross-axis (gyroscopic) "
          f"velocity feedback.")
        P(f"* Precession: caused by the integral action (decentralized PID, corner "
          f"{cfg.controller.integral_corner_hz:g} Hz) acting on the slow backward whirl whose "
          f"frequency falls with speed (roughly as 1/Omega) into the integrator's phase lag. "
          f"'{best_p['name']}' gives precession unstable {fw_(best_p['precession'])}. "
          f"Proposed fix: lower the integral "
          f"corner (table above), or (not evaluated here) integrate only the translational "
          f"(a+b) channel combination or schedule the integral corner down with speed.")
        P("")

        # --- 6. timing
        dt, n = t_sweep
        P("## 6. Speed of the sweep\n")
        P(f"The fc1 x speed sweep above ({n} sampled-data closed loops incl. modal participation "
          f"and flag identification) took {dt * 1e3:.0f} ms in this run. `make bench` "
          f"(bench/b_sweep.py) times the 441-point Table 1 sweep on one BLAS thread beside "
          f"python-control's feedback.\n")
        P(f"Report built in {time.perf_counter() - t_start:.1f} s.")
        write_text_atomic(tmp / "report.md", "\n".join(lines) + "\n")
    return out_dir
