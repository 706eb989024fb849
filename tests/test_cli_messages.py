"""Wording of the command line: a bad value in a TOML file is quoted as TOML (``true``,
``"text"``), the way the user wrote it, not as Python's repr; the firmware summary's lines."""
from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("line,shown", [("grades = true", "notch.grades = true:"),
                                        ('fc1_hz = "1095"', 'notch.fc1_hz = "1095":'),
                                        ("fc1_hz = [1.0, 2.0]", "notch.fc1_hz = [1.0, 2.0]:")])
def test_bad_value_is_quoted_as_toml(tmp_path, line, shown):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(f"[notch]\n{line}\n")
    p = subprocess.run([sys.executable, "-m", "codegen", "config", "--config", str(cfg)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert shown in p.stderr and "True" not in p.stderr and "'" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_help_texts_name_nothing_outside_the_repository():
    import argparse
    from codegen.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    texts = [a.help or "" for a in sub._choices_actions]
    for p in sub.choices.values():
        texts += [p.description or ""] + [a.help or "" for a in p._actions]
    bad = [t for t in texts for s in ("interfaces.md", "../shared", "the issue") if s in t]
    assert not bad, bad


def test_every_command_runs_on_one_blas_thread(monkeypatch):
    """codegen.cli.main runs the command on one BLAS thread and restores the caller's count: a
    20-50 state model gains nothing from BLAS threads, which only contend for the cores."""
    import numpy as np
    from threadpoolctl import threadpool_info, threadpool_limits
    from codegen import cli, cli_basic

    def blas():
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    np.linalg.eigvals(np.eye(3))                   # numpy's BLAS is loaded
    seen = []
    monkeypatch.setattr(cli_basic, "_config", lambda args: seen.append(blas()) or 0)
    with threadpool_limits(limits=2, user_api="blas"):
        outer = blas()
        assert cli.main(["config"]) == 0
        assert seen == [{1}] and blas() == outer
