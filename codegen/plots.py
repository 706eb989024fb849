"""Figures of the analysis report (matplotlib, Agg backend, PNG).

Every locus is drawn in the s-plane as the paper does: real part (1/s) across, frequency
``|Im s|/(2 pi)`` (Hz) up; the unstable half plane is shaded; arrows give the sweep direction;
forward whirl solid, backward whirl dashed; the first point of each locus is a circle, the last
a square.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .fileio import write_bytes_atomic  # noqa: E402

__all__ = ["locus_figure", "save", "shade_unstable", "draw_locus", "heatmap_figure",
           "whirl_figure"]

TWO_PI = 2.0 * math.pi


def save(fig, path: str | Path) -> Path:
    """Write a figure as PNG atomically and close it."""
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())
    return Path(path)


def shade_unstable(ax, label: bool = True) -> None:
    """Shade Re s > 0 (after the data limits are set)."""
    x0, x1 = ax.get_xlim()
    if x1 <= 0:                         # keep the imaginary axis in view
        x1 = 0.05 * (x1 - x0)
        ax.set_xlim(x0, x1)
    elif x0 >= 0:
        x0 = -0.05 * (x1 - x0)
        ax.set_xlim(x0, x1)
    ax.axvspan(0.0, max(x1, 1e-9), color="tab:red", alpha=0.10, lw=0,
               label="unstable (Re s > 0)" if label else None)
    ax.axvline(0.0, color="tab:red", lw=0.8)


def draw_locus(ax, s: np.ndarray, color, label: str | None = None, dashed: bool = False,
               arrows: int = 3, lw: float = 1.4, marker_size: float = 3.0) -> None:
    """One locus: points ``s`` (rad/s) in sweep order, with direction arrows."""
    s = np.asarray(s, complex)
    s = s[~np.isnan(s)]
    if s.size == 0:
        return
    x, y = s.real, np.abs(s.imag) / TWO_PI
    ax.plot(x, y, "--" if dashed else "-", color=color, lw=lw, label=label)
    ax.plot(x, y, ".", color=color, ms=marker_size)
    ax.plot(x[0], y[0], "o", color=color, ms=5, mfc="white")
    ax.plot(x[-1], y[-1], "s", color=color, ms=5)
    if s.size >= 2 and arrows:
        idx = np.unique(np.linspace(0, s.size - 2, arrows + 2).astype(int)[1:-1]) \
            if s.size > 3 else [0]
        for k in idx:
            if x[k] == x[k + 1] and y[k] == y[k + 1]:
                continue
            ax.annotate("", xy=(x[k + 1], y[k + 1]), xytext=(x[k], y[k]),
                        arrowprops=dict(arrowstyle="-|>", color=color, lw=1.2,
                                        mutation_scale=13))


def locus_figure(title: str, xlabel: str = "real part  Re s  (1/s)",
                 ylabel: str = "frequency  |Im s|/2\u03c0  (Hz)", ncols: int = 1, nrows: int = 1,
                 size=(7.0, 5.0)):
    fig, axes = plt.subplots(nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows),
                             squeeze=False)
    for ax in axes.flat:
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig, axes


def heatmap_figure(title: str, fc1_hz: np.ndarray, speed_rpm: np.ndarray, zeta: np.ndarray,
                   marks: dict[str, float] | None = None):
    """Flag-branch damping over (speed, fc1), stability boundary drawn."""
    fig, ax = plt.subplots(figsize=(8.0, 5.0))
    lim = float(np.nanmax(np.abs(zeta))) or 1e-3
    im = ax.pcolormesh(speed_rpm, fc1_hz, zeta, cmap="RdBu", vmin=-lim, vmax=lim,
                       shading="nearest")
    if np.nanmin(zeta) < 0 < np.nanmax(zeta):
        ax.contour(speed_rpm, fc1_hz, zeta, levels=[0.0], colors="k", linewidths=1.5)
    cb = fig.colorbar(im, ax=ax)
    cb.set_label("flag-branch damping ratio  \u03b6  (red: ENV unstable)")
    for name, f in (marks or {}).items():
        ax.axhline(f, color="k", ls=":", lw=1)
        ax.text(speed_rpm[0], f, f" {name}", va="bottom", fontsize=8)
    ax.set_xlabel("rotor speed (rpm)")
    ax.set_ylabel("notch centre  f_c1  (Hz)")
    ax.set_title(title)
    return fig


def whirl_figure(title: str, speed_rpm: np.ndarray, series: dict[str, np.ndarray]):
    """Real part (1/s) of rigid-body whirl modes over speed; unstable side shaded."""
    fig, ax = plt.subplots(figsize=(8.0, 5.0))
    for name, re in series.items():
        ax.plot(speed_rpm, re, marker=".", label=name,
                ls="--" if "precession" in name else "-")
    ax.axhspan(0.0, max(1.0, float(np.nanmax([np.nanmax(v) for v in series.values()])) * 1.1),
               color="tab:red", alpha=0.10, lw=0, label="unstable (Re s > 0)")
    ax.axhline(0.0, color="tab:red", lw=0.8)
    ax.set_xlabel("rotor speed (rpm)")
    ax.set_ylabel("real part  Re s  (1/s)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
