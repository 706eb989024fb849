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

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..config import Config, config_from_dict, to_toml
from ..fileio import write_text_atomic
from ..progress import Progress
from .optimize import FREE_KEYS, model_hash

__all__ = ["Resolved", "resolve_design", "cache_dir"]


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
    env = os.environ.get("AMB_CODESIGN_CACHE")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or
                                      Path.home() / ".cache") / "amb-codesign"
    return base / "synthesis"


def _apply(cfg: Config, designed: Config) -> Config:
    """``cfg`` with the controller keys (:data:`FREE_KEYS`, the schedule, the design source)
    of ``designed``."""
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
        out = _apply(cfg, cached)
        if out.design.model_hash == h:
            return Resolved(out, "cached", cfg.design.model_hash)
    from .optimize import synthesize
    res = synthesize(cfg, progress=progress)
    out = _apply(cfg, res.config)
    write_text_atomic(path, to_toml(out, header=f"amb-codesign synthesis for model {h}"))
    return Resolved(out, "synthesized", cfg.design.model_hash)
