"""Detector history -> figures and JSON-ready summaries.  No estimation maths here.

Figures use matplotlib's Agg backend (no display needed) and are written
through :mod:`mavfdi.outputs`, so they never overwrite without ``force``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .isolation import STATUS_BY_CODE, STATUS_CODES, Status
from .outputs import atomic_path

AXES = ("roll (x)", "pitch (y)", "yaw (z)")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path, force: bool) -> Path:
    with atomic_path(path, force) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return Path(path)


def _mark_alerts(ax, alerts) -> None:
    colours = {"CRITICAL": "red", "WARNING": "orange", "NOTICE": "green"}
    for a in alerts or ():
        ax.axvline(a.t_s, color=colours.get(a.severity, "grey"), lw=0.8, ls="--", alpha=0.8)


def plot_history(hist: dict, path: str | Path, *, title: str = "", alerts=None, z_threshold: float | None = None,
                 gyro_t: np.ndarray | None = None, gyro: np.ndarray | None = None, force: bool = False) -> Path:
    """The analysis figure: gyro rates, residuals with threshold, gains k and l, f-hat per rotor.

    ``hist`` is :meth:`mavfdi.monitor.History.arrays`; alerts are marked as
    vertical lines (red CRITICAL, orange WARNING, green NOTICE).
    """
    plt = _plt()
    t = hist["t_s"]
    fig, axs = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    ax = axs[0]
    if gyro_t is not None and gyro is not None and len(gyro_t):
        for j in range(3):
            ax.plot(gyro_t, gyro[:, j], lw=0.6, label=AXES[j])
    ax.set_ylabel("gyro (rad/s)")
    ax.legend(loc="upper right", fontsize=7)
    ax = axs[1]
    for j in range(3):
        ax.plot(t, hist["z_axis"][:, j], lw=0.7, label=f"|r| / sigma {AXES[j]}")
    ax.plot(t, hist["z"], lw=1.0, color="k", label="z (best rotor)")
    if z_threshold is not None:
        ax.axhline(z_threshold, color="r", ls=":", label="threshold")
    ax.set_ylabel("residual (sigmas)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.legend(loc="upper right", fontsize=7)
    ax = axs[2]
    for j in range(3):
        ax.plot(t, hist["k"][:, j], lw=0.8, label=f"k {AXES[j]}")
        ax.plot(t, hist["l"][:, j], lw=0.8, ls="--", label=f"l {AXES[j]}")
    ax.set_ylabel("gains k, l (eqs 13, 14)")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax = axs[3]
    for i in range(hist["f_hat"].shape[1]):
        ax.plot(t, hist["f_hat"][:, i], lw=0.9, label=f"motor {i + 1}")
    ax.set_ylim(-0.05, 1.1)
    ax.set_ylabel("f-hat")
    ax.legend(loc="lower left", fontsize=7, ncol=4)
    ax = axs[4]
    ax.plot(t, hist["status"], drawstyle="steps-post", lw=0.9)
    ax.set_yticks(range(len(STATUS_BY_CODE)))
    ax.set_yticklabels([s.value for s in STATUS_BY_CODE], fontsize=7)
    ax.set_xlabel("time since first record (s)")
    for ax in axs:
        _mark_alerts(ax, alerts)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path, force)


def plot_paper_case(case_result: dict, out_dir: Path, fig_numbers: dict, z_threshold: float,
                    force: bool = False) -> list[Path]:
    """Figures in the paper's layout for one case: errors (Fig 2), gains k and l
    (Fig 3), residuals with threshold (Fig 4), f-hat against time (Figs 5/6)."""
    plt = _plt()
    h = case_result["history"]
    rec = case_result["record"]
    t = h["t_s"]
    name = rec["name"]
    written = []
    # Fig 2: observer errors
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for j in range(3):
        axs[j].plot(t, h["eps"][:, j], lw=0.7)
        axs[j].set_ylabel(f"e {AXES[j]} (rad/s)")
        axs[j].grid(alpha=0.3)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle(f"{name}: observer error (paper Fig 2)")
    written.append(_save(fig, out_dir / f"{name}_fig{fig_numbers['errors']}_errors.png", force))
    # Fig 3: gains
    fig, axs = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for j in range(3):
        axs[0].plot(t, h["k"][:, j], label=f"k {AXES[j]}")
        axs[1].plot(t, h["l"][:, j], label=f"l {AXES[j]}")
    axs[0].set_ylabel("k (eq 13)")
    axs[1].set_ylabel("l (eq 14)")
    for ax in axs:
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle(f"{name}: adaptive gains (paper Fig 3)")
    written.append(_save(fig, out_dir / f"{name}_fig{fig_numbers['gains']}_gains.png", force))
    # Fig 4: residuals
    fig, ax = plt.subplots(figsize=(7, 4))
    for j in range(3):
        ax.plot(t, h["z_axis"][:, j], lw=0.8, label=f"|r| / sigma {AXES[j]}")
    ax.plot(t, h["z"], color="k", lw=1.0, label="z (weighted, best rotor)")
    ax.axhline(z_threshold, color="r", ls=":", label="threshold (eq 23)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("residual (sigmas)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle(f"{name}: residuals and threshold (paper Fig 4)")
    written.append(_save(fig, out_dir / f"{name}_fig{fig_numbers['residuals']}_residuals.png", force))
    # Figs 5/6: f-hat
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(h["f_hat"].shape[1]):
        ax.plot(t, h["f_hat"][:, i], lw=0.9, label=f"f{i + 1} estimate")
    ax.axhline(rec["f_true"], color="grey", ls=":", label=f"true f{rec['rotor']} = {rec['f_true']}")
    ax.set_ylim(-0.05, 1.1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("f-hat")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle(f"{name}: fault reconstruction (paper Fig {fig_numbers['f']})")
    written.append(_save(fig, out_dir / f"{name}_fig{fig_numbers['f']}_f.png", force))
    return written


def verdict_window_mean(t: np.ndarray, values: np.ndarray, t_end: float, window_s: float = 2.0) -> np.ndarray:
    """Mean of ``values`` over ``[t_end - window_s, t_end]`` (rows selected by ``t``)."""
    sel = (t >= t_end - window_s) & (t <= t_end)
    if not sel.any():
        return values[-1:].mean(axis=0)
    return values[sel].mean(axis=0)


def status_counts(hist: dict) -> dict[str, int]:
    """Steps per status, by name."""
    counts = np.bincount(hist["status"], minlength=len(STATUS_BY_CODE))
    return {s.value: int(counts[STATUS_CODES[s]]) for s in Status if counts[STATUS_CODES[s]]}
