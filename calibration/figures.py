"""The calibration's figures (PNG, matplotlib, no display needed).

- ``validation.png``: each held-out run, measured position against the base model
  (before) and the calibrated model (after), and both errors;
- ``residuals.png``: the base model's position and current residuals on every run, the
  signature the candidate effects are tested against;
- ``candidates.png``: each candidate's evidence (share of the residual it explains, BIC
  drop, validation gain), the significant ones marked.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from calibration.analysis import BIC_DROP, VALIDATION_GAIN
from calibration.pipeline import Calibration
from calibration.replay import replay_all

COLOURS = {"measured": "black", "thesis": "tab:gray", "before": "tab:orange",
           "after": "tab:blue"}
MAX_PANELS = 6


def _validation_figure(models, noise: float, out: Path) -> str:
    runs = models.replays["after"][:MAX_PANELS]
    fig, axes = plt.subplots(2, len(runs), figsize=(3.6 * len(runs), 6), squeeze=False,
                             sharex="col")
    for j, after in enumerate(runs):
        run = after.run
        top, bottom = axes[0, j], axes[1, j]
        top.plot(run.time, 1e3 * run.position, ".", ms=2, color=COLOURS["measured"],
                 label="measured")
        same = np.array_equal(models.replays["before"][j].position, after.position)
        for key in ("before", "after"):
            r = models.replays[key][j]
            fit = r.fit(noise).value
            # when the calibration kept the base model the curves coincide: "after" is
            # drawn dashed on top, so that both stay visible
            style = {"ls": "--", "lw": 1.6} if key == "after" and same else {}
            note = ", same as before" if key == "after" and same else ""
            top.plot(run.time, 1e3 * r.position, color=COLOURS[key], **style,
                     label=f"{key} ({'-' if fit is None else f'{fit:.1f}'} %{note})")
            bottom.plot(run.time, 1e6 * r.position_error, color=COLOURS[key], **style,
                        label=key + note)
        top.set_title(Path(run.name).name, fontsize=8)
        top.legend(fontsize=7)
        bottom.set_xlabel("time (s)")
        bottom.axhline(0.0, color="black", lw=0.5)
    axes[0, 0].set_ylabel("position (mrad)")
    axes[1, 0].set_ylabel("model - measured (µrad)")
    fig.suptitle("held-out validation runs: measured vs model before and after (fit % (3.9))")
    fig.tight_layout()
    fig.savefig(out / "validation.png", dpi=110)
    plt.close(fig)
    return "validation.png"


def _residual_figure(cal: Calibration, models, out: Path) -> str:
    # the validation runs' replays of the base model are in ``models`` already
    replays = [*replay_all(models.before, cal.estimation, cal.base.problem.batch.quantum),
               *models.replays["before"]]
    held_out = len(replays) - len(models.replays["before"])
    fig, (pos, cur) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    for i, r in enumerate(replays):
        name = Path(r.run.name).stem + (" (held out)" if i >= held_out else "")
        pos.plot(r.run.time, 1e6 * r.position_error, lw=0.8, label=name)
        cur.plot(r.run.time, 1e3 * r.current_error, lw=0.8, label=name)
    sigma = cal.base.problem.sigma
    for ax, s in ((pos, 1e6 * sigma.position), (cur, 1e3 * sigma.current)):
        ax.axhspan(-s, s, color="tab:green", alpha=0.15, label="noise level (1 sigma)")
    # one legend naming every run, beside the panels
    pos.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), title="run")
    pos.set_ylabel("position residual (µrad)")
    cur.set_ylabel("current residual (mA)")
    cur.set_xlabel("time in run (s)")
    pos.set_title("base model residuals on every run (what the candidate effects must explain)")
    fig.tight_layout()
    fig.savefig(out / "residuals.png", dpi=110)
    plt.close(fig)
    return "residuals.png"


def _symlog_ticks(low: float, high: float) -> list[float]:
    """Ticks of a symlog axis (linear within +-10) every second decade, so that the labels
    of a range from -1e4 to 1e8 do not overlap."""
    decades = [10.0 ** k for k in range(1, 13, 2)]
    ticks = [0.0, *decades, *(-d for d in decades)]
    inside = [t for t in ticks if low - 1e-9 <= t <= high + 1e-9]
    return sorted(inside if len(inside) >= 2 else [0.0, 10.0])


def _candidate_figure(cal: Calibration, out: Path) -> str:
    trials = [t for trials in cal.rounds for t in trials]
    labels = [f"{t.candidate.name}\n(round {i + 1})" for i, trials in enumerate(cal.rounds)
              for t in trials]
    colours = ["tab:green" if t.significant else "tab:gray" for t in trials]
    panels = (
        ("explains (% of residual)", [100 * t.evidence.explains for t in trials], None),
        ("BIC drop", [t.bic_drop for t in trials], BIC_DROP),
        ("validation gain (%)", [100 * t.validation_gain for t in trials],
         100 * VALIDATION_GAIN),
    )
    fig, axes = plt.subplots(1, 3, figsize=(14, 0.45 * len(trials) + 2), sharey=True)
    for ax, (title, values, threshold) in zip(axes, panels, strict=True):
        shown = [0.0 if not math.isfinite(v) else v for v in values]
        ax.barh(range(len(trials)), shown, color=colours)
        if title == "BIC drop":  # from -10 to 1e8: linear near 0, logarithmic beyond
            ax.set_xscale("symlog", linthresh=10.0)
            ax.set_xticks(_symlog_ticks(min(shown), max(shown)))
            ax.tick_params(axis="x", labelrotation=45, labelsize=8)
        if threshold is not None:
            ax.axvline(threshold, color="tab:red", ls="--", lw=1, label="threshold")
            ax.legend(fontsize=8)
        ax.set_title(title)
        ax.axvline(0.0, color="black", lw=0.5)
    axes[0].set_yticks(range(len(trials)), labels, fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle("candidate effects (green: significant on every test)")
    fig.tight_layout()
    fig.savefig(out / "candidates.png", dpi=110)
    plt.close(fig)
    return "candidates.png"


def write_figures(cal: Calibration, models, out: Path) -> dict[str, str]:
    """Write the figures into ``out``; returns ``{role: file name}``."""
    return {"validation_plot": _validation_figure(models, cal.base.problem.sigma.position, out),
            "residual_plot": _residual_figure(cal, models, out),
            "candidate_plot": _candidate_figure(cal, out)}
