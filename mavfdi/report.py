"""Detector history -> figures and JSON-ready summaries.  No estimation maths here.

Figures use matplotlib's Agg backend (no display needed) and are written
through :mod:`mavfdi.outputs`, so they never overwrite without ``force``.
Every figure is laid out by matplotlib's constrained layout (no dead space),
keeps its legends beside the axes (never over the data), writes ticks without
offsets or multipliers, and draws residuals linearly in units of their
threshold (1.0 = the detection line).  ``*_figure`` functions return the
matplotlib Figure (for tests and notebooks); ``plot_*`` write the PNG.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from .isolation import STATUS_BY_CODE, STATUS_CODES, Status
from .outputs import atomic_path

AXES = ("roll (x)", "pitch (y)", "yaw (z)")

#: Figures are written at this resolution (a 10 x 9 in analysis figure is 1000 x 900 px).
DPI = 100
#: a figure title's lines are wrapped at this many characters (a 10-inch figure's width)
TITLE_WIDTH_CHARS = 100
#: The statuses in which the detector tests the residual.  In the others
#: (learning, stale, disarmed, on the ground, low rate) the residual and f-hat
#: are not compared with anything, so the figures shade those spans and do not
#: draw the residual or f-hat there.
TESTING = (Status.HEALTHY, Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS)
#: Bottom to top in the status panel: alarms on top.
STATUS_ORDER = (Status.LOW_RATE, Status.GROUND, Status.DISARMED, Status.STALE, Status.LEARNING,
                Status.HEALTHY, Status.SUSPECT, Status.AMBIGUOUS, Status.FAULT)
#: Alert severity -> (colour, legend text).
ALERT_STYLE = {
    "CRITICAL": ("red", "CRITICAL alert"),
    "WARNING": ("orange", "WARNING alert"),
    "NOTICE": ("green", "NOTICE alert"),
}
NOT_TESTING_LABEL = "detector not testing"
#: Top of a residual panel, in thresholds.  A large loss drives the residual
#: to 20x its threshold; drawn to scale, everything below the detection line
#: (what a reader compares with 1) would be squashed into a sliver.
RESIDUAL_TOP = 6.0
#: Units of the gains: k |eps|^(1/2) and w are rad/s^2 (eq 10), w' = l sign(eps).
K_UNIT = r"(rad/s)$^{1/2}$/s"
L_UNIT = r"rad/s$^3$"
#: No "+5e2" offsets or "1e-4" multipliers on any axis: every tick reads as the value.
_RC = {"axes.formatter.useoffset": False, "axes.formatter.limits": (-6, 6), "axes.grid": True,
       "grid.alpha": 0.3, "font.size": 9, "legend.fontsize": 8, "legend.frameon": False,
       "figure.dpi": DPI, "savefig.dpi": DPI}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _figure(figsize, nrows: int = 1, height_ratios=None):
    """A constrained-layout figure (no dead space) with ``nrows`` axes sharing x."""
    plt = _plt()
    with plt.rc_context(_RC):
        fig = plt.figure(figsize=figsize, layout="constrained")
        axs = fig.subplots(nrows, 1, sharex=True, squeeze=False, height_ratios=height_ratios)[:, 0]
    return fig, list(axs)


def _save(fig, path: str | Path, force: bool) -> Path:
    """Write ``fig`` as a 256-colour PNG: line plots need no more, and the file is
    ~3x smaller than matplotlib's RGBA one (Pillow comes with matplotlib)."""
    from PIL import Image

    plt = _plt()
    with plt.rc_context(_RC):
        fig.set_dpi(DPI)
        fig.canvas.draw()
        img = Image.frombuffer("RGBA", fig.canvas.get_width_height(), fig.canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    plt.close(fig)
    with atomic_path(path, force) as tmp:
        img.convert("RGB").quantize(colors=256).save(tmp, format="png", optimize=True)
    return Path(path)


def _legend_right(ax, extra=(), **kw) -> None:
    """Legend outside the axes, right: never over the data.  ``extra``: more handles."""
    handles = ax.get_legend_handles_labels()[0] + list(extra)
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def _testing(hist: dict) -> np.ndarray:
    return np.isin(hist["status"], [STATUS_CODES[s] for s in TESTING])


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) of each run of ``mask``; a step lasts until the next one (steps-post)."""
    if not len(t):
        return []
    m = np.r_[False, mask.astype(bool), False]
    d = np.diff(m.astype(int))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    t_next = np.r_[t[1:], t[-1]]
    return [(float(t[a]), float(t_next[b - 1])) for a, b in zip(starts, ends)]


def _shade_not_testing(axs, t: np.ndarray, testing: np.ndarray) -> bool:
    spans = _spans(t, ~testing)
    for ax in axs:
        for a, b in spans:
            ax.axvspan(a, b, color="0.88", lw=0, zorder=0)
    return bool(spans)


def _not_testing_handle():
    from matplotlib.patches import Patch

    return Patch(color="0.88", label=NOT_TESTING_LABEL)


def _mark_alerts(axs, alerts) -> list[str]:
    """Vertical lines at the alerts, coloured by severity; returns the severities drawn."""
    seen: list[str] = []
    for a in alerts or ():
        colour = ALERT_STYLE.get(a.severity, ("grey", ""))[0]
        for ax in axs:
            ax.axvline(a.t_s, color=colour, lw=0.8, ls="--", alpha=0.8)
        if a.severity not in seen:
            seen.append(a.severity)
    return seen


def _alert_handles(severities) -> list:
    from matplotlib.lines import Line2D

    out = []
    for sev in ALERT_STYLE:  # a fixed order, whatever came first
        if sev in severities:
            colour, label = ALERT_STYLE[sev]
            out.append(Line2D([], [], color=colour, lw=0.8, ls="--", label=label))
    out += [Line2D([], [], color="grey", lw=0.8, ls="--", label=f"{s} alert")
            for s in severities if s not in ALERT_STYLE]
    return out


def _residual_panel(ax, t: np.ndarray, hist: dict, z_threshold: float, testing: np.ndarray,
                    z_label: str = "test statistic z (best rotor)") -> None:
    """Residuals in units of the threshold, linear: 1.0 is the detection line."""
    z = np.where(testing, hist["z"] / z_threshold, np.nan)
    za = np.where(testing[:, None], hist["z_axis"] / z_threshold, np.nan)
    for j in range(3):
        ax.plot(t, za[:, j], lw=0.6, alpha=0.85, label=f"{AXES[j].split()[0]} |r|/σ")
    ax.plot(t, z, color="k", lw=1.0, label=z_label)
    ax.axhline(1.0, color="red", lw=1.0, label=f"threshold ({z_threshold:g} σ)")
    finite = np.isfinite(z)
    peak = float(np.nanmax(np.r_[z[finite], za[np.isfinite(za)], 0.0]))
    top = min(RESIDUAL_TOP, max(1.5, 1.1 * peak))
    ax.set_ylim(0.0, top)
    if finite.any() and np.nanmax(z) > top:
        i = int(np.nanargmax(z))
        ax.text(0.01, 0.96, f"z off scale: peak {z[i]:.1f} × threshold at {t[i]:.2f} s",
                transform=ax.transAxes, va="top", fontsize=8,
                bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    if not testing.any():
        ax.text(0.5, 0.5, "the detector never tested this log (see the status panel)", transform=ax.transAxes,
                ha="center", va="center", bbox={"facecolor": "white", "edgecolor": "none"})
    ax.set_ylabel("residual / threshold")


def _fhat_panel(ax, t: np.ndarray, f_hat: np.ndarray, testing: np.ndarray, label: str = "motor {i}") -> None:
    fh = np.where(testing[:, None], f_hat, np.nan)
    for i in range(fh.shape[1]):
        ax.plot(t, fh[:, i], lw=0.9, label=label.format(i=i + 1))
    hi = float(np.nanmax(fh)) if np.isfinite(fh).any() else 1.0
    ax.set_ylim(-0.05, max(1.1, min(1.55, hi + 0.05)))
    ax.set_ylabel("f-hat (thrust left)")


def _gains_panels(ax_k, ax_l, t: np.ndarray, hist: dict) -> None:
    """k (eq 13) and l (eq 14) per axis, with units, from 0."""
    for ax, key, eq, unit in ((ax_k, "k", 13, K_UNIT), (ax_l, "l", 14, L_UNIT)):
        v = hist[key]
        for j in range(3):
            ax.plot(t, v[:, j], lw=1.0, ls=("-", "--", ":")[j], label=f"{key} {AXES[j]}")
        ax.set_ylim(0.0, 1.15 * float(v.max()) if v.size and v.max() > 0 else 1.0)
        ax.set_ylabel(f"{key} (eq {eq}), {unit}")
        lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 0.0)
        if hi > 0 and hi - lo < 0.01 * hi:
            # On this scale the line is flat; say by how much it does move.
            digits = 3 + int(np.ceil(np.log10(hi / max(hi - lo, 1e-12 * hi))))
            moves = (f"{key} = {lo:.{digits}g} throughout" if hi == lo else
                     f"{key} moves only from {lo:.{digits}g} to {hi:.{digits}g} ({_plain(100 * (hi - lo) / lo)} %)")
            ax.text(0.01, 0.06, moves,
                    transform=ax.transAxes, fontsize=8, va="bottom",
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8})


def _plain(x: float, digits: int = 2) -> str:
    """``x`` to ``digits`` significant digits, never in e-notation (0.00004, not 4e-05)."""
    return np.format_float_positional(x, precision=digits, unique=False, fractional=False, trim="-")


def _status_panel(ax, t: np.ndarray, status: np.ndarray) -> None:
    present = set(np.unique(status).tolist()) | {STATUS_CODES[Status.HEALTHY], STATUS_CODES[Status.FAULT]}
    rows = [s for s in STATUS_ORDER if STATUS_CODES[s] in present]
    pos = np.zeros(len(STATUS_BY_CODE), dtype=int)
    for i, s in enumerate(rows):
        pos[STATUS_CODES[s]] = i
    ax.plot(t, pos[status] if len(status) else [], drawstyle="steps-post", lw=1.0, color="k")
    ax.set_yticks(range(len(rows)), [s.value for s in rows])
    ax.set_ylim(-0.5, len(rows) - 0.5)
    ax.set_ylabel("status")


def plot_history(hist: dict, path: str | Path, *, title: str = "", verdict: str = "", vehicle: str = "",
                 alerts=None, z_threshold: float | None = None, gyro_t: np.ndarray | None = None,
                 gyro: np.ndarray | None = None, gains: bool = False, force: bool = False) -> Path:
    """Write the analysis figure (PNG) of one log; see :func:`history_figure`."""
    fig = history_figure(hist, title=title, verdict=verdict, vehicle=vehicle, alerts=alerts,
                         z_threshold=z_threshold, gyro_t=gyro_t, gyro=gyro, gains=gains)
    return _save(fig, path, force)


def history_figure(hist: dict, *, title: str = "", verdict: str = "", vehicle: str = "", alerts=None,
                   z_threshold: float | None = None, gyro_t: np.ndarray | None = None,
                   gyro: np.ndarray | None = None, gains: bool = False):
    """The analysis figure as a matplotlib Figure.

    Panels: gyro rates (rad/s); residuals divided by the detection threshold
    (linear, 1.0 = the detection line; needs ``z_threshold``, in sigmas);
    optionally (``gains``) the observer gains k and l with units; f-hat per
    rotor; the detector status.  Spans where the detector was not testing are
    shaded and carry no residual or f-hat.  Alerts are vertical lines in every
    panel (red CRITICAL, orange WARNING, green NOTICE), explained in the status
    panel's legend.  The title is ``"<title>: <verdict>"`` over
    ``"vehicle: <vehicle>"``.  ``hist`` is :meth:`mavfdi.monitor.History.arrays`.
    """
    t = hist["t_s"]
    testing = _testing(hist)
    names = ["gyro"] + (["residual"] if z_threshold is not None else []) + (["k", "l"] if gains else []) \
        + ["f", "status"]
    heights = {"gyro": 1.0, "residual": 1.3, "k": 0.8, "l": 0.8, "f": 1.1, "status": 0.8}
    fig, axs = _figure((10, 1.9 * sum(heights[n] for n in names) + 0.8), len(names), [heights[n] for n in names])
    ax_of = dict(zip(names, axs))
    ax = ax_of["gyro"]
    if gyro_t is not None and gyro is not None and len(gyro_t):
        for j in range(3):
            ax.plot(gyro_t, gyro[:, j], lw=0.6, label=AXES[j])
        _legend_right(ax)
    ax.set_ylabel("gyro (rad/s)")
    if z_threshold is not None:
        _residual_panel(ax_of["residual"], t, hist, z_threshold, testing)
    if gains:
        _gains_panels(ax_of["k"], ax_of["l"], t, hist)
    _fhat_panel(ax_of["f"], t, hist["f_hat"], testing)
    for n in ("residual", "k", "l", "f"):
        if n in ax_of and (testing.any() or n in ("k", "l")):  # no legend for lines never drawn
            _legend_right(ax_of[n])
    _status_panel(ax_of["status"], t, hist["status"])
    shaded = _shade_not_testing([ax_of[n] for n in names if n != "status"], t, testing)
    severities = _mark_alerts(axs, alerts)
    handles = _alert_handles(severities) + ([_not_testing_handle()] if shaded else [])
    if handles:
        ax_of["status"].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                               borderaxespad=0.0, title="markers (all panels)", title_fontsize=8)
    t_all = [x for x in (t, gyro_t) if x is not None and len(x)]
    if t_all:
        axs[-1].set_xlim(min(float(x[0]) for x in t_all), max(float(x[-1]) for x in t_all))
    axs[-1].set_xlabel("time since first record (s)")
    head = f"{title}: {verdict}" if title and verdict else (title or verdict)
    lines = [x for x in (head, f"vehicle: {vehicle}" if vehicle else "") if x]
    if lines:
        # wrapped: a vehicle line naming the log's parameters runs past the figure's edge
        fig.suptitle("\n".join(textwrap.fill(x, TITLE_WIDTH_CHARS) for x in lines))
    return fig


def _mark_truth(ax, onset_s: float | None, detected_s: float | None) -> None:
    if onset_s is not None:
        ax.axvline(onset_s, color="tab:purple", lw=1.2, ls="-.", label=f"fault onset ({onset_s:g} s)")
    if detected_s is not None:
        delay = "" if onset_s is None else f", +{detected_s - onset_s:.3f} s"
        ax.axvline(detected_s, color="red", lw=0.9, ls="--", label=f"fault declared ({detected_s:.3f} s{delay})")


def paper_case_figures(case_result: dict, fig_numbers: dict, z_threshold: float) -> list[tuple[str, object]]:
    """The four figures of one paper case as ``[(file name, Figure), ...]``: observer
    errors (Fig 2), gains k and l (Fig 3), residuals against the threshold (Fig 4),
    f-hat against time (Figs 5/6).  ``case_result`` is :func:`mavfdi.paper.run_case`'s;
    its ``onset_s`` is marked in each figure, and the time the detector declared
    the fault (``record["detect_delay_s"]`` after it) in Figs 4-6."""
    onset_s = case_result.get("onset_s")
    h = case_result["history"]
    rec = case_result["record"]
    t = h["t_s"]
    name = rec["name"]
    testing = _testing(h)
    delay = rec.get("detect_delay_s")
    detected = None if onset_s is None or delay is None else onset_s + delay
    out = []

    # Fig 2: observer errors
    fig, axs = _figure((8, 6), 3)
    for j in range(3):
        axs[j].plot(t, h["eps"][:, j], lw=0.7)
        axs[j].set_ylabel(f"e {AXES[j]} (rad/s)")
        _mark_truth(axs[j], onset_s, None)
    _legend_right(axs[0])
    axs[-1].set_xlabel("t (s)")
    axs[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(f"{name}: observer error " + r"$e = \omega - \hat\omega$" + " (paper Fig 2)")
    out.append((f"{name}_fig{fig_numbers['errors']}_errors.png", fig))

    # Fig 3: gains
    fig, axs = _figure((8, 6), 2)
    _gains_panels(axs[0], axs[1], t, h)
    for ax in axs:
        _mark_truth(ax, onset_s, None)
        _legend_right(ax)
    axs[-1].set_xlabel("t (s)")
    axs[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(f"{name}: adaptive gains (paper Fig 3)")
    out.append((f"{name}_fig{fig_numbers['gains']}_gains.png", fig))

    # Fig 4: residuals
    fig, axs = _figure((8, 4), 1)
    ax = axs[0]
    _residual_panel(ax, t, h, z_threshold, testing, z_label="z (weighted, best rotor)")
    _mark_truth(ax, onset_s, detected)
    shaded = _shade_not_testing([ax], t, testing)
    _legend_right(ax, extra=[_not_testing_handle()] if shaded else [])
    ax.set_xlabel("t (s)")
    ax.set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(f"{name}: residuals over the threshold of eq (23) (paper Fig 4)")
    out.append((f"{name}_fig{fig_numbers['residuals']}_residuals.png", fig))

    # Figs 5/6: f-hat
    fig, axs = _figure((8, 4), 1)
    ax = axs[0]
    _fhat_panel(ax, t, h["f_hat"], testing, label="f{i} estimate")
    tt = [float(t[0]), onset_s, onset_s, float(t[-1])] if onset_s is not None else [float(t[0]), float(t[-1])]
    ff = [1.0, 1.0, rec["f_true"], rec["f_true"]] if onset_s is not None else [rec["f_true"]] * 2
    ax.plot(tt, ff, color="grey", lw=1.2, ls=":", label=f"true f{rec['rotor']} ({rec['f_true']:g} after onset)")
    _mark_truth(ax, onset_s, detected)
    shaded = _shade_not_testing([ax], t, testing)
    _legend_right(ax, extra=[_not_testing_handle()] if shaded else [])
    ax.set_xlabel("t (s)")
    ax.set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(f"{name}: fault reconstruction (paper Fig {fig_numbers['f']})")
    out.append((f"{name}_fig{fig_numbers['f']}_f.png", fig))
    return out


def plot_paper_case(case_result: dict, out_dir: Path, fig_numbers: dict, z_threshold: float,
                    force: bool = False) -> list[Path]:
    """Write :func:`paper_case_figures` as PNGs in ``out_dir``; returns their paths."""
    return [_save(fig, Path(out_dir) / fname, force)
            for fname, fig in paper_case_figures(case_result, fig_numbers, z_threshold)]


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
