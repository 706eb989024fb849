"""Shared fixtures: the firmware generated and built once per session for the default config,
the test-vector schedule used by the bit-exact, sanitizer and chunking tests, and the one
skip-or-fail helper for optional tools (:func:`require`).

Session fixtures are per process: under pytest-xdist every worker builds its own firmware in
its own ``tmp_path_factory`` directory; the compiled-library cache is content-hashed and written
by rename (hil.target.build), so workers can share it."""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from codegen.config import Config, default_config
from codegen.quantize import QuantizedDesign
from codegen.render import render_firmware


# Optional tools: a test that needs one skips with a reason where it is missing, unless the
# variable is "1", where it fails. .ci/run sets all of them: in CI nothing may skip silently.
REQUIRE_ENV = {
    "cross": "AMB_REQUIRE_CROSS",          # arm-none-eabi-gcc (Cortex-M4 build)
    "unicorn": "AMB_REQUIRE_UNICORN",      # the unicorn package (Cortex-M4 emulation)
    "sanitizer": "AMB_REQUIRE_SANITIZER",  # gcc's UBSan + ASan runtime (sanitized executables)
}


def require(tool: str, missing: str | None) -> None:
    """Skip the test because ``tool`` is unusable (``missing`` says why), or fail if CI requires
    it (``REQUIRE_ENV[tool]`` = 1). ``missing=None`` means the tool is there: nothing happens."""
    if missing is None:
        return
    env = REQUIRE_ENV[tool]
    if os.environ.get(env) == "1":
        pytest.fail(f"{missing}, and {env}=1 requires it")
    pytest.skip(f"{missing} (set {env}=1 to make this a failure)")


def require_module(tool: str, module: str, hint: str):
    """Import ``module`` for ``tool``, or :func:`require` it as missing."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        require(tool, f"{module} not installed ({hint})")


def sanitizer_missing(work_dir: Path) -> str | None:
    """Why gcc cannot build and run UBSan + ASan executables here (None: it can)."""
    import subprocess
    from hil.target.build import SANITIZE_FLAGS
    if shutil.which("gcc") is None:
        return "gcc not found"
    src = Path(work_dir) / "san_probe.c"
    src.write_text("int main(void) { return 0; }\n")
    exe = Path(work_dir) / "san_probe"
    p = subprocess.run(["gcc", *SANITIZE_FLAGS, str(src), "-o", str(exe)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return f"gcc cannot build {' '.join(SANITIZE_FLAGS)} executables: {p.stderr.strip()[-300:]}"
    q = subprocess.run([str(exe)], capture_output=True, text=True)
    if q.returncode != 0:
        return f"sanitizer executables do not run here: {q.stderr.strip()[-300:]}"
    return None


@pytest.fixture(scope="session")
def sanitizer(tmp_path_factory) -> None:
    """Skip (or fail under AMB_REQUIRE_SANITIZER=1) where sanitized executables cannot run."""
    require("sanitizer", sanitizer_missing(tmp_path_factory.mktemp("san_probe")))


@dataclass(frozen=True)
class FirmwareBuild:
    generated_dir: Path
    lib_path: Path
    config: Config
    qd: QuantizedDesign


def build_firmware(cfg: Config, root: Path) -> FirmwareBuild:
    from hil.target.build import build_shared_library
    gen = root / "generated"
    qd = render_firmware(cfg, gen)
    lib = build_shared_library(gen, cache_dir=root / "cache")
    return FirmwareBuild(gen, lib, cfg, qd)


@pytest.fixture(scope="session", autouse=True)
def one_blas_thread():
    """The whole session on one BLAS thread: the models are 20-50 states, where BLAS threads
    only contend (a 20-state expm: 12 ms with two threads on a loaded machine, 0.05 ms with one)."""
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(scope="session")
def firmware_build(tmp_path_factory) -> FirmwareBuild:
    """The default config's firmware: generated files and the host shared library."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not found: cannot build the firmware for the host")
    return build_firmware(default_config(), tmp_path_factory.mktemp("firmware"))


@pytest.fixture(scope="session")
def firmware_factory(tmp_path_factory):
    """Build the firmware for another config (cached per config hash within the session)."""
    from codegen.config import config_hash
    cache: dict[str, FirmwareBuild] = {}

    def make(cfg: Config) -> FirmwareBuild:
        h = config_hash(cfg)
        if h not in cache:
            cache[h] = build_firmware(cfg, tmp_path_factory.mktemp(f"fw_{h}"))
        return cache[h]
    return make


def make_schedule(qd: QuantizedDesign, n: int, seed: int = 0):
    """A stress schedule of ``[(notch_index or None, adc_block[m, 4]), ...]`` totalling ``n``
    samples: random noise at several amplitudes, sinusoids near the notch, full-scale steps
    held long enough to saturate the DAC and wind the integrator up to its clamp, INT32
    extremes and out-of-ADC-range values, zero input; a notch switch (valid or out of range)
    before most segments."""
    rng = np.random.default_rng(seed)
    lo, hi = qd.adc_min, qd.adc_max
    i32 = np.iinfo(np.int32)
    segs = []
    total = 0
    t0 = 0
    while total < n:
        m = int(min(n - total, rng.integers(50, 1500)))
        kind = rng.integers(0, 7)
        t = np.arange(t0, t0 + m)[:, None] / qd.fs_hz
        if kind == 0:      # small noise
            blk = rng.normal(0, 200, (m, 4))
        elif kind == 1:    # large noise, clipped at the ADC
            blk = np.clip(rng.normal(0, 12000, (m, 4)), lo, hi)
        elif kind == 2:    # sinusoids around the notch / ENV band
            f = rng.uniform(900, 1300, 4)
            blk = rng.uniform(100, 8000, 4) * np.sin(2 * np.pi * f * t + rng.uniform(0, 6, 4))
        elif kind == 3:    # full-scale steps, held (DAC saturation, integrator clamp)
            blk = np.repeat(rng.choice([lo, hi], (1, 4)), m, axis=0).astype(float)
        elif kind == 4:    # INT32 extremes and out-of-range values
            blk = rng.choice([i32.min, i32.max, lo - 1, hi + 1, 0, 2 ** 20, -(2 ** 20)], (m, 4))
        elif kind == 5:    # zero input
            blk = np.zeros((m, 4))
        else:              # uniform over the whole ADC range
            blk = rng.integers(lo, hi + 1, (m, 4))
        blk = np.asarray(np.round(blk), dtype=np.int64)
        blk = np.clip(blk, i32.min, i32.max).astype(np.int32)
        r = rng.random()
        if r < 0.6:
            idx = int(rng.integers(0, len(qd.notch_table)))
        elif r < 0.7:
            idx = int(rng.choice([len(qd.notch_table), 2 ** 31, 2 ** 32 - 1]))
        else:
            idx = None
        if len(segs) == 1:      # always one refused and one accepted switch
            idx = len(qd.notch_table)
        elif len(segs) == 2:
            idx = 0
        segs.append((idx, blk))
        total += m
        t0 += m
    return segs


def run_schedule(ctrl, segments) -> tuple[np.ndarray, list[int]]:
    """Run a schedule on anything with ``set_notch(i) -> int`` and ``run(block)``."""
    outs, rcs = [], []
    for idx, blk in segments:
        if idx is not None:
            rcs.append(int(ctrl.set_notch(idx)))
        outs.append(np.asarray(ctrl.run(blk), dtype=np.int32))
    return np.concatenate(outs), rcs


@pytest.fixture(scope="session")
def schedule():
    """``schedule.make(qd, n, seed)`` and ``schedule.run(ctrl, segments)`` (see above)."""
    class _S:
        make = staticmethod(make_schedule)
        run = staticmethod(run_schedule)
    return _S
