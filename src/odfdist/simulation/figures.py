"""Figures: the paper's Figs. 5.1 to 5.3, RMS against time, NEES."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.alignment import STATE_DESCRIPTION, state_units
from .montecarlo import MonteCarloResult

#: The paper's figure groups (spec, "States").
PAPER_FIGURES = {
    "fig5_1": ("Fig. 5.1: non-overlapped states", ("epsD", "epsE", "nablaN")),
    "fig5_2": ("Fig. 5.2: overlapped states", ("phiD", "phiE", "uN")),
    "fig5_3": ("Fig. 5.3", ("vE", "phiN", "epsN", "nablaE")),
}
FILTER_STYLE = {
    "full_fixed": dict(color="k", lw=1.3, label="non-decomposed (fixed steady-state gain)"),
    "ordinary_fixed": dict(color="tab:green", lw=1.0, label="ordinary decomposed (fixed steady-state gain)"),
    "odf_fixed": dict(color="tab:red", lw=1.3, ls="--", label="ODF (fixed steady-state gain)"),
    "full_kf": dict(color="tab:blue", lw=1.3, label="Kalman filter (time-varying)"),
    "odf_tv": dict(color="tab:orange", lw=1.3, ls="--", label="ODF (time-varying)"),
    "federated_reset": dict(color="tab:purple", lw=1.0, ls=":", label="federated, reset"),
    "federated": dict(color="tab:brown", lw=1.0, ls="-.", label="federated, no reset"),
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def paper_figures(result: MonteCarloResult, out_dir: Path, solid="full_fixed", dashed="odf_fixed") -> list[Path]:
    """Each state's estimate against time for run 0: non-decomposed solid, ODF dashed, truth dotted."""
    plt = _pyplot()
    names = list(result.setup.system.state_names)
    units = state_units(names, result.setup.scenario.units, display=True)
    t = result.time_s
    paths = []
    for key, (title, states) in PAPER_FIGURES.items():
        fig, axes = plt.subplots(len(states), 1, figsize=(7.5, 2.5 * len(states)), sharex=True)
        for ax, s in zip(axes, states):
            i = names.index(s)
            f, label = units[s]
            ax.plot(t, result.estimate_run0[solid][:, i] * f, "k-", lw=1.2, label=FILTER_STYLE[solid]["label"])
            ax.plot(t, result.estimate_run0[dashed][:, i] * f, "r--", lw=1.2, label=FILTER_STYLE[dashed]["label"])
            ax.plot(t, result.truth_run0[:, i] * f, ":", color="0.4", lw=1.2, label="truth")
            ax.set_ylabel(label)
            ax.set_title(STATE_DESCRIPTION[s], fontsize=9)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8, loc="best")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(f"{title} (run 0, seed {result.seed})\nboth filters use fixed steady-state gains from t = 0, as "
                     "in the paper: slow modes (the heading) take long to settle", fontsize=9)
        fig.tight_layout()
        path = out_dir / f"{key}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def rms_figure(result: MonteCarloResult, out_dir: Path) -> Path:
    """RMS error against time over all runs, per state and filter; thin lines the exact prediction."""
    plt = _pyplot()
    names = list(result.setup.system.state_names)
    units = state_units(names, result.setup.scenario.units, display=True)
    t = result.time_s
    fig, axes = plt.subplots(5, 2, figsize=(11, 13), sharex=True)
    for ax, s in zip(axes.T.ravel(), names):   # a larger system: its first ten states
        i = names.index(s)
        f, label = units.get(s, (1.0, "state units"))
        for name, r in result.rms.items():
            style = FILTER_STYLE.get(name, {})
            ax.semilogy(t[1:], r[1:, i] * f, **style)
            ax.semilogy(t[1:], result.predicted_rms[name][1:, i] * f, color=style.get("color"), lw=0.5, alpha=0.6)
        ax.set_title(STATE_DESCRIPTION.get(s, s), fontsize=9)
        ax.set_ylabel(f"RMS ({label})")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"RMS error over {result.runs} runs (thin: exact predicted RMS)", fontsize=10)
    fig.tight_layout()
    path = out_dir / "rms.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def nees_figure(result: MonteCarloResult, out_dir: Path) -> Path:
    plt = _pyplot()
    lo, hi = result.nees_bounds(0.95)
    fig, ax = plt.subplots(figsize=(7.5, 3))
    ax.plot(result.time_s, result.nees, lw=0.6, label="run-averaged NEES, Kalman filter")
    ax.axhline(lo, color="r", ls="--", lw=0.8, label="95% chi-square bounds")
    ax.axhline(hi, color="r", ls="--", lw=0.8)
    ax.axhline(result.setup.system.n_states, color="k", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("NEES")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "nees.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_histories(result: MonteCarloResult, out_dir: Path) -> Path:
    """histories.npz: time_s, truth_run0, and per filter estimate_run0_*, rms_*, predicted_rms_*, plus nees."""
    arrays = {"time_s": result.time_s, "truth_run0": result.truth_run0, "nees": result.nees,
              "state_names": np.array(result.setup.system.state_names)}
    for name in result.rms:
        arrays[f"estimate_run0_{name}"] = result.estimate_run0[name]
        arrays[f"rms_{name}"] = result.rms[name]
        arrays[f"predicted_rms_{name}"] = result.predicted_rms[name]
    path = out_dir / "histories.npz"
    np.savez_compressed(path, **arrays)
    return path
