"""Campaign plots: the ECDF of the RMSE ratio and the ratio against the hull distance."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .stats import GROUP, Comparison

__all__ = ["plot_comparisons"]


def _label(c: Comparison, keys: list[str]) -> str:
    return ", ".join(f"{k}={c.group[k]}" for k in keys) or "all runs"


def plot_comparisons(comps: list[Comparison], out_dir: Path) -> list[str]:
    """Per (base, output, baseline): ``ecdf_*.png`` and ``hull_*.png``; file names returned.

    The ECDF shows the share of runs with MMTLA's RMSE at most ``r`` times the
    baseline's (a curve left of 1 is MMTLA ahead); the scatter plots the same ratio
    against the normalized distance of the true theta to the hull of MMTLA's initial
    models (0: inside, where Theorem 3.2 applies).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple[str, str, str], list[Comparison]] = defaultdict(list)
    for c in comps:
        groups[(str(c.group["base"]), str(c.group["output"]), c.baseline)].append(c)
    files = []
    for (base, output, baseline), sel in groups.items():
        keys = [k for k in GROUP if k not in ("base", "output")
                and len({str(c.group[k]) for c in sel}) > 1]
        stem = f"{base}_{output}_vs_{baseline}".replace("/", "_")
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for c in sel:
            r = np.sort(np.asarray(c.metrics["rmse"].ratios, dtype=float))
            if r.size:
                ax.step(r, np.arange(1, r.size + 1) / r.size, where="post", lw=1.2,
                        label=_label(c, keys))
        ax.axvline(1.0, color="k", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel(f"RMSE ratio {sel[0].compared} / {baseline}")
        ax.set_ylabel("share of runs")
        ax.set_title(f"{base} ({output}): ECDF of the RMSE ratio")
        if len(sel) > 1:
            ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"ecdf_{stem}.png"
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        files.append(name)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for c in sel:
            mc = c.metrics["rmse"]
            if mc.ratios:
                ax.scatter(mc.hull, mc.ratios, s=12, alpha=0.7, label=_label(c, keys))
        ax.axhline(1.0, color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("distance of the true theta to the hull of MMTLA's initial models "
                      "(box-normalized)")
        ax.set_ylabel(f"RMSE ratio {sel[0].compared} / {baseline}")
        ax.set_title(f"{base} ({output}): ratio vs hull distance")
        if len(sel) > 1:
            ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"hull_{stem}.png"
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        files.append(name)
    return files
