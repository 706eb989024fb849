"""The package as a stranger installs it: build a wheel (not editable), install it in a fresh
venv, and run ``firmware``, ``sil --quick`` and ``rig`` from an empty temporary directory, far
from the checkout. The templates, the runtime C, the SIL's C sources and the data must come
from the installed package, not from the source tree.

The fresh venv gets the wheel alone (``--no-deps``); its third-party dependencies (numpy,
scipy, ...) are the test venv's, made visible by a plain path entry. A path entry does not run
the ``.pth`` hooks of that directory, so the editable install of the checkout stays invisible
(asserted: every module of ours is imported from the fresh venv).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# one worker builds the wheel for both tests (under xdist two module fixtures on two workers
# built it at once in the same source tree: setuptools' build/bdist.* collided)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("install")]


def _run(cmd, cwd, env=None, timeout=600):
    p = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert p.returncode == 0, f"{' '.join(map(str, cmd))} -> {p.returncode}\n{p.stdout}\n{p.stderr}"
    return p


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    work = tmp_path_factory.mktemp("install")
    dist = work / "dist"
    p = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", dist, ROOT], cwd=work)
    warnings = [ln for ln in (p.stdout + p.stderr).splitlines()
                if "warn" in ln.lower() and "byte-compiling is disabled" not in ln]
    assert not warnings, "the build prints warnings:\n" + "\n".join(warnings[:20])
    (wheel,) = dist.glob("amb_codesign-*.whl")
    venv = work / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=work)
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index",
          "--quiet", wheel], cwd=work)
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=work).stdout.strip())
    (site / "_amb_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run_dir = work / "run"
    run_dir.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["AMB_CODESIGN_CACHE"] = str(work / "cache")
    return dict(wheel=wheel, venv=venv, py=py, site=site, cwd=run_dir, env=env)


def test_wheel_ships_the_data_and_nothing_generated(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    for need in ("firmware/templates/amb_tables.c.j2", "firmware/templates/amb_config.h.j2",
                 "firmware/runtime/amb_ctrl.h", "firmware/runtime/amb_ctrl.c",
                 "hil/sim/csrc/sil_loop.c", "hil/sim/csrc/sil_loop.h",
                 "hil/target/csrc/amb_host.c", "codegen/default_config.toml",
                 "codegen/data/paper_measurements.toml"):
        assert need in names, f"{need} missing from the wheel"
    assert not [n for n in names if n.startswith(("firmware/generated", "tests/", "bench/"))]


def test_modules_come_from_the_fresh_venv(installed):
    out = _run([installed["py"], "-c",
                "import json, codegen, firmware, hil.sim.sil, hil.ident.diagnose;"
                "print(json.dumps([m.__file__ for m in (codegen, firmware, hil.sim.sil,"
                " hil.ident.diagnose)]))"], cwd=installed["cwd"], env=installed["env"]).stdout
    for f in json.loads(out):
        assert Path(f).resolve().is_relative_to(installed["site"].resolve()), f


def test_firmware_sil_and_rig_run_from_the_wheel(installed):
    exe = installed["venv"] / "bin" / "amb-codesign"
    cwd, env = installed["cwd"], installed["env"]
    _run([exe, "firmware", "--out", "gen"], cwd, env)
    assert (cwd / "gen" / "amb_tables.c").is_file() and (cwd / "gen" / "coefficients.json").is_file()
    _run([exe, "rig", "--out", "m", "--speeds", "0", "--duration-s", "0.5"], cwd, env)
    assert (cwd / "m" / "measurement.toml").is_file()
    _run([exe, "sil", "--quick", "--out", "s"], cwd, env, timeout=900)
    assert (cwd / "s" / "sil_report.md").is_file()
