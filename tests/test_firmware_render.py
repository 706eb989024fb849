"""Generated files: determinism, banner, ABI guard, coefficients.json (docs/formats.md),
CSV = JSON, design.json, strict compilation of every file, and the `firmware` command."""
from __future__ import annotations

import csv
import io
import json
import re
import shutil
import subprocess
import sys

import pytest

from codegen import __version__
from codegen.cli import main as cli_main
from codegen.config import config_hash, default_config
from codegen.render import GENERATED_FILES, RUNTIME_ABI, RUNTIME_DIR, render_firmware
from hil.target.build import STRICT_FLAGS, BuildError, build_executable


def test_byte_identical_and_banner(tmp_path, firmware_build):
    cfg = default_config()
    render_firmware(cfg, tmp_path / "a")
    render_firmware(cfg, tmp_path / "b")
    for name in GENERATED_FILES:
        a = (tmp_path / "a" / name).read_bytes()
        assert a == (tmp_path / "b" / name).read_bytes(), name
        assert a == (firmware_build.generated_dir / name).read_bytes(), name
    for name in ("amb_config.h", "amb_tables.c"):
        text = (tmp_path / "a" / name).read_text()
        assert f"amb-codesign {__version__}" in text and config_hash(cfg) in text
        assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text)   # no timestamp
    # another config gives other files, with its own hash
    cfg2 = cfg.replace(notch={"fc1_hz": 1100.0})
    render_firmware(cfg2, tmp_path / "c")
    assert config_hash(cfg2) in (tmp_path / "c" / "amb_tables.c").read_text()
    assert (tmp_path / "c" / "amb_tables.c").read_bytes() != (tmp_path / "a" / "amb_tables.c").read_bytes()


def test_coefficients_json_matches_interface(firmware_build):
    qd, cfg = firmware_build.qd, firmware_build.config
    d = json.loads((firmware_build.generated_dir / "coefficients.json").read_text())
    assert list(d) == ["fs_hz", "channels", "default_index", "notch_table"]
    assert d["fs_hz"] == 10000.0 and d["channels"] == ["xa", "xb", "ya", "yb"]
    assert d["default_index"] == 19
    grid = cfg.notch.table_fc1_hz()
    assert [e["fc1_hz"] for e in d["notch_table"]] == grid == [1000.0 + 5 * i for i in range(51)]
    assert d["notch_table"][19]["fc1_hz"] == 1095.0
    for i, e in enumerate(d["notch_table"]):
        assert list(e) == ["index", "fc1_hz", "sections"] and e["index"] == i
        assert len(e["sections"]) == cfg.notch.grades
        for s in e["sections"]:
            assert list(s) == ["b", "a", "b_int", "a_int", "frac_bits"]
            f = s["frac_bits"]
            assert s["a"][0] == 1.0 and s["a_int"][0] == 2 ** f
            assert s["b_int"][2] == s["b_int"][0] and s["b"][2] == s["b"][0]
            for x, xi in zip(s["b"] + s["a"], s["b_int"] + s["a_int"]):
                assert isinstance(xi, int) and abs(xi) < 2 ** 31
                assert abs(xi / 2 ** f - x) <= 2.0 ** -(f + 1)
    # the C table holds the same integers (b0, b1, -a1, -a2)
    c = (firmware_build.generated_dir / "amb_tables.c").read_text()
    s = d["notch_table"][7]["sections"][0]
    assert f"{{ {s['b_int'][0]}, {s['b_int'][1]}, {-s['a_int'][1]}, {-s['a_int'][2]} }}" in c


def test_csv_equals_json_and_design_json(firmware_build):
    gen = firmware_build.generated_dir
    d = json.loads((gen / "coefficients.json").read_text())
    rows = list(csv.DictReader(io.StringIO((gen / "coefficients.csv").read_text())))
    assert len(rows) == sum(len(e["sections"]) for e in d["notch_table"])
    for r in rows:
        s = d["notch_table"][int(r["index"])]["sections"][int(r["section"])]
        assert float(r["fc1_hz"]) == d["notch_table"][int(r["index"])]["fc1_hz"]
        assert [float(r[k]) for k in ("b0", "b1", "b2")] == s["b"]
        assert [float(r[k]) for k in ("a1", "a2")] == s["a"][1:]
        assert [int(r[k]) for k in ("b0_int", "b1_int", "b2_int")] == s["b_int"]
        assert [int(r[k]) for k in ("a1_int", "a2_int")] == s["a_int"][1:]
    design = json.loads((gen / "design.json").read_text())
    assert design["config_hash"] == config_hash(firmware_build.config)
    assert design["input_shift"] == firmware_build.qd.input_shift
    assert len(design["report"]) == 51
    rep = list(csv.DictReader(io.StringIO((gen / "quantization_report.csv").read_text())))
    assert [float(r["null_shift_hz"]) for r in rep] == [r["null_shift_hz"] for r in design["report"]]


def _gcc(args, cwd):
    return subprocess.run(["gcc", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not found")
def test_every_file_compiles_with_strict_flags(firmware_build, tmp_path):
    gen = firmware_build.generated_dir
    for src in sorted(RUNTIME_DIR.glob("*.c")) + sorted(gen.glob("*.c")):
        p = _gcc([*STRICT_FLAGS, f"-I{RUNTIME_DIR}", f"-I{gen}", "-c", str(src), "-o",
                  str(tmp_path / (src.stem + ".o"))], tmp_path)
        assert p.returncode == 0, p.stderr
        assert p.stderr == ""
    # a caller including amb_ctrl.h only: static allocation, the macros of docs/c_api.md
    main = tmp_path / "caller.c"
    main.write_text(
        '#include "amb_ctrl.h"\n'
        "static amb_ctrl_t ctrl;\n"
        "int main(void) {\n"
        "    int32_t adc[AMB_N_CHANNELS] = {100, -100, 0, 32767};\n"
        "    int32_t dac[AMB_N_CHANNELS];\n"
        "    double fs = AMB_FS_HZ, a = AMB_ADC_M_PER_LSB, d = AMB_DAC_A_PER_LSB;\n"
        "    amb_ctrl_init(&ctrl);\n"
        "    if (amb_ctrl_set_notch(&ctrl, AMB_NOTCH_TABLE_LEN) == 0) return 1;\n"
        "    if (amb_ctrl_set_notch(&ctrl, AMB_NOTCH_DEFAULT_INDEX) != 0) return 1;\n"
        "    amb_ctrl_step(&ctrl, adc, dac);\n"
        "    return (fs > 0 && a > 0 && d > 0 && dac[0] < 0 && dac[1] > 0) ? 0 : 1;\n"
        "}\n")
    srcs = [str(s) for s in sorted(RUNTIME_DIR.glob("*.c")) + sorted(gen.glob("*.c"))]
    p = _gcc([*STRICT_FLAGS, f"-I{RUNTIME_DIR}", f"-I{gen}", str(main), *srcs, "-o",
              str(tmp_path / "caller")], tmp_path)
    assert p.returncode == 0, p.stderr
    assert subprocess.run([str(tmp_path / "caller")]).returncode == 0


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not found")
def test_abi_guard(firmware_build, tmp_path):
    gen = tmp_path / "gen"
    shutil.copytree(firmware_build.generated_dir, gen)
    cfgh = gen / "amb_config.h"
    cfgh.write_text(cfgh.read_text().replace(f"AMB_RUNTIME_ABI != {RUNTIME_ABI}",
                                             f"AMB_RUNTIME_ABI != {RUNTIME_ABI + 1}"))
    p = _gcc([*STRICT_FLAGS, f"-I{RUNTIME_DIR}", f"-I{gen}", "-c", str(gen / "amb_tables.c"),
              "-o", str(tmp_path / "t.o")], tmp_path)
    assert p.returncode != 0 and "regenerate" in p.stderr
    with pytest.raises(BuildError, match="regenerate"):
        build_executable(gen, cache_dir=tmp_path / "cache")


def test_firmware_command(tmp_path, capsys):
    out = tmp_path / "gen"
    assert cli_main(["firmware", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "null shift" in text and "headroom" in text
    assert sorted(p.name for p in out.iterdir()) == sorted(GENERATED_FILES)
    bad = tmp_path / "bad.toml"
    bad.write_text("[notch]\ngrades = 7\n")
    assert cli_main(["firmware", "--config", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "notch.grades" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    p = subprocess.run([sys.executable, "-m", "codegen", "firmware", "--out", str(tmp_path / "y")],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "y" / "amb_config.h").read_bytes() == (out / "amb_config.h").read_bytes()
