"""The paper's published numbers, defined once.

* :data:`MEASURED`: what the paper measured on its rig (figure 2, section 4, figures 13 and 14),
  read from ``codegen/data/paper_measurements.toml``: the file ``amb-codesign diagnose`` takes as
  a summary, and the numbers the analysis report compares with. Each is a :class:`Quantity`
  with its reading uncertainty ``sigma``.
* :data:`TABLE1`: the paper's Table 1 (its own simulation: flag branch, f1 tendency, ENV
  stability per fc1), which the analysis reproduces.
* :data:`TABLE2_KK_NM_PER_RAD`, :data:`TABLE2_KV_NMS_PER_RAD`: the paper's evaluated kk and kv
  (Table 2); the built-in default config starts from them (a test checks it).

Nothing here is a result of this package: these are the paper's numbers, the acceptance tests.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

__all__ = ["Quantity", "MEASURED", "TABLE1", "TABLE1_FC1_HZ", "TABLE2_KK_NM_PER_RAD",
           "TABLE2_KV_NMS_PER_RAD", "FIG8_STABLE_BAND_HZ", "MEASUREMENTS_PATH", "measured",
           "load_summary_toml"]

TABLE2_KK_NM_PER_RAD = 540000.0
TABLE2_KV_NMS_PER_RAD = 0.8
# Fig. 8 (its simulation, section 4): the stable fc1 band at kv = 0.8 Nms/rad, standstill (Hz).
FIG8_STABLE_BAND_HZ = (1040.0, 1150.0)

# Table 1: fc1 (Hz) -> (flag branch, f1 tendency, ENV stability), as printed.
TABLE1: dict[float, tuple[str, str, str]] = {
    1190.0: ("branch 4", "f1 < fp1, downward", "unstable"),
    1140.0: ("branch 4", "f1 < fp1, downward", "stable below 8400 rpm"),
    1090.0: ("branch 4 -> 2 at 15000 rpm", "downward -> upward", "stable over the whole range"),
    1040.0: ("branch 2", "f1 > fp1, upward", "stable below 19500 rpm"),
}
TABLE1_FC1_HZ = tuple(sorted(TABLE1))


@dataclass(frozen=True)
class Quantity:
    """One measured number of the paper.

    ``what`` names what a model computes for it (the schema is in the data file's header),
    ``value`` and ``sigma`` are in ``unit``; ``params`` holds the conditions (``speed_rpm``,
    ``fc1_hz``, ``grades``, ``edge``, ``speeds``, ``amplitude_db``).
    """
    name: str
    what: str
    value: float
    sigma: float
    unit: str
    note: str
    params: Mapping[str, Any]

    def get(self, key: str, default: Any = None) -> Any:
        return self.params.get(key, default)


def _data_path() -> Path:
    return Path(str(resources.files(__package__).joinpath("data", "paper_measurements.toml")))


MEASUREMENTS_PATH = _data_path()


def load_summary_toml(path: str | Path) -> dict[str, Any]:
    """The raw TOML of a summary file (``kind = "summary"``)."""
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def _quantities(data: Mapping[str, Any]) -> dict[str, Quantity]:
    out = {}
    for q in data.get("quantity", []):
        rest = {k: v for k, v in q.items()
                if k not in ("name", "what", "value", "sigma", "unit", "note")}
        out[q["name"]] = Quantity(q["name"], q["what"], float(q["value"]), float(q["sigma"]),
                                  q.get("unit", ""), q.get("note", ""), rest)
    return out


MEASURED: dict[str, Quantity] = _quantities(load_summary_toml(MEASUREMENTS_PATH))


def measured(name: str) -> Quantity:
    """One of :data:`MEASURED` by name (``f_p1``, ``stable_band_lo``, ``residual_env_0rpm``, ...)."""
    try:
        return MEASURED[name]
    except KeyError:
        raise KeyError(f"no measured quantity {name!r}; known: {', '.join(MEASURED)}") from None
