"""The ``sil`` command writes its Markdown report with the plots, atomically."""
import subprocess
import sys


def test_sil_command_quick_report(tmp_path):
    out = tmp_path / "sil"
    r = subprocess.run([sys.executable, "-m", "codegen", "sil", "--quick", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    md = (out / "sil_report.md").read_text()
    for png in ("env_impulse.png", "sensitivity.png", "fig2_fig14a.png", "speed_scan.png",
                "fig13.png", "recovery.png", "rig_plant.png"):
        assert (out / png).stat().st_size > 1000
        assert f"({png})" in md
    from codegen import analysis
    from codegen.config import default_config
    f_env = analysis.flag_branch(default_config(), 0.0).freq_hz
    assert md.count(f"{f_env:.2f}") >= 2     # the ENV of the default design, SIL and analysis
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []


def test_sil_command_bad_config_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[notch]\nfc1_hzz = 1000.0\n")
    r = subprocess.run([sys.executable, "-m", "codegen", "sil", "--config", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "fc1_hzz" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
