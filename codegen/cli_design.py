"""``design``: synthesize the controller for a config and report it beside the paper's design.

* ``amb-codesign design [--config FILE] --out DIR [--quick] [--seed N]`` runs the synthesis
  (:mod:`codegen.synthesis.optimize`) and writes ``DIR/designed.toml`` (the config with the
  synthesized controller keys and ``design.method = "synthesized"``, ``design.model_hash``),
  the report ``DIR/report.md`` with its figures, and the board requirements.
* ``--assess-only``: no synthesis; the report on the design the config already pins.
* ``--baseline FILE``: the design to put beside the new one (its controller keys on the new
  config's model), e.g. the design that ran when the data behind an ``extended.toml`` were
  recorded: the report then shows the control gain of the redesign on the better model. The
  default baseline is the paper's design.

``make firmware CONFIG=DIR/designed.toml`` then builds the firmware of the synthesized design.
"""
from __future__ import annotations

from pathlib import Path

from .cli_basic import add_config_arg
from .config import config_hash, load_config, paper_design, to_toml
from .fileio import atomic_dir
from .progress import Progress


def register(sub) -> None:
    p = sub.add_parser("design", help="synthesize the controller (schedule, cross feedback, "
                                      "notch, PID) for the model and its uncertainty; report "
                                      "it beside the paper's design")
    add_config_arg(p)
    p.add_argument("--out", metavar="DIR", required=True,
                   help="folder for designed.toml and the report")
    p.add_argument("--quick", action="store_true",
                   help="a short search (two grades, few generations): a quick look")
    p.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    p.add_argument("--assess-only", action="store_true",
                   help="no synthesis: report the design the config pins")
    p.add_argument("--baseline", metavar="FILE", default=None,
                   help="config whose controller to report beside the new one, on the new "
                        "model (default: the paper's design)")
    p.set_defaults(func=_design)


def _design(args) -> int:
    from .synthesis.assess import assess
    from .synthesis.board import board_requirements
    from .synthesis.optimize import synthesize
    from .synthesis.report import render_report
    cfg = load_config(args.config)
    prog = Progress("design")
    result = None
    if args.assess_only:
        designed = cfg
    else:
        kw = dict(grades_options=(2,), maxiter=10, popsize=6) if args.quick else {}
        result = synthesize(cfg, seed=args.seed, progress=prog, **kw)
        designed = result.config
    prog.update("assessing the baseline and the new design")
    if args.baseline is None:
        paper = assess(paper_design(designed), "paper's design")
    else:
        from .synthesis.resolve import apply_controller
        base = apply_controller(designed, load_config(args.baseline))
        paper = assess(base, f"baseline ({Path(args.baseline).name})")
    synth = assess(designed, "synthesized" if result is not None else "this config's design",
                   grid=result.grid if result is not None else None)
    prog.update("board requirements")
    board = board_requirements(designed)
    prog.update("structure variants")
    from .synthesis import evaluate as E
    from .synthesis.variants import structure_variants
    grid = result.grid if result is not None else E.build_plant_grid(
        designed, synth.speeds_rpm, E.uncertainty_corners(designed))
    variants = structure_variants(designed, grid)
    with atomic_dir(args.out) as tmp:
        render_report(tmp, paper, synth, result, board, variants)
        header = (f"amb-codesign design: synthesized for model {designed.design.model_hash} "
                  f"from config {config_hash(cfg)}"
                  if result is not None else f"amb-codesign design --assess-only of config "
                                             f"{config_hash(cfg)}")
        (Path(tmp) / "designed.toml").write_text(to_toml(designed, header=header),
                                                 encoding="utf-8")
    prog.done("report written")
    g = synth.goal()
    print(f"wrote {args.out}/designed.toml and {args.out}/report.md: nominal peak "
          f"{synth.peak_nominal:.2f}, worst over the uncertainty set {synth.peak_uncertain:.2f}, "
          f"least damping {synth.zeta_worst:+.4f}; goal "
          f"{'met' if all(g.values()) else 'NOT met: ' + ', '.join(k for k, v in g.items() if not v)}")
    return 0
