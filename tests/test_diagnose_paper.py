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
import math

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


def test_a_summary_is_compared_with_the_papers_structure(tmp_path):
    """The paper's board ran the paper's structure: a summary is compared with
    paper_design(cfg), never with the config's own (synthesized) controller, unless it says
    controller = "config"."""
    from codegen.config import default_config, paper_design
    from hil.ident.summary_model import summary_design
    cfg = default_config()
    q = '[[quantity]]\nname = "a"\nwhat = "flag_frequency"\nvalue = 1\nsigma = 1\n'
    for head, want in (("", paper_design(cfg)), ('controller = "paper"\n', paper_design(cfg)),
                       ('controller = "config"\n', cfg)):
        (tmp_path / "s.toml").write_text(f'kind = "summary"\n{head}{q}')
        _, meta = read_summary(tmp_path / "s.toml")
        assert summary_design(cfg, meta) == want, head
    assert paper_design(cfg) != cfg                # the default is the synthesized design
    _, meta = read_summary(MEASUREMENTS_PATH)
    assert meta["controller"] == "paper"


def _q(name, what, value, sigma, **params):
    from codegen.paper import Quantity
    return Quantity(name, what, value, sigma, "Hz", "", params)


def test_band_width_near_the_measured_centre():
    """_band_width: the measured width and its sigma, the width of the fit, the widest band of
    every model seen and the widest centred within NEAR_SIGMAS sigma of the measured centre
    (models without the band skipped); None for a group that is not a band's two edges."""
    from hil.ident.summary import NEAR_SIGMAS, _band_width
    qs = [_q("f", "flag_frequency", 1100.0, 3.0),
          _q("lo", "optimum_fc1_band", 1060.0, 10.0, edge="lo"),
          _q("hi", "optimum_fc1_band", 1120.0, 10.0, edge="hi")]
    sc = 0.5 * math.hypot(10.0, 10.0)              # the centre's sigma
    seen = [[0.0, 1080.0, 1090.0],                 # 10 Hz at the centre
            [0.0, 1090.0 - NEAR_SIGMAS * sc - 30.0, 1090.0 - NEAR_SIGMAS * sc],
            [0.0, 1300.0, 1500.0],                 # 200 Hz far away
            [0.0, math.nan, 1120.0]]               # no band
    w = _band_width(qs, ("lo", "hi"), [0.0, 1050.0, 1057.0], seen)
    assert w["measured"] == 60.0 and w["sigma"] == pytest.approx(math.hypot(10.0, 10.0))
    assert w["predicted"] == pytest.approx(7.0)
    assert w["models"] == 3 and w["widest"] == pytest.approx(200.0)
    # the second band (30 Hz) is centred 15 Hz beyond the edge of "near"
    assert w["models_near"] == 1 and w["widest_near"] == pytest.approx(10.0)
    seen[1] = [0.0, seen[1][1] + 15.001, seen[1][2] + 15.001]   # now centred just inside
    w = _band_width(qs, ("lo", "hi"), [0.0, 1050.0, 1057.0], seen)
    assert w["models_near"] == 2 and w["widest_near"] == pytest.approx(30.0)
    assert _band_width(qs, ("f",), [0.0, 0.0, 0.0], seen) is None


def test_a_fit_of_some_numbers_predicts_only_them():
    """Fitter.fit_lm(only=...): the least squares sees only those numbers (a fitter of them
    alone), the fit's z covers every number (one prediction of all at the result), and the
    partial predictions are counted."""
    from hil.ident.summary_fit import Fitter, family
    from hil.ident.summary_model import ModelPoint, summary_design
    from codegen.config import default_config
    qs, meta = read_summary(MEASUREMENTS_PATH)
    design = summary_design(default_config(), meta)
    delay = next(p for p in family(design) if p.label == "delay")
    fitter = Fitter(ModelPoint.of(design), qs)
    only = ("residual_env_0rpm",)
    fit = fitter.fit_lm("delay", [delay], [(0.3,)], max_nfev=6, only=only)
    sub = fitter._subset(only)
    assert [q.name for q in sub.qs] == list(only) and sub.predictions > 1
    assert fitter.predictions == sub.predictions + 1
    assert len(fit.z) == len(qs) and all(math.isfinite(p) for p in fit.pred)
    k = [q.name for q in qs].index(only[0])
    assert fit.pred[k] == pytest.approx(sub.predict([delay], fit.u)[0], abs=1e-9)
    assert abs(fit.z[k]) < abs(fitter.z([delay], [0.3])[k])    # the fit improved its number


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
