"""The BLAS thread limit of the fit: one thread while the diagnosis runs."""
from __future__ import annotations

import contextlib
import ctypes

__all__ = ["single_thread_blas"]


@contextlib.contextmanager
def single_thread_blas():
    """Run the fit with one BLAS thread: the matrices are 20-30 states, where OpenBLAS threads
    only contend (measured: 19.7 s with the default threads against 4.1 s with one, two cores
    under load). Finds the OpenBLAS libraries numpy and scipy loaded (``/proc/self/maps``) and
    restores their thread counts afterwards; a no-op where that is not possible."""
    restore = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            libs = sorted({ln.split()[-1] for ln in fh if "openblas" in ln and ".so" in ln})
    except OSError:
        libs = []
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", "", "_64_"):
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_get_num_threads{suffix}", None)
            put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                try:
                    n = int(get())
                    put(ctypes.c_int(1))
                    restore.append((put, n))
                except Exception:  # noqa: BLE001 - an unexpected ABI: leave the threads alone
                    pass
                break
    try:
        yield
    finally:
        for put, n in restore:
            put(ctypes.c_int(n))

