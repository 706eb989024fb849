"""The co-design loop closed with measured data, on the virtual rig: the true rotor's kk is 15 %
below the design model's, which the shipped design (robust to +-10 %) does not survive above
about 18000 rpm. Data recorded at 0, 6000 and 12000 rpm (where it still holds) are diagnosed
(blind: only the measurement set goes to `diagnose`), the extended model is redesigned, and the
new design is run on the same true plant: the linear loop on the truth and the compiled
firmware in the rig. The redesign must be better on the true plant: stable over the whole
schedule with a lower worst sensitivity peak."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from codegen.config import default_config, load_config, with_overrides
from codegen.synthesis.assess import assess
from codegen.synthesis.resolve import apply_controller

pytestmark = pytest.mark.slow

KK_FACTOR = 0.85


def _cli(*args, cwd):
    p = subprocess.run([sys.executable, "-m", "codegen", *map(str, args)], cwd=cwd,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return p.stdout


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    work = tmp_path_factory.mktemp("redesign")
    design = default_config()
    kk = KK_FACTOR * design.rotor.kk_Nm_per_rad
    _cli("rig", "--out", "m", "--set", f"rotor.kk_Nm_per_rad={kk!r}", "--speeds",
         "0,6000,12000", "--seed", "5", cwd=work)
    diag = json.loads(_cli("diagnose", "m", "--json", "--out", "report", cwd=work))
    _cli("design", "--quick", "--config", "report/extended.toml", "--baseline",
         "builtin:default", "--out", "redesign", cwd=work)
    truth = with_overrides(design, [f"rotor.kk_Nm_per_rad={kk!r}"])
    return dict(work=work, design=design, truth=truth, diag=diag,
                redesigned=load_config(work / "redesign" / "designed.toml"))


def test_diagnosis_names_the_stiffness(loop):
    d = loop["diag"]
    assert d["cause"] == "env_stiffness"
    kk = d["parameters"]["kk_Nm_per_rad"]
    assert kk == pytest.approx(loop["truth"].rotor.kk_Nm_per_rad, rel=0.03)
    assert d["gain"] > 2.0


def test_the_redesign_is_a_new_controller_for_the_new_model(loop):
    new, old = loop["redesigned"], loop["design"]
    assert new.design.method == "synthesized" and new.design.model_hash != old.design.model_hash
    assert new.rotor.kk_Nm_per_rad == pytest.approx(loop["diag"]["parameters"]["kk_Nm_per_rad"])
    assert (new.notch, new.schedule) != (old.notch, old.schedule)


def test_the_redesign_is_better_on_the_true_plant(loop):
    truth = loop["truth"]
    before = assess(apply_controller(truth, loop["design"]), "before", campbell=False)
    after = assess(apply_controller(truth, loop["redesigned"]), "after", campbell=False)
    # on the true rotor (its nominal row: the truth itself)
    assert before.zeta_min[0].min() < 0.0 < after.zeta_min[0].min()
    assert after.peak[0].max() < truth.synthesis.peak_nominal_max
    assert after.peak[0].max() < before.peak[0].max()
    # the report of the redesign shows both, with the baseline named
    text = (loop["work"] / "redesign" / "report.md").read_text()
    assert "baseline" in text


def test_the_redesigned_firmware_holds_the_true_rotor_where_the_old_one_is_lost(loop):
    from hil.sim.rig import RigUnstableError, run_rig
    truth, work = loop["truth"], loop["work"]
    with pytest.raises(RigUnstableError):
        run_rig(truth, work / "old_fast", speeds_rpm=(21600.0,), duration_s=0.5,
                design_cfg=loop["design"])
    out = run_rig(truth, work / "new_fast", speeds_rpm=(21600.0,), duration_s=0.5,
                  design_cfg=loop["redesigned"])
    assert (out / "measurement.toml").is_file()
