"""The ``sil`` report: Markdown with PNG plots of every SIL experiment (hil.sim.sil_experiments).

``write_report(cfg, out_dir, quick=False)`` runs the experiments on the compiled firmware of
``cfg`` and writes ``out_dir/sil_report.md`` plus ``*.png`` atomically (a failure leaves
``out_dir`` as it was). Every number in the report is measured in SIL and printed beside the
linear sampled-data analysis it is compared with.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codegen.config import Config, config_hash  # noqa: E402
from codegen.fileio import atomic_dir  # noqa: E402
from codegen.model import CHANNELS  # noqa: E402

from . import sil_experiments as E  # noqa: E402
from .sil import SilLoop  # noqa: E402

__all__ = ["write_report", "TABLE1_FC1_HZ"]

TABLE1_FC1_HZ = (1040.0, 1090.0, 1140.0, 1190.0)


def _fmt_rpm(v) -> str:
    return "stable throughout" if v is None else f"{v:g} rpm"


def _fig(path: Path):
    fig = plt.gcf()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _rate(v: float, analysis: bool = False) -> str:
    if math.isnan(v):
        return "n/m"
    if math.isinf(v):
        return "no mode" if analysis else "decayed"
    return f"{v:+.1f}"


def write_report(cfg: Config, out_dir: str | Path, quick: bool = False) -> Path:
    """Run the SIL experiments on ``cfg`` and write the report; returns the Markdown path."""
    t_start = time.perf_counter()
    step = 2400.0 if quick else 1200.0
    fc1_list = (1090.0, 1190.0) if quick else TABLE1_FC1_HZ
    fc1_list = tuple(f for f in fc1_list
                     if cfg.notch.table_fc1_min_hz - 1e-9 <= f <= cfg.notch.table_fc1_max_hz + 1e-9)
    lines: list[str] = []
    add = lines.append
    out = Path(out_dir)
    with atomic_dir(out) as tmp:
        loop = SilLoop(cfg)
        add("# Software in the loop: the compiled firmware against the rig plant\n")
        add(f"Config hash `{config_hash(cfg)}`; firmware library `{loop.lib_path.name}`; "
            f"fs = {cfg.controller.fs_hz:g} Hz; notch fc1 = {cfg.notch.fc1_hz:g} Hz, "
            f"{cfg.notch.grades} grades. Every experiment runs `amb_ctrl_step` of the gcc-built "
            "firmware once per sample inside the C loop (`hil/sim/csrc/sil_loop.c`), the plant "
            "stepped exactly between samples (ZOH, compute delay, `effects.delay_s`). Signals "
            "are the ADC readings unless said otherwise.\n")

        # ---- ENV impulse
        add("## 1. Small signal: ENV from a free decay\n")
        add("| speed (rpm) | fc1 (Hz) | SIL f (Hz) | analysis f (Hz) | SIL zeta | analysis zeta |")
        add("|---|---|---|---|---|---|")
        fits = []
        for rpm, fc1 in ((0.0, None), (0.0, 1190.0), (3000.0, None)):
            if fc1 is not None and not (cfg.notch.table_fc1_min_hz <= fc1 <= cfg.notch.table_fc1_max_hz):
                continue
            try:
                f = E.env_impulse(cfg, rpm, fc1)
            except (RuntimeError, ValueError) as exc:
                add(f"| {rpm:g} | {fc1} | failed: {exc} | | | |")
                continue
            fits.append(f)
            add(f"| {rpm:g} | {cfg.notch.fc1_hz if fc1 is None else fc1:g} | {f.freq_hz:.2f} | "
                f"{f.analysis_freq_hz:.2f} | {f.damping_ratio:.5f} | {f.analysis_damping_ratio:.5f} |")
        if fits:
            f = fits[0]
            plt.figure(figsize=(7, 3))
            plt.plot(f.t_s * 1e3, f.tilt_m * 1e6, lw=0.6)
            plt.xlabel("t (ms)")
            plt.ylabel("tilt reading (um)")
            plt.title("ENV free decay after a tilt current kick, 0 rpm")
            _fig(tmp / "env_impulse.png")
            add("\n![ENV free decay](env_impulse.png)\n")

        # ---- sensitivity / FRF
        add("## 2. Frequency response: sensitivity of each channel (ISO 14839-3)\n")
        add("Multisine (10 Hz .. 4 kHz, log-spaced lines) added at the sensor of one channel, "
            "`S_jj = X_j / D_j`, against the analytic `(I + P K)^-1` of the sampled-data loop.\n")
        sens = []
        from codegen import analysis
        v_loss = analysis.stable_speed_range(cfg, criterion="loop")[1]
        speeds_s = [0.0]
        if math.isfinite(v_loss) and v_loss < cfg.rotor.rated_speed_rpm:
            # a whole-1000 rpm speed well below the loss of loop stability (near the loss the
            # precession is barely damped: a huge, slowly settling sensitivity peak)
            v_ok = 1000.0 * math.floor((v_loss - 1500.0) / 1000.0)
            if v_ok > 0:
                speeds_s.append(v_ok)
        speeds_s.append(cfg.rotor.rated_speed_rpm)
        add(f"The analysis loses loop stability (any pole) at {v_loss:g} rpm"
            f"{'' if v_loss < cfg.rotor.max_speed_rpm else ' (never)'}; measured at "
            f"{', '.join(f'{v:g}' for v in speeds_s)} rpm.\n")
        add("| speed (rpm) | stable | max err (dB) | max err (deg) | peak per channel | "
            "analytic peak | zone |")
        add("|---|---|---|---|---|---|---|")
        for rpm in speeds_s:
            s = E.sensitivity(cfg, rpm, period_s=0.5 if quick else 1.0)
            sens.append(s)
            if s.stable:
                add(f"| {rpm:g} | yes | {s.max_error_db:.3f} | {s.max_error_deg:.2f} | "
                    f"{', '.join(f'{p:.2f}' for p in s.peak)} | "
                    f"{', '.join(f'{p:.2f}' for p in s.analytic_peak)} | {', '.join(s.zones)} |")
            else:
                add(f"| {rpm:g} | **no**: the loop saturates (unstable at this speed) | | | | "
                    f"{', '.join(f'{p:.2f}' for p in s.analytic_peak)} (linear, meaningless) | - |")
        plt.figure(figsize=(7, 4.5))
        ax1 = plt.subplot(2, 1, 1)
        ax2 = plt.subplot(2, 1, 2, sharex=ax1)
        for s in sens:
            if not s.stable:
                continue
            for j in range(4):
                ax1.semilogx(s.f_hz, 20 * np.log10(np.abs(s.measured[:, j])), ".", ms=3,
                             label=f"SIL {CHANNELS[j]} {s.speed_rpm:g} rpm" if j == 0 else None)
            ax1.semilogx(s.f_hz, 20 * np.log10(np.abs(s.analytic[:, 0])), "-", lw=0.8,
                         label=f"analysis {s.speed_rpm:g} rpm")
            ax2.semilogx(s.f_hz, np.degrees(np.angle(s.measured[:, 0])), ".", ms=3)
            ax2.semilogx(s.f_hz, np.degrees(np.angle(s.analytic[:, 0])), "-", lw=0.8)
        ax1.axhline(20 * math.log10(3.0), color="g", ls="--", lw=0.8, label="zone A limit")
        ax1.set_ylabel("|S| (dB)")
        ax1.legend(fontsize=7)
        ax2.set_ylabel("phase (deg)")
        ax2.set_xlabel("f (Hz)")
        _fig(tmp / "sensitivity.png")
        add("\n![sensitivity](sensitivity.png)\n")

        # ---- no notch / residual
        add("## 3. The paper in SIL: without notch (Fig. 2), with the notch (Fig. 14a)\n")
        try:
            bare = E.no_notch_limit_cycle(cfg)
        except RuntimeError as exc:
            bare = None
            add(f"No-notch run without touchdown bearings: {exc}\n")
        try:
            lc = E.no_notch_limit_cycle(cfg, touchdown_clearance_m=E.TOUCHDOWN_CLEARANCE_M)
        except RuntimeError as exc:
            lc = None
            add(f"No-notch run with touchdown bearings: {exc}\n")
        if lc is not None:
            add(f"- Without notch (firmware built with `notch.grades = 0`), 0 rpm: the ENV grows at "
                f"**{lc.growth_freq_hz:.2f} Hz, zeta {lc.growth_damping_ratio:+.4f}** (analysis "
                f"{lc.analysis_freq_hz:.2f} Hz, {lc.analysis_damping_ratio:+.4f}); the DAC saturates "
                f"at t = {lc.t_saturation_s * 1e3:.1f} ms with the ENV at "
                f"{lc.amplitude_at_saturation_m * 1e6:.1f} um at the xa sensor.")
            if bare is not None and not bare.limit_cycle:
                add(f"- Without touchdown bearings the saturated loop loses the rotor: the ADC "
                    f"clips at t = {bare.t_adc_clip_s * 1e3:.1f} ms. Why (describing-function "
                    f"view, the linear loop with its controller scaled by g): the ENV becomes "
                    f"stable only below g = {bare.env_stable_below_gain:.2f}, the rigid body "
                    f"needs g > {bare.rigid_stable_above_gain:.2f}, so the saturated DAC alone "
                    f"cannot stop the ENV and keep the rotor.")
            elif bare is not None:
                add(f"- Without touchdown bearings: a limit cycle at {bare.lc_freq_hz:.1f} Hz, "
                    f"{bare.lc_amplitude_m * 1e6:.1f} um.")
            td_txt = (f"touchdown bearings (clearance {lc.touchdown_clearance_m * 1e6:.0f} um per "
                      f"axis at each bearing, contact 5e7 N/m, 2000 N s/m; the paper: the ENV "
                      f"\"causes rotor to impact touchdown bearing violently\")")
            if lc.limit_cycle:
                add(f"- With {td_txt}: a **bounded limit cycle at {lc.lc_freq_hz:.1f} Hz, "
                    f"amplitude {lc.lc_amplitude_m * 1e6:.1f} um** at the xa sensor (spectral "
                    f"line; peak |x| {lc.lc_max_abs_m * 1e6:.1f} um, the ADC never clips), DAC "
                    f"saturated {100 * lc.saturated_fraction:.0f} % of the samples, a bearing in "
                    f"touchdown contact {100 * lc.contact_fraction:.0f} % of the time (last "
                    f"0.5 s of 1 s).")
            else:
                add(f"- With {td_txt}: no bounded limit cycle (the ADC clips at t = "
                    f"{lc.t_adc_clip_s * 1e3:.1f} ms); the reference amplitude for Fig. 14a is "
                    f"the ENV amplitude at the onset of saturation.")
            res = E.residual_env(cfg, lc)
            ref_txt = "the limit cycle's" if lc.limit_cycle else "the saturation-onset"
            add(f"- With the notch (fc1 = {res.fc1_hz:g} Hz), 0 rpm, sensor noise 20 nm rms: the "
                f"largest spectral line of the reading within 80 Hz of the analysis' ENV is "
                f"{res.amplitude_m * 1e9:.2f} nm at {res.freq_hz:.0f} Hz, **{res.ratio_db:.1f} dB** "
                f"relative to {ref_txt} amplitude (paper: -57 dB, 0.1 %); that is the "
                f"sensor-noise floor: the true rotor motion (no sensor noise) peaks at "
                f"{res.true_amplitude_m * 1e9:.3f} nm at {res.true_freq_hz:.0f} Hz "
                f"({res.true_ratio_db:.1f} dB), the noise-driven ENV.\n")
            fs = cfg.controller.fs_hz
            plt.figure(figsize=(7, 7))
            plt.subplot(3, 1, 1)
            k = int(min(len(lc.t_s), 0.08 * fs))
            plt.plot(lc.t_s[:k] * 1e3, lc.x_m[:k, 0] * 1e6, lw=0.6, label="with touchdown")
            if bare is not None:
                kb = k if math.isinf(bare.t_adc_clip_s) else min(k, int(bare.t_adc_clip_s * fs) + 1)
                plt.plot(bare.t_s[:kb] * 1e3, bare.x_m[:kb, 0] * 1e6, lw=0.6, alpha=0.7,
                         label="without touchdown (to the ADC clip)")
            plt.axvline(lc.t_saturation_s * 1e3, color="r", ls="--", lw=0.8, label="DAC saturates")
            plt.xlabel("t (ms)")
            plt.ylabel("x_xa (um)")
            plt.legend(fontsize=7)
            plt.title("no notch: ENV growth, DAC saturation, touchdown")
            plt.subplot(3, 1, 2)
            k0 = len(lc.t_s) - int(0.01 * fs)
            plt.plot(lc.t_s[k0:] * 1e3, lc.x_m[k0:, 0] * 1e6, ".-", lw=0.6, ms=2)
            if lc.limit_cycle:
                clr = lc.touchdown_clearance_m * cfg.rotor.ls_m / cfg.rotor.lm_m * 1e6
                for sgn in (1, -1):
                    plt.axhline(sgn * clr, color="k", ls=":", lw=0.8)
            plt.xlabel("t (ms)")
            plt.ylabel("x_xa (um)")
            plt.title("limit cycle (dotted: the clearance seen at the sensor, pure tilt)",
                      fontsize=9)
            plt.subplot(3, 1, 3)
            plt.semilogy(res.f_hz, np.maximum(res.spectrum_m, 1e-14), lw=0.6,
                         label="with notch: reading")
            plt.semilogy(res.f_hz, np.maximum(res.true_spectrum_m, 1e-14), lw=0.6,
                         label="with notch: true motion")
            plt.axhline(lc.reference_amplitude_m, color="r", ls="--", lw=0.8,
                        label="reference (no notch)")
            plt.xlim(0, 2000)
            plt.xlabel("f (Hz)")
            plt.ylabel("amplitude (m)")
            plt.legend(fontsize=7)
            _fig(tmp / "fig2_fig14a.png")
            add("![Fig. 2 and 14a](fig2_fig14a.png)\n")

        # ---- speed
        add("## 4. Speed: where the loop loses stability\n")
        add(f"Continuous ramp 0 -> {cfg.rotor.max_speed_rpm:g} rpm in {step:g} rpm steps "
            "(0.5 s each, sensor noise and a small random current), notch switched with "
            "`amb_ctrl_set_notch`; first segment whose rms grows 3x (or the DAC saturates), "
            "beside the first grid speed where the analysis has a pole in the right half plane:\n")
        add("| fc1 (Hz) | SIL loses stability at | analysis |")
        add("|---|---|---|")
        ramps, scans = [], []
        for fc1 in fc1_list:
            r = E.speed_ramp(cfg, fc1, step_rpm=step)
            ramps.append(r)
            add(f"| {fc1:g} | {_fmt_rpm(r.lost_rpm)} | {_fmt_rpm(r.analysis_lost_rpm)} |")
        if cfg.controller.integral_corner_hz > 0:
            cfg_pd = cfg.replace(controller={"integral_corner_hz": 0.0})
            add("\nThe same ramps with the design **without integral action** "
                "(`controller.integral_corner_hz = 0`):\n")
            add("| fc1 (Hz) | SIL loses stability at | analysis |")
            add("|---|---|---|")
            for fc1 in fc1_list:
                r = E.speed_ramp(cfg_pd, fc1, step_rpm=step)
                add(f"| {fc1:g} | {_fmt_rpm(r.lost_rpm)} | {_fmt_rpm(r.analysis_lost_rpm)} |")
        add("\nPer speed (fresh start each) and branch: SIL growth rate measured with an "
            "excitation aimed at the branch, beside the analysis' largest real part in that band "
            "(1/s; `n/m`: not measurable, the loop saturated first; `decayed`: below the "
            "quantization floor before the window opened; `no mode`: the analysis has no mode "
            "in the band). Bands: "
            + ", ".join(f"{b} {lo:g}..{hi:g} Hz" for b, (lo, hi) in E.BANDS_HZ.items()) + ".\n")
        for fc1 in fc1_list:
            sc = E.speed_scan(cfg, fc1, step_rpm=step)
            scans.append(sc)
            add(f"\n**fc1 = {fc1:g} Hz** - disagreements (outside one step of a boundary): "
                + "; ".join(f"{b}: {', '.join(f'{v:g}' for v in sc.disagreements(b)) or 'none'}"
                            f" ({int(sc.judged(b).sum())}/{len(sc.speeds_rpm)} measured)"
                            for b in E.BANDS_HZ) + "\n")
            add("| rpm | " + " | ".join(f"{b} SIL | {b} analysis" for b in E.BANDS_HZ) + " |")
            add("|---|" + "---|---|" * len(E.BANDS_HZ))
            for i, rpm in enumerate(sc.speeds_rpm):
                add(f"| {rpm:g} | " + " | ".join(
                    f"{_rate(sc.sil_rate[b][i])} | {_rate(sc.analysis_rate[b][i], True)}"
                    for b in E.BANDS_HZ) + " |")
        plt.figure(figsize=(7, 2.2 * len(E.BANDS_HZ)))
        for k, b in enumerate(E.BANDS_HZ):
            ax = plt.subplot(len(E.BANDS_HZ), 1, k + 1)
            for sc in scans:
                line, = ax.plot(sc.speeds_rpm, sc.analysis_rate[b], "-", lw=0.8)
                ax.plot(sc.speeds_rpm, sc.sil_rate[b], "o", ms=3, color=line.get_color(),
                        label=f"fc1 {sc.fc1_hz:g}")
            ax.axhline(0, color="k", lw=0.5)
            ax.set_ylabel(f"{b}: Re s (1/s)")
            ax.set_ylim(-120, 250)
        ax.set_xlabel("speed (rpm)")
        ax.legend(fontsize=7, ncol=4)
        _fig(tmp / "speed_scan.png")
        add("\n![speed scan: SIL dots, analysis lines](speed_scan.png)\n")

        # ---- Fig. 13
        add("## 5. Fig. 13 in SIL: one run through the notch table at standstill\n")
        ns = E.notch_table_scan(cfg, stride=2 if quick else 1)
        ok = np.isfinite(ns.env_rms_m)
        add(f"{len(ns.fc1_hz)} entries held 0.4 s each (sensor noise 20 nm rms, random current "
            f"0.01 A rms), ENV band (900..1600 Hz) rms of x_xa over the last 0.1 s. Lowest at "
            f"fc1 = {ns.fc1_hz[ok][np.argmin(ns.env_rms_m[ok])]:g} Hz "
            f"({np.nanmin(ns.env_rms_m) * 1e9:.1f} nm), highest "
            f"{np.nanmax(ns.env_rms_m) * 1e9:.1f} nm; DAC saturated at "
            f"{int(ns.saturated.sum())} entries"
            + (f" (from fc1 = {ns.fc1_hz[ns.saturated][0]:g} Hz on; once the ADC clips the "
               "rotor is lost and the rest of the run is void)" if ns.saturated.any() else "")
            + ". The analysis' flag-branch damping is negative at "
            + (f"fc1 = {', '.join(f'{v:g}' for v in ns.fc1_hz[ns.analysis_zeta < 0][:1])} Hz "
               f"and {int(np.sum(ns.analysis_zeta < 0)) - 1} further entries"
               if (ns.analysis_zeta < 0).any() else "no entry")
            + " (plotted beside it).\n")
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.semilogy(ns.fc1_hz, ns.env_rms_m, "o-", ms=3, label="SIL ENV rms")
        ax.set_xlabel("fc1 (Hz)")
        ax.set_ylabel("ENV band rms (m)")
        ax2 = ax.twinx()
        ax2.plot(ns.fc1_hz, ns.analysis_zeta, "r--", lw=0.8, label="analysis zeta")
        ax2.axhline(0.0, color="r", lw=0.4)
        ax2.set_ylabel("flag-branch zeta", color="r")
        ax.legend(fontsize=7, loc="upper left")
        _fig(tmp / "fig13.png")
        add("![Fig. 13](fig13.png)\n")

        # ---- recovery
        add("## 6. Recovery after DAC saturation\n")
        rc = E.recovery(cfg)
        add(f"A {rc.burst_m * 1e6:g} um, {rc.burst_s * 1e3:g} ms burst at the xa sensor summing "
            f"point (0 rpm) saturates the DAC for {rc.saturated_samples} samples (ADC clipped "
            f"{rc.adc_clipped_samples}); the rotor moves up to {rc.max_y_m * 1e6:.0f} um. Its "
            f"rigid-body motion (below 300 Hz) is back within {rc.settle_band_m * 1e6:g} um after "
            f"**{rc.rigid_settle_s * 1e3:.1f} ms**, the same burst scaled down to stay linear "
            f"after {rc.linear_rigid_settle_s * 1e3:.1f} ms: no wind-up. The ENV, rung by the "
            f"saturated current, has decayed below {rc.settle_band_m * 1e6:g} um after "
            f"{rc.settle_s * 1e3:.1f} ms. Mean current over the last 0.1 s "
            f"{rc.final_current_A * 1e3:.3f} mA. (In this design a force on the rotor clips the "
            f"ADC, +-250 um, long before it saturates the DAC through kp; only fast sensor-side "
            f"events do.)\n")
        plt.figure(figsize=(7, 3))
        k = int(0.2 * cfg.controller.fs_hz)
        plt.plot(rc.t_s[:k] * 1e3, rc.y_m[:k, 0] * 1e6, lw=0.7, label="large (saturating)")
        plt.plot(rc.t_s[:k] * 1e3, rc.linear_y_m[:k, 0] * 1e6, "--", lw=0.7, label="linear x scale")
        plt.xlabel("t (ms)")
        plt.ylabel("y_xa (um)")
        plt.legend(fontsize=7)
        _fig(tmp / "recovery.png")
        add("![recovery](recovery.png)\n")
        # ---- virtual rig
        add("## 7. The virtual test rig (hil.sim.rig): what a measurement set shows\n")
        from codegen.lti import freqresp
        from codegen.model import sampled_plant
        from scipy import signal as _sig
        from .rig import run_rig
        truth = cfg.replace(effects={"delay_s": cfg.effects.delay_s + 50e-6})
        rig_dir = tmp / "rig_set"
        run_rig(truth, rig_dir, speeds_rpm=(0.0,), duration_s=2.0, seed=0, design_cfg=cfg)
        data = np.loadtxt(rig_dir / "run_0rpm.csv", delimiter=",", skiprows=1)
        u, i_, x = data[:, 1:5], data[:, 5:9], data[:, 9:13]
        nper = 1000
        fs = cfg.controller.fs_hz
        Sxu = np.empty((nper // 2 + 1, 4, 4), complex)
        Siu = np.empty_like(Sxu)
        for cc in range(4):
            for rr in range(4):
                f_r, Sxu[:, rr, cc] = _sig.csd(u[:, cc], x[:, rr], fs=fs, nperseg=nper)
                _, Siu[:, rr, cc] = _sig.csd(u[:, cc], i_[:, rr], fs=fs, nperseg=nper)
        sel = (f_r >= 20) & (f_r <= 4000)
        P_est = (Sxu[sel] @ np.linalg.inv(Siu[sel]))[:, 0, 0]
        fr = f_r[sel]
        P_true = freqresp(sampled_plant(truth, 0.0), fr)[:, 0, 0]
        P_des = freqresp(sampled_plant(cfg, 0.0), fr)[:, 0, 0]
        k2 = np.argmin(np.abs(fr - 2000.0))
        add("`run_rig` with a hidden extra 50 us transport delay in the truth (firmware built "
            "from this config), 0 rpm, 2 s, random excitation 0.2 A rms on all channels, 20 nm "
            "sensor noise. The closed-loop plant estimate from the log, `P = S_xu S_iu^-1` "
            "(excitation as instrument), against the design and the true sampled plant: at "
            f"2 kHz the phase of P_xa,xa is {np.degrees(np.angle(P_est[k2])):.1f} deg measured, "
            f"{np.degrees(np.angle(P_true[k2])):.1f} deg true, "
            f"{np.degrees(np.angle(P_des[k2])):.1f} deg design. The set itself is written by "
            "`amb-codesign rig` (docs/formats.md) and read by `diagnose`.\n")
        plt.figure(figsize=(7, 4.5))
        ax1 = plt.subplot(2, 1, 1)
        ax2 = plt.subplot(2, 1, 2, sharex=ax1)
        for P, st, lab in ((P_est, ".", "rig estimate"), (P_true, "-", "true plant"),
                           (P_des, "--", "design plant")):
            ax1.loglog(fr, np.abs(P), st, ms=2, lw=0.8, label=lab)
            ax2.semilogx(fr, np.degrees(np.angle(P / P_des)), st, ms=2, lw=0.8)
        ax1.set_ylabel("|P_xa,xa| (m/A)")
        ax1.legend(fontsize=7)
        ax2.set_ylabel("phase vs design (deg)")
        ax2.set_xlabel("f (Hz)")
        _fig(tmp / "rig_plant.png")
        add("![rig plant estimate](rig_plant.png)\n")
        import shutil as _sh
        _sh.rmtree(rig_dir)
        add(f"\n_Report generated in {time.perf_counter() - t_start:.1f} s "
            f"({'quick' if quick else 'full'} mode)._\n")
        (tmp / "sil_report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out / "sil_report.md"
