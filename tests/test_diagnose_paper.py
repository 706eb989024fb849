"""The paper's measured numbers (codegen/data/paper_measurements.toml) through `diagnose`: both
models predict every measured number, the discrepancies are ranked, the verdict and the gain are
consistent. The numbers themselves are the README's finding, not asserted here beyond their
structure and the fact that the design model does not explain the paper within its stated
uncertainties."""
import json
import math
import tomllib
from pathlib import Path

import pytest

from codegen.cli import main
from hil.ident.candidates import CAUSES

DATA = Path(__file__).resolve().parents[1] / "codegen" / "data" / "paper_measurements.toml"


@pytest.mark.slow
def test_paper_summary_through_diagnose(capsys, tmp_path):
    assert main(["diagnose", str(DATA), "--json", "--out", str(tmp_path / "rep")]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["kind"] == "summary"
    assert js["cause"] in CAUSES + ("none", "unexplained")
    names = [q["name"] for q in tomllib.loads(DATA.read_text())["quantity"]]
    got = {q["name"]: q for q in js["quantities"]}
    assert set(names) == set(got)
    for q in got.values():                     # every measured number, predicted by both
        assert "predicted_board" in q and "predicted_continuous" in q and q["unit"]
    z = [abs(d["z"]) for d in js["largest_discrepancies"]]
    assert z == sorted(z, reverse=True) and z[0] > 3
    assert js["model_errors"]["board"] == pytest.approx(js["error_nominal"])
    assert js["gain"] == pytest.approx(js["error_nominal"] / js["error_extended"])
    assert js["error_nominal"] > 3             # the design model misses the paper's numbers
    assert math.isfinite(js["model_errors"]["continuous"])
    assert (tmp_path / "rep" / "extended.toml").exists()
