"""The diagnosis report: Markdown with PNG overlays (measured, nominal, extended) and
``extended.toml``.

Files written into ``--out DIR`` (atomically):

* ``diagnosis.md``: the decision, the candidates, the discrepancy per channel pair and speed
  (magnitude and phase, measured against the nominal and the extended model, and the weighted
  residual against its uncertainty), the ENV resonance measured against predicted, the board
  check, and what the extension changes for the design.
* ``frf_<speed>rpm.png``: plant magnitude and phase of the direct (xa->xa) and cross-bearing
  (xa->xb) pairs: measured with its 1-sigma band, nominal, extended.
* ``extended.toml``: :func:`codegen.config.to_toml` of the extended config.
* ``diagnosis.json``: the same object ``--json`` prints.
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codegen.config import to_toml  # noqa: E402
from codegen.fileio import atomic_dir  # noqa: E402
from codegen.model import CHANNELS, sampled_plant  # noqa: E402

from .decision import METRIC, Diagnosis  # noqa: E402
from .response import plant_freqresp  # noqa: E402

__all__ = ["write_report", "extended_toml_text", "pair_table"]


def extended_toml_text(d: Diagnosis) -> str:
    head = (f"extended config written by amb-codesign diagnose\ncause: {d.cause}\n"
            + "".join(f"{k} = {v:.6g}\n" for k, v in d.parameters.items())
            + f"error_nominal {d.error_nominal:.4g} -> error_extended {d.error_extended:.4g}")
    return to_toml(d.extended, header=head)


def pair_table(d: Diagnosis) -> list[tuple]:
    """Per speed and channel pair: (speed, out, in, rms magnitude error dB nominal, extended,
    rms phase error deg nominal, extended, weighted residual nominal, extended).

    Magnitude and phase errors are taken over the lines where the measured response stands
    3 sigma above its uncertainty (None where fewer than 20 % of the lines do: a pair that is
    only noise, such as x -> y at standstill); the weighted residual over every used line."""
    rows = []
    for s in d.data.speeds:
        Pn = plant_freqresp(sampled_plant(d.data.cfg, s.speed_rpm), s.f_hz)
        Pe = plant_freqresp(sampled_plant(d.extended, s.speed_rpm), s.f_hz)
        for o in range(4):
            for i in range(4):
                m = s.P[:, o, i]
                w = s.w[:, o, i]
                good = np.abs(m) * w / math.sqrt(2.0) > 3.0
                if good.sum() < max(5, 0.2 * len(m)):
                    good[:] = False        # a handful of noise lines: not a comparison
                row = [s.speed_rpm, CHANNELS[o], CHANNELS[i]]
                for Pm in (Pn, Pe):
                    row.append(float(np.sqrt(np.mean((20 * np.log10(np.abs(m[good]) /
                                                                     np.abs(Pm[good, o, i]))) ** 2)))
                               if good.any() else None)
                for Pm in (Pn, Pe):
                    row.append(float(np.sqrt(np.mean(np.degrees(np.angle(m[good] / Pm[good, o, i])) ** 2)))
                               if good.any() else None)
                for Pm in (Pn, Pe):
                    row.append(float(np.sqrt(np.mean(np.abs((m - Pm[:, o, i]) * w) ** 2) / 2.0)))
                rows.append(tuple(row))
    return rows


def _f(v, fmt):
    return "-" if v is None else format(v, fmt)


def _figure(d: Diagnosis, s) -> bytes:
    fr = s.frf
    use = (fr.f_hz >= s.f_hz.min()) & (fr.f_hz <= s.f_hz.max())
    f = fr.f_hz[use]
    Pn = plant_freqresp(sampled_plant(d.data.cfg, s.speed_rpm), f)
    Pe = plant_freqresp(sampled_plant(d.extended, s.speed_rpm), f)
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for col, (o, i) in enumerate(((0, 0), (1, 0))):
        m = fr.P[use][:, o, i]
        sig = np.sqrt(fr.var_P[use][:, o, i])
        ax = axes[0, col]
        ax.fill_between(f, 20 * np.log10(np.maximum(np.abs(m) - sig, 0.1 * np.abs(m))),
                        20 * np.log10(np.abs(m) + sig), color="0.8", label="measured +-1 sigma")
        ax.semilogx(f, 20 * np.log10(np.abs(m)), "k.", ms=2.5, label="measured")
        ax.semilogx(f, 20 * np.log10(np.abs(Pn[:, o, i])), "C0-", lw=1.2, label="nominal")
        ax.semilogx(f, 20 * np.log10(np.abs(Pe[:, o, i])), "C3--", lw=1.2,
                    label=f"extended ({d.cause if d.cause not in ('none',) else 'nominal'})")
        ax.set_ylabel("|P| (dB re 1 m/A)")
        ax.set_title(f"{CHANNELS[i]} command -> {CHANNELS[o]} sensor, {s.speed_rpm:g} rpm")
        ax.grid(True, which="both", alpha=0.3)
        if col == 0:
            ax.legend(fontsize=8)
        ax = axes[1, col]
        ax.semilogx(f, np.degrees(np.angle(m)), "k.", ms=2.5)
        ax.semilogx(f, np.degrees(np.angle(Pn[:, o, i])), "C0-", lw=1.2)
        ax.semilogx(f, np.degrees(np.angle(Pe[:, o, i])), "C3--", lw=1.2)
        ax.set_ylabel("phase (deg)")
        ax.set_xlabel("frequency (Hz)")
        ax.grid(True, which="both", alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _markdown(d: Diagnosis, source: str, figs: list[str]) -> str:
    L = [f"# Diagnosis of {source}", "",
         f"**Cause: `{d.cause}`**" + (f" ({', '.join(f'{k} = {v:.5g}' for k, v in d.parameters.items())})"
                                       if d.parameters else ""), "",
         f"- error_nominal = {d.error_nominal:.4g}, error_extended = {d.error_extended:.4g}, "
         f"gain = {d.gain:.4g}",
         f"- metric: {METRIC}",
         f"- {sum(len(s.f_hz) for s in d.data.speeds)} frequency lines at speeds "
         f"{', '.join(f'{s.speed_rpm:g}' for s in d.data.speeds)} rpm; fit time {d.fit_time_s:.2f} s", ""]
    for w in d.warnings:
        L.append(f"> **Warning:** {w}")
    for n in d.notes:
        L.append(f"> {n}")
    L += ["", "## Excitation and lines", "",
          "Lines of the 4x4 Welch estimate in the analysed band "
          f"({d.data.speeds[0].band_hz[0]:g}-{d.data.speeds[0].band_hz[1]:g} Hz), and what the excitation check "
          "(`hil/excitation_check.py`) made of them: *biased* where the excitation within the "
          "estimate's kernel sits in a few DFT bins or a few segments (dropped; over 20 % of the "
          "band refuses the run), *unexcited* where a channel has no energy there (dropped); "
          "*used* after the uncertainty filter (and every second line outside 700-1600 Hz).", "",
          "| speed (rpm) | segments | lines in band | biased | unexcited | used |",
          "|---|---|---|---|---|---|"]
    for s in d.data.speeds:
        fr, ex = s.frf, s.frf.excitation
        band = (fr.f_hz >= s.band_hz[0]) & (fr.f_hz <= s.band_hz[1])
        L.append(f"| {s.speed_rpm:g} | {fr.n_segments} | {int(band.sum())} | "
                 f"{int((band & ex.biased).sum())} | {int((band & ex.unexcited).sum())} | "
                 f"{len(s.f_hz)} |")
    L += ["", "## Candidates", "",
          "| cause | parameters | error | BIC | Delta chi2 | significant |",
          "|---|---|---|---|---|---|"]
    for c in d.candidates:
        p = ", ".join(f"{k} = {v:.5g}" for k, v in c.parameters.items())
        L.append(f"| {c.cause} | {p} | {c.error:.4g} | {c.bic:.6g} | {c.lr:.4g} | "
                 f"{'yes' if c.significant else 'no'} |")
    L += ["", "## Discrepancy per channel pair and speed", "",
          "RMS magnitude error (dB) and phase error (deg) of the measured plant against each model "
          "over the lines where the measurement stands 3 sigma above its noise ('-': the pair is "
          "noise only), and the weighted residual over all used lines (1 = within the "
          "uncertainty).", "",
          "| speed (rpm) | pair (cmd -> sensor) | mag nominal (dB) | mag extended (dB) | "
          "phase nominal (deg) | phase extended (deg) | resid nominal | resid extended |",
          "|---|---|---|---|---|---|---|---|"]
    for r in pair_table(d):
        L.append(f"| {r[0]:g} | {r[2]} -> {r[1]} | {_f(r[3], '.3f')} | {_f(r[4], '.3f')} | "
                 f"{_f(r[5], '.2f')} | {_f(r[6], '.2f')} | {r[7]:.3g} | {r[8]:.3g} |")
    L += ["", "## ENV resonance (closed loop), measured against predicted", "",
          "Local one-pole-pair fit around the largest closed-loop peak in 800-1500 Hz "
          "(measured: the closed-loop estimate excitation -> sensor, fitted through the Welch "
          "window's spectral kernel so that its smoothing does not read as damping; predicted: "
          "the model plant with the designed controller).", "",
          "| speed (rpm) | measured (Hz) | nominal (Hz) | extended (Hz) | measured zeta | "
          "nominal zeta | extended zeta |", "|---|---|---|---|---|---|---|"]
    for e in d.env:
        L.append(f"| {e['speed_rpm']:g} | {e['measured_hz']:.1f} | {e['nominal_hz']:.1f} | "
                 f"{e['extended_hz']:.1f} | {e['measured_damping']:.4f} | "
                 f"{e['nominal_damping']:.4f} | {e['extended_damping']:.4f} |")
    L += ["", "## Board check: the controller estimated from the same data against the design", "",
          "| speed (rpm) | median relative error | chi2/dof | sign | ok |", "|---|---|---|---|---|"]
    for c in d.controller_check:
        L.append(f"| {c['speed_rpm']:g} | {c['median_rel_error']:.3g} | {c['chi2_per_dof']:.3g} | "
                 f"{c['sign']:+d} | {'yes' if c['ok'] else 'NO'} |")
    if d.design_effect:
        L += ["", "## What the extension changes for the design", ""]
        de = d.design_effect
        if "note" in de:
            L.append(de["note"])
        else:
            L += ["| model | stable fc1 band at 0 rpm (Hz) | flag branch over speed (Hz, zeta) |",
                  "|---|---|---|"]
            for name in ("nominal", "extended"):
                row = de[name]
                band = row["stable_fc1_band_hz"]
                bs = f"{band[0]:.1f} - {band[1]:.1f}" if isinstance(band, list) else str(band)
                fl = "; ".join(f"{x['speed_rpm']:g} rpm: {x['freq_hz']:.1f} Hz, {x['damping_ratio']:.4f}"
                               if "freq_hz" in x else f"{x['speed_rpm']:g} rpm: {x['error']}"
                               for x in row["flag_branch"])
                L.append(f"| {name} | {bs} | {fl} |")
    L += ["", "## Overlays", ""]
    L += [f"![{f}]({f})" for f in figs]
    L += ["", "`extended.toml` holds the extended config: `amb-codesign analyze --config "
          "extended.toml` and `amb-codesign firmware --config extended.toml` re-design on it.", ""]
    return "\n".join(L)


def write_report(d: Diagnosis, out_dir: str | Path, source: str) -> Path:
    """Write the report files (see the module doc) into ``out_dir``."""
    out = Path(out_dir)
    with atomic_dir(out) as tmp:
        figs = []
        for s in d.data.speeds:
            name = f"frf_{s.speed_rpm:g}rpm.png"
            (tmp / name).write_bytes(_figure(d, s))
            figs.append(name)
        (tmp / "diagnosis.md").write_text(_markdown(d, source, figs), encoding="utf-8")
        (tmp / "extended.toml").write_text(extended_toml_text(d), encoding="utf-8")
        (tmp / "diagnosis.json").write_text(json.dumps(_clean(d.to_json()), indent=1) + "\n",
                                            encoding="utf-8")
    return out


def _clean(obj):
    """JSON-safe: NaN/inf become null (strict JSON has neither)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (np.floating, np.integer)):
        return _clean(obj.item())
    return obj


def write_summary_report(res, out_dir: str | Path) -> Path:
    """The summary form's report: ``diagnosis.md``, ``extended.toml``, ``diagnosis.json``."""
    from .summary import SUMMARY_METRIC
    out = Path(out_dir)
    L = ["# Diagnosis of a summary of measured numbers", "",
         f"Source: {res.meta.get('source', '')}", "",
         f"**Cause: `{res.cause}`**" + (f" ({', '.join(f'{k} = {v:.5g}' for k, v in res.parameters.items())})"
                                        if res.parameters else ""), "",
         f"- error (design model on the board) = {res.error_nominal:.4g}, error (extended) = "
         f"{res.error_extended:.4g}, gain = {res.error_nominal / res.error_extended:.4g}",
         f"- error of the same rotor under an ideal continuous controller = "
         f"{res.errors['continuous']:.4g}",
         f"- metric: {SUMMARY_METRIC}", "",
         "| quantity | measured | sigma | board (design model) | ideal continuous | extended | note |",
         "|---|---|---|---|---|---|---|"]
    for i, q in enumerate(res.quantities):
        L.append(f"| {q.name} | {q.value:g} {q.unit} | {q.sigma:g} | {res.predictions['board'][i]:.1f} | "
                 f"{res.predictions['continuous'][i]:.1f} | {res.predictions['extended'][i]:.1f} | "
                 f"{q.note} |")
    L += ["", "## Largest discrepancies (design model on the board)", ""]
    for n, v, p, z in res.discrepancies()[:4]:
        L.append(f"- {n}: measured {v:g}, predicted {p:.1f} ({z:+.1f} sigma)")
    L += ["", "## Candidates (fitted on the board model)", "", "| cause | parameters | error |",
          "|---|---|---|"]
    for c in res.candidates:
        L.append(f"| {c['cause']} | {', '.join(f'{k} = {v:.5g}' for k, v in c['parameters'].items())} "
                 f"| {c['error']:.4g} |")
    L += [""] + [f"> {n}" for n in res.notes] + [""]
    with atomic_dir(out) as tmp:
        (tmp / "diagnosis.md").write_text("\n".join(L), encoding="utf-8")
        head = (f"extended config written by amb-codesign diagnose (summary form)\ncause: {res.cause}"
                + "".join(f"\n{k} = {v:.6g}" for k, v in res.parameters.items()))
        (tmp / "extended.toml").write_text(to_toml(res.extended, header=head), encoding="utf-8")
        (tmp / "diagnosis.json").write_text(json.dumps(_clean(res.to_json()), indent=1) + "\n",
                                            encoding="utf-8")
    return out
