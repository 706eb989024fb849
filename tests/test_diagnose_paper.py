"""The paper's measured numbers (codegen.paper, codegen/data/paper_measurements.toml) through
`diagnose --paper`: every measured number predicted by both models, the discrepancies ranked, and
today's verdict pinned: `unexplained`, the design model's error and the best single candidate
(an extra loop delay) with its error. Issue 12 changes the model and updates the pin.

Tolerances, measured from the code: the design model's error is deterministic (band edges
interpolated on the table grid; rel 1e-4 is far above any platform's rounding); the candidate's
fit stops within its ``xatol`` of 0.5 us, and within +-0.5 us of the optimum its error moves by
up to 0.087 (the optimum band's edge steps by the 5 Hz table step near 167.0 us: 5.436 at
167.2 us, 5.524 at 166.7 us): delay within 1 us, error within 0.1."""
import json

import pytest

from codegen.cli import main
from codegen.paper import MEASURED, MEASUREMENTS_PATH
from hil.ident.summary_model import read_summary

PIN = {"cause": "unexplained", "error_nominal": 29.21, "best_candidate": "delay",
       "delay_s": 167.2e-6, "error_extended": 5.436}


def test_the_summary_reader_gives_the_papers_numbers():
    """read_summary (validated, conditions normalized) and codegen.paper.MEASURED are the same
    numbers of the same file."""
    qs, meta = read_summary(MEASUREMENTS_PATH)
    assert meta["kind"] == "summary"
    assert [q.name for q in qs] == list(MEASURED)
    for q in qs:
        m = MEASURED[q.name]
        assert (q.what, q.value, q.sigma, q.unit) == (m.what, m.value, m.sigma, m.unit)
        for key, v in m.params.items():
            assert q.get(key) == (tuple(v) if isinstance(v, list) else v), (q.name, key)


@pytest.mark.slow
def test_paper_summary_through_diagnose(capsys, tmp_path):
    assert main(["diagnose", "--paper", "--json", "--out", str(tmp_path / "rep")]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["kind"] == "summary"
    got = {q["name"]: q for q in js["quantities"]}
    assert list(got) == list(MEASURED)
    for q in got.values():                     # every measured number, predicted by both
        assert q["predicted_board"] is not None and q["unit"]
        assert "predicted_continuous" in q
    z = [abs(d["z"]) for d in js["largest_discrepancies"]]
    assert z == sorted(z, reverse=True)
    assert js["largest_discrepancies"][0]["name"] == "stable_band_lo"
    assert js["model_errors"]["board"] == pytest.approx(js["error_nominal"])
    assert js["gain"] == pytest.approx(js["error_nominal"] / js["error_extended"])
    # today's verdict, pinned
    assert js["cause"] == PIN["cause"]
    assert js["error_nominal"] == pytest.approx(PIN["error_nominal"], rel=1e-4)
    assert js["best_candidate"] == PIN["best_candidate"]
    assert js["parameters"]["delay_s"] == pytest.approx(PIN["delay_s"], abs=1e-6)
    assert js["error_extended"] == pytest.approx(PIN["error_extended"], abs=0.1)
    md = (tmp_path / "rep" / "diagnosis.md").read_text()
    assert "the best model found, delay" in md
    assert (tmp_path / "rep" / "extended.toml").exists()
