"""pytest plugin: CPU seconds per test (this process plus its children: gcc, subprocess CLIs).

Wall-clock durations on a shared 2-core machine measure the neighbours; CPU time measures the
test. Load with ``-p cpu_durations`` (``PYTHONPATH=.ci``); ``AMB_CPU_DURATIONS=FILE`` appends one
tab-separated line per test (nodeid, setup+call+teardown CPU seconds, tier: fast, slow or long) to FILE.
"""
from __future__ import annotations

import os
import resource
import time

import pytest


def _cpu() -> float:
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    t0 = _cpu()
    yield
    dt = _cpu() - t0
    path = os.environ.get("AMB_CPU_DURATIONS")
    if path:
        slow = ("long" if item.get_closest_marker("long") else
                "slow" if item.get_closest_marker("slow") else "fast")
        with open(path, "a", encoding="utf-8") as f:
            f.write(f"{item.nodeid}\t{dt:.3f}\t{slow}\n")
