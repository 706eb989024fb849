"""The formats of the identification side for docs/formats.md: the measurement set (what
``rig`` writes and ``diagnose`` reads) and the diagnosis's JSON, from the names and limits the
code defines (:func:`hil.ident.measurement.columns`, the candidate causes and their
parameters, the metric). :func:`codegen.docs` collects this through the ``diagnose`` command
module's ``doc_formats``."""
from __future__ import annotations

from codegen.config import default_config

from .candidates import candidates
from .diagnose import METRIC
from .summary import SUMMARY_METRIC
from .measurement import I_LIMIT_A, MIN_SEGMENTS, TOML_NAME, X_LIMIT_M, columns

__all__ = ["formats"]

# What the keys of `diagnose --json` hold (its writer: hil.ident.diagnose.Diagnosis.to_json).
JSON_KEYS = {
    "cause": "the diagnosed cause: a name of the table below, two joined by `+` (no single "
             "cause explains the data, the pair does), `none` (the design model explains the "
             "data within its noise) or `unexplained`",
    "parameters": "the fitted parameters of the cause, SI, under their config key names",
    "error_nominal": "error of the design model, in `metric`",
    "error_extended": "error of the model with the cause applied, in `metric`",
    "gain": "error_nominal / error_extended",
    "metric": "what the errors measure (text)",
    "candidates": "every cause tried: `cause`, `parameters`, `error`, `score` (BIC), "
                  "`delta_chi2`, `significant`",
    "best_candidate": "(cause `unexplained` only) the best single candidate",
    "combination": "(when a pair was fitted) `causes`, `parameters`, `error`, `score`",
    "ties": "(when present) causes the data cannot tell apart, with the data that would",
    "warnings": "(when present) what limited the diagnosis, e.g. lines the excitation check "
                "dropped",
    "speeds_rpm": "the speeds of the runs",
    "n_lines": "frequency lines used, over all speeds",
    "controller_check": "whether the controller recorded in the set matches the design config",
    "env": "the measured ENV mode against the model's",
    "design_effect": "(when present) what the extended model changes in the design",
    "fit_time_s": "time the fit took, s",
}


def formats() -> str:
    """Markdown: the measurement set and the diagnosis JSON."""
    cols = columns()
    cand = candidates(default_config())
    out = ["## Measurement set", "",
           f"What `amb-codesign rig --out DIR` writes and `amb-codesign diagnose DIR` reads: a "
           f"directory with `{TOML_NAME}` and one CSV per run, nothing else.", "",
           "```toml", "fs_hz = 10000.0            # sample rate, Hz", "",
           "[[run]]", 'file = "run_0rpm.csv"      # a CSV in the same directory',
           "speed_rpm = 0.0            # constant rotor speed of the run, rpm",
           "notch_index = 19           # optional: the notch-table entry in use", "",
           "[controller]               # optional: which controller ran (rig always writes it)",
           'config_hash = "598ddc6805d0610e"   # the firmware banner\'s config hash',
           'coefficients = "coefficients.json" # a copy of the firmware\'s table, in the set',
           "```", "",
           "Each CSV has a header row with at least these columns, in any order (extra columns "
           "are ignored):", "", "```text", ", ".join(cols), "```", "",
           "Row k is sample k, `t_s = k / fs_hz`: `x_*` the sensor reading of that sample (m), "
           "`i_*` the total current command computed from it (A: controller output plus "
           "excitation), `u_*` the injected excitation part of `i_*` (A). Excitation may be on "
           "one channel or several at once; `diagnose` needs it stationary and broadband "
           "(random noise or a random-phase multisine on every line) and refuses line spectra "
           "and sweeps.", "",
           f"Refused with exit code 2 and the file, row and column named: a missing or unlisted "
           f"file, a missing column, a cell that is not a finite number, `t_s` not uniform or "
           f"not matching `fs_hz`, `|x| > {X_LIMIT_M:g} m` or `|i| > {I_LIMIT_A:g} A` (units "
           f"mixed up), constant `u_*` (no excitation), a record shorter than {MIN_SEGMENTS} "
           f"Welch segments at the requested resolution.", "",
           "A summary set (measured numbers instead of records, e.g. "
           "`codegen/data/paper_measurements.toml`) is a TOML file with `kind = \"summary\"`; "
           "`diagnose` takes it in place of a directory.", "",
           "## diagnose --json", "",
           "`amb-codesign diagnose DIR --json` prints exactly one JSON object on stdout:", "",
           "| key | meaning |", "|---|---|"]
    out += [f"| `{k}` | {v} |" for k, v in JSON_KEYS.items()]
    out += ["", f"`metric` for a measurement set: {METRIC}.", "",
            f"For a summary set the object has `kind = \"summary\"`, `quantities`, "
            f"`model_errors`, `largest_discrepancies` and `notes` as well; its metric: "
            f"{SUMMARY_METRIC}.", "",
            "The causes and the parameters each reports (its config keys):", "",
            "| cause | parameters |", "|---|---|"]
    out += [f"| `{c.cause}` | {', '.join(f'`{n}`' for n in c.names)} |" for c in cand]
    out += ["", "`diagnose --out DIR` writes `diagnosis.md` with PNG overlays and "
            "`extended.toml` (see above)."]
    return "\n".join(out) + "\n"
