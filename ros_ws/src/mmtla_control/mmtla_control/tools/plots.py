"""PNG plots of scenario runs (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_runs"]


def plot_runs(scn: Any, runs: list[Any], out_dir: str | Path) -> list[Path]:
    """Tracking, control input, first- and second-level parameters and weights."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    stem = scn.name

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(runs[0].result.t, runs[0].result.yd[:, 0], "k--", lw=1.2, label="$y_d$")
    for r in runs:
        ax[0].plot(r.result.t, r.result.y, lw=1.0, label=r.spec.label)
        ax[1].plot(r.result.t, r.result.yd[:, 0] - r.result.y, lw=1.0, label=r.spec.label)
    ax[0].set_ylabel("output y")
    ax[1].set_ylabel("error $y_d - y$")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"{scn.name}: tracking")
    files.append(_save(fig, out / f"{stem}_tracking.png"))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for r in runs:
        ax.plot(r.result.t, r.result.u, lw=0.8, label=r.spec.label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u")
    ax.legend(fontsize=8)
    ax.set_title(f"{scn.name}: control input")
    files.append(_save(fig, out / f"{stem}_input.png"))

    p = scn.p
    fig, ax = plt.subplots(p, 1, figsize=(9, 2.4 * p + 0.6), sharex=True, squeeze=False)
    for i in range(p):
        a = ax[i, 0]
        a.plot(runs[0].result.t, runs[0].result.theta_true[:, i], "k--", lw=1.2, label="true")
        for r in runs:
            a.plot(r.result.t, r.result.theta_c[:, i], lw=1.0, label=f"{r.spec.label} (controller)")
            if r.spec.kind == "mmtla":
                a.plot(r.result.t, r.result.theta_bank[:, :, i], lw=0.5, alpha=0.5, color="grey")
        a.set_ylabel(f"$\\theta_{{{i + 1}}}$")
    ax[0, 0].legend(fontsize=7)
    ax[-1, 0].set_xlabel("t [s]")
    ax[0, 0].set_title(f"{scn.name}: parameters (grey: first-level models)")
    files.append(_save(fig, out / f"{stem}_parameters.png"))

    mm = [r for r in runs if r.result.w is not None]
    if mm:
        fig, ax = plt.subplots(len(mm), 1, figsize=(9, 3 * len(mm)), squeeze=False)
        for a, r in zip(ax[:, 0], mm):
            w = np.asarray(r.result.w)
            for j in range(w.shape[1]):
                a.plot(r.result.t, w[:, j], lw=1.0, label=f"$w_{{{j + 1}}}$")
            a.set_ylabel("weights")
            a.set_title(f"{r.spec.label}: second-level weights")
            if w.shape[1] <= 8:
                a.legend(fontsize=7, ncol=4)
        ax[-1, 0].set_xlabel("t [s]")
        files.append(_save(fig, out / f"{stem}_weights.png"))
    return files


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
