"""PNG plots of scenario runs (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_mimo_runs", "plot_runs", "plot_siso_runs"]


def plot_runs(scn: Any, runs: list[Any], out_dir: str | Path) -> list[Path]:
    """The plots of a scenario's runs: :func:`plot_siso_runs` for a single-input plant,
    :func:`plot_mimo_runs` (per fidelity) for a rig."""
    if scn.spec.loop == "siso":
        return plot_siso_runs(scn, runs, out_dir)
    return plot_mimo_runs(scn, runs, out_dir)


def plot_siso_runs(scn: Any, runs: list[Any], out_dir: str | Path) -> list[Path]:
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


def plot_mimo_runs(scn: Any, runs: list[Any], out_dir: str | Path) -> list[Path]:
    """Tracking, error, observed vs actual outputs, inputs, parameters, weights per fidelity."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for fid in sorted({r.fidelity for r in runs}):
        rs = [r for r in runs if r.fidelity == fid]
        stem = f"{scn.name}_{fid}"
        m = len(scn.outputs)
        fig, ax = plt.subplots(m, 2, figsize=(11, 3.2 * m), squeeze=False)
        for i, o in enumerate(scn.outputs):
            ax[i, 0].plot(rs[0].result.t, rs[0].result.yd[:, i, 0], "k--", lw=1.2, label="$y_d$")
            for r in rs:
                ax[i, 0].plot(r.result.t, r.result.y[:, i], lw=1.0, label=r.spec.label)
                ax[i, 1].plot(r.result.t, r.result.yd[:, i, 0] - r.result.y[:, i], lw=1.0,
                              label=r.spec.label)
            ax[i, 0].set_ylabel(f"{o} [rad]")
            ax[i, 1].set_ylabel(f"{o} error [rad]")
        ax[0, 0].legend(fontsize=7)
        ax[0, 0].set_title(f"{stem}: tracking")
        ax[0, 1].set_title("tracking error")
        files.append(_save(fig, out / f"{stem}_tracking.png"))

        fig, ax = plt.subplots(m, 1, figsize=(9, 2.8 * m), squeeze=False)
        idx = scn.spec.output_states
        for i, o in enumerate(scn.outputs):
            for r in rs:
                ax[i, 0].plot(r.result.t, r.result.x[:, idx[i]], lw=1.0,
                              label=f"{r.spec.label} actual")
                ax[i, 0].plot(r.result.t, r.result.xhat[:, idx[i]], "--", lw=0.8,
                              label=f"{r.spec.label} observed")
            ax[i, 0].set_ylabel(f"{o} [rad]")
        ax[0, 0].legend(fontsize=7)
        ax[0, 0].set_title(f"{stem}: observed (EKF) vs actual (Fig. 5.7-5.8)")
        files.append(_save(fig, out / f"{stem}_observed.png"))

        fig, ax = plt.subplots(m, 1, figsize=(9, 2.6 * m), squeeze=False)
        names = scn.spec.input_labels
        for i, name in enumerate(names[:m]):
            for r in rs:
                ax[i, 0].plot(r.result.t, r.result.u[:, i], lw=0.8, label=r.spec.label)
            ax[i, 0].set_ylabel(name)
        ax[0, 0].legend(fontsize=7)
        ax[0, 0].set_title(f"{stem}: control inputs")
        files.append(_save(fig, out / f"{stem}_input.png"))

        p = rs[0].result.theta_c.shape[1]
        fig, ax = plt.subplots(4, 4, figsize=(13, 9), sharex=True)
        for j in range(16):
            if j >= p:
                ax[j // 4, j % 4].axis("off")
                continue
            a = ax[j // 4, j % 4]
            a.plot(rs[0].result.t, rs[0].result.theta_true[:, j], "k--", lw=1.0)
            for r in rs:
                a.plot(r.result.t, r.result.theta_c[:, j], lw=0.9)
            a.set_title(f"$\\theta_{{{j + 1}}}$", fontsize=8)
        fig.suptitle(f"{stem}: parameters (dashed: true)")
        files.append(_save(fig, out / f"{stem}_parameters.png"))

        mm = [r for r in rs if r.result.w is not None]
        if mm:
            fig, a = plt.subplots(figsize=(9, 3))
            w = np.asarray(mm[0].result.w)
            for j in range(w.shape[1]):
                a.plot(mm[0].result.t, w[:, j], lw=1.0, label=f"$w_{{{j + 1}}}$")
            a.legend(fontsize=7, ncol=4)
            a.set_title(f"{stem}: second-level weights")
            files.append(_save(fig, out / f"{stem}_weights.png"))
    return files
