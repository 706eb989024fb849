"""One BLAS thread for the small-matrix numerics: every command (:func:`codegen.cli.main`), the
analysis report and the diagnosis's fit.

They evaluate thousands of small problems (eigendecompositions and solves of 12-50 states,
4x4 products per line), where BLAS threads only contend for the cores instead of sharing work;
the limit is measured in ``make bench`` (``bench diagnose``). threadpoolctl finds whichever BLAS
numpy and scipy loaded (OpenBLAS, MKL, BLIS, on any platform) and restores its thread count
afterwards.
"""
from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import threadpool_limits

__all__ = ["single_thread_blas"]


@contextlib.contextmanager
def single_thread_blas() -> Iterator[None]:
    """Run the enclosed code with one BLAS thread; the previous limits come back on exit."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
