"""The one controller of a config: the keys it pins, or a new synthesis when they are stale.

A config's controller keys are either pinned by hand (``design.method = "manual"``: used as
they are) or written by the synthesis for a model (``design.method = "synthesized"``,
``design.model_hash``). When the model of such a config has changed since (an
``extended.toml`` from ``diagnose`` carries a new effect; a user edited kk), the pinned keys
were made for another rotor: every command that builds the controller (firmware, analysis,
SIL, rig, diagnosis) then uses the synthesis for the config's own model, so they all agree
and a better model gives a better controller. The synthesis is cached by the model hash in
the user's cache directory (``$AMB_CODESIGN_CACHE`` or ``~/.cache/amb-codesign``), so it runs
once per model.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..config import Config, config_from_dict, to_toml
from ..fileio import user_cache_dir, write_text_atomic
from ..progress import Progress
from .optimize import FREE_KEYS, model_hash

__all__ = ["Resolved", "resolve_design", "cache_dir", "apply_controller", "load_design_config"]


@dataclass(frozen=True)
class Resolved:
    """The config whose controller every command uses, and how it came about: ``"manual"``
    (pinned by hand), ``"current"`` (synthesized for this model), ``"cached"`` or
    ``"synthesized"`` (the pinned design was stale: a synthesis for this model, from the
    cache or run now)."""
    config: Config
    how: str
    stale_hash: str = ""

    def message(self) -> str:
        if self.how in ("manual", "current"):
            return ""
        h = self.config.design.model_hash
        return (f"the config's synthesized controller was made for model {self.stale_hash}, "
                f"its model is now {h}: using the synthesis for {h} "
                f"({'from the cache' if self.how == 'cached' else 'run now'})")


def cache_dir() -> Path:
    return user_cache_dir("synthesis")


def apply_controller(cfg: Config, designed: Config) -> Config:
    """``cfg`` (its model) with the controller keys (:data:`FREE_KEYS`: notch shape and centre,
    PID corners, the schedule, the design source) of ``designed``."""
    d = designed.to_dict()
    over = {sec: (d[sec] if keys is None else {k: d[sec][k] for k in keys})
            for sec, keys in FREE_KEYS.items()}
    return cfg.replace(**over)


def resolve_design(cfg: Config, progress: Progress | None = None) -> Resolved:
    """See the module doc."""
    if cfg.design.method != "synthesized":
        return Resolved(cfg, "manual")
    h = model_hash(cfg)
    if cfg.design.model_hash == h:
        return Resolved(cfg, "current")
    path = cache_dir() / f"{h}.toml"
    if path.is_file():
        with open(path, "rb") as fh:
            cached = config_from_dict(tomllib.load(fh), source=str(path), base=cfg)
        out = apply_controller(cfg, cached)
        if out.design.model_hash == h:
            return Resolved(out, "cached", cfg.design.model_hash)
    from .optimize import synthesize
    res = synthesize(cfg, progress=progress)
    out = apply_controller(cfg, res.config)
    write_text_atomic(path, to_toml(out, header=f"amb-codesign synthesis for model {h}"))
    return Resolved(out, "synthesized", cfg.design.model_hash)


def load_design_config(path, progress: Progress | None = None) -> Config:
    """:func:`codegen.config.load_config` and :func:`resolve_design`: the config whose
    controller the firmware, the analysis, the SIL and the rig build. A stale synthesized
    design is replaced by the synthesis for the config's model, with a line on stderr saying
    so. (``diagnose`` does not use it: it fits with the controller that ran.)"""
    import sys
    from ..config import load_config
    r = resolve_design(load_config(path), progress)
    if r.message():
        print(f"amb-codesign: {r.message()}", file=sys.stderr)
    return r.config
