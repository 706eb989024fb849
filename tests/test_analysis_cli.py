"""The analyze and calibrate commands end to end (quick grids)."""
import subprocess
import sys

import pytest

from codegen import analysis as an
from codegen.cli import main
from codegen.config import default_config, load_config

FIGS = ("fig6_kv_locus.png", "fig7_kk_locus.png", "fig8_fc1_locus.png",
        "fig13_damping_vs_fc1.png",
        "fig9_speed_no_notch.png", "fig11_default.png", "fig11_calibrated.png", "whirl.png")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("analysis")
    assert main(["analyze", "--out", str(out), "--quick"]) == 0
    return out


def test_analyze_writes_the_report_folder(report):
    for name in FIGS + ("report.md", "table1.md", "calibrated.toml"):
        p = report / name
        assert p.is_file() and p.stat().st_size > 0, name
    for name in FIGS:
        assert (report / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (report / "report.md").read_text()
    for name in FIGS:
        assert f"]({name})" in text
    t1 = (report / "table1.md").read_text()
    for fc1 in ("1040", "1090", "1140", "1190"):
        assert f"| {fc1} |" in t1


def test_calibrated_config_is_accepted_and_reproduces_f_p1(report):
    cal = load_config(report / "calibrated.toml")
    d = default_config()
    assert cal.rotor.kk_Nm_per_rad != d.rotor.kk_Nm_per_rad
    # everything but kk and kv is the input config
    assert cal.replace(rotor={"kk_Nm_per_rad": d.rotor.kk_Nm_per_rad,
                              "kv_Nms_per_rad": d.rotor.kv_Nms_per_rad}) == d
    f = an.env_pole(cal.replace(notch={"grades": 0}), 0.0).freq_hz
    assert f == pytest.approx(1140.0, abs=0.01)
    # the report quotes the fitted kk
    assert f"{cal.rotor.kk_Nm_per_rad:.0f} Nm/rad" in (report / "report.md").read_text()
    # every command accepts it: the analysis command itself and config printing
    r = subprocess.run([sys.executable, "-m", "codegen", "config", "--config",
                        str(report / "calibrated.toml")], capture_output=True, text=True)
    assert r.returncode == 0 and "kk_Nm_per_rad" in r.stdout


def test_calibrate_command_and_bad_input(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--out", str(out), "--f-p1-hz", "1180"]) == 0
    cal = load_config(out)
    f = an.env_pole(cal.replace(notch={"grades": 0}), 0.0).freq_hz
    assert f == pytest.approx(1180.0, abs=0.01)
    assert main(["calibrate", "--out", str(out), "--band", "1120,1046"]) == 2
    assert "--band" in capsys.readouterr().err
    assert main(["calibrate", "--out", str(out), "--f-p1-hz", "9000"]) == 2


@pytest.mark.slow
def test_full_report_grids(tmp_path):
    """The full-resolution report (what `make analyze` writes)."""
    from codegen.report_analysis import build_report
    out = build_report(default_config(), tmp_path / "full")
    text = (out / "report.md").read_text()
    assert "Quick mode" not in text
    for name in FIGS:
        assert (out / name).stat().st_size > 10000
