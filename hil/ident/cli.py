"""``amb-codesign diagnose MEASUREMENT_DIR [--config FILE] [--json] [--out DIR]``.

MEASUREMENT_DIR is a measurement set (docs/formats.md) or a summary of measured numbers
(a TOML with ``kind = "summary"``, e.g. ``codegen/data/paper_measurements.toml``; the directory or
the file). ``--config`` is the design model (default: the built-in config). ``--json`` prints
exactly one JSON object on stdout; ``--out DIR`` writes the Markdown report with PNG overlays
and ``extended.toml``.
"""
from __future__ import annotations

import json
import sys

from codegen.cli_basic import add_config_arg
from codegen.config import load_config
from codegen.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("diagnose", help="what the design model gets wrong: measured vs predicted, "
                                        "the cause, the extended model, the gain")
    p.add_argument("measurement", metavar="MEASUREMENT_DIR",
                   help="measurement set directory (or a summary TOML, kind = \"summary\")")
    add_config_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout (docs/formats.md)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write diagnosis.md, PNG overlays and extended.toml here")
    p.add_argument("--resolution-hz", type=float, default=5.0, metavar="DF",
                   help="FRF line spacing, Hz (default 5; finer needs longer records)")
    p.set_defaults(func=_diagnose)


def doc_formats() -> str:
    """The measurement set and the diagnosis JSON, for docs/formats.md (codegen.docs)."""
    from .docs import formats
    return formats()


def _diagnose(args) -> int:
    from hil.ident.diagnose_report import _clean
    from hil.ident.measurement import is_summary
    cfg = load_config(args.config)
    if not (args.resolution_hz > 0 and args.resolution_hz < cfg.controller.fs_hz / 16):
        raise InputError(f"--resolution-hz {args.resolution_hz:g}: allowed (0, fs/16 = "
                         f"{cfg.controller.fs_hz / 16:g}) Hz")
    if is_summary(args.measurement):
        from hil.ident.diagnose import diagnose_summary
        from hil.ident.diagnose_report import write_summary_report
        res = diagnose_summary(args.measurement, cfg)
        if args.out:
            write_summary_report(res, args.out)
        if args.json:
            json.dump(_clean(res.to_json()), sys.stdout)
            sys.stdout.write("\n")
        else:
            sys.stdout.write(res.text())
        return 0
    from hil.ident.diagnose import diagnose_path
    from hil.ident.diagnose_report import write_report
    d = diagnose_path(args.measurement, cfg, args.resolution_hz)
    if args.out:
        write_report(d, args.out, str(args.measurement))
    if args.json:
        json.dump(_clean(d.to_json()), sys.stdout)
        sys.stdout.write("\n")
    else:
        p = ", ".join(f"{k} = {v:.5g}" for k, v in d.parameters.items())
        print(f"cause: {d.cause}" + (f" ({p})" if p else ""))
        print(f"error_nominal {d.error_nominal:.4g}, error_extended {d.error_extended:.4g}, "
              f"gain {d.gain:.4g} (1 = within the noise)")
        for w in d.warnings:
            print(f"warning: {w}")
        for n in d.notes:
            print(f"note: {n}")
        for c in d.candidates:
            pp = ", ".join(f"{k} = {v:.4g}" for k, v in c.parameters.items())
            print(f"  {c.cause:20s} error {c.error:9.4g}  dchi2 {c.lr:11.4g}  "
                  f"{'significant' if c.significant else '-':11s}  {pp}")
        if args.out:
            print(f"report: {args.out}/diagnosis.md, extended config: {args.out}/extended.toml")
    return 0
