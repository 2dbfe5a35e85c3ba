"""The calibration's figures (PNG, matplotlib, no display needed).

- ``validation.png``: each held-out run, measured position against the base model
  (before) and the calibrated model (after), and both errors;
- ``residuals.png``: the base model's position and current residuals on every run, the
  signature the candidate effects are tested against;
- ``candidates.png``: each candidate's acceptance tests as the calibration judged them
  (BIC drop, held-out error, size, footprint: :func:`calibration.analysis.checks`) and why
  it was accepted or not (the failed tests, or the choice among the significant ones).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from calibration.analysis import (
    BIC_DROP,
    MIN_FOOTPRINT,
    STRONG_GAIN,
    VALIDATION_GAIN,
    checks,
)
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


#: the numeric acceptance tests (calibration.analysis.checks) candidates.png draws, one
#: panel each: the check, the panel's title, how a value is shown
CHECK_PANELS = (
    ("bic", "BIC drop on the estimation runs\n(must be > {:g})", 1.0),
    ("validation", "held-out error lowered by (%)\n(must be > {:g} %; > 50 % with "
                   "structure left)", 100.0),
    ("size", "size: Wald statistic / its 95 % point\n(must be > {:g})", 1.0),
    ("footprint", "footprint: output change when off\n(x noise, must be >= {:g})", 1.0),
)
PASS_COLOURS = {True: "tab:green", False: "tab:red", None: "lightgray"}


@dataclass
class CandidateRow:
    """One tried candidate as candidates.png draws it.

    Attributes
    ----------
    label : str
        Name and round, and ``ACCEPTED`` for the one added.
    values : dict of str to float
        Per numeric check (:data:`CHECK_PANELS`), the value drawn (NaN: not judged).
    passed : dict of str to bool or None
        Per numeric check whether it passed (None: not judged).
    verdict : str
        Why it was accepted or not: the choice among the significant candidates, or the
        failed tests (calibration.analysis.verdict, calibration.pipeline.choose).
    accepted : bool
        It is the effect written into calibrated.toml.
    """

    label: str
    values: dict[str, float]
    passed: dict[str, bool | None]
    verdict: str
    accepted: bool


def candidate_rows(cal: Calibration, kept_start: bool) -> list[CandidateRow]:
    """What candidates.png draws: every tried candidate's acceptance tests as the
    calibration judged them, and why it was taken or not."""
    rows = []
    for i, trials in enumerate(cal.rounds):
        for t in trials:
            chosen = any(t is a for a in cal.accepted)
            accepted = chosen and not kept_start
            found = {c.name: c for c in checks(t)} if t.fit is not None else {}
            values, passed = {}, {}
            for name, _, scale in CHECK_PANELS:
                c = found.get(name)
                values[name] = math.nan if c is None else scale * c.value
                passed[name] = None if c is None else c.passed
            if "strong_validation" in found:  # the stronger bar applies to this one
                passed["validation"] = passed["validation"] and found["strong_validation"].passed
            if t.significant:
                verdict = ("ACCEPTED, " if accepted else "significant, ") + t.choice
                if chosen and kept_start:
                    verdict += ("; but the starting model was kept (it predicts the held-out "
                                "runs at least as well)")
            else:
                verdict = "; ".join(t.reasons)
            label = (f"{t.candidate.name} (round {i + 1})"
                     f"\nscore test {100 * t.evidence.explains:.1f} %"
                     + ("\nACCEPTED" if accepted else ""))
            rows.append(CandidateRow(label, values, passed, verdict, accepted))
    return rows


def _candidate_figure(cal: Calibration, models, out: Path) -> str:
    rows = candidate_rows(cal, models.kept_start)
    n = max(len(rows), 1)
    fig, axes = plt.subplots(1, len(CHECK_PANELS) + 1, figsize=(21, 0.7 * n + 2.4),
                             sharey=True,
                             gridspec_kw={"width_ratios": [1] * len(CHECK_PANELS) + [2.2]})
    y = np.arange(len(rows))
    for ax, (name, title, _) in zip(axes, CHECK_PANELS, strict=False):
        threshold = {"bic": BIC_DROP, "validation": 100 * VALIDATION_GAIN, "size": 1.0,
                     "footprint": MIN_FOOTPRINT}[name]
        values = [r.values[name] for r in rows]
        shown = [0.0 if not math.isfinite(v) else v for v in values]
        ax.barh(y, shown, color=[PASS_COLOURS[r.passed[name]] for r in rows])
        for k, (v, r) in enumerate(zip(values, rows, strict=True)):
            mark = "not judged" if r.passed[name] is None else \
                f"{v:.3g}: {'pass' if r.passed[name] else 'FAIL'}"
            ax.annotate(mark, (0, k),
                        xytext=(3, 0), textcoords="offset points", va="center", fontsize=7)
        if name == "bic":  # from -10 to 1e8: linear near 0, logarithmic beyond
            ax.set_xscale("symlog", linthresh=10.0)
            ax.set_xticks(_symlog_ticks(min(shown), max(shown)))
            ax.tick_params(axis="x", labelrotation=45, labelsize=8)
        ax.axvline(threshold, color="black", ls="--", lw=1)
        if name == "validation":
            ax.axvline(100 * STRONG_GAIN, color="black", ls=":", lw=1)
        ax.axvline(0.0, color="black", lw=0.5)
        ax.set_title(title.format(threshold), fontsize=9)
    text = axes[-1]
    text.set_axis_off()
    for k, r in enumerate(rows):
        text.text(0.0, k, "\n".join(textwrap.wrap(r.verdict, 95)), va="center", fontsize=7.5,
                  fontweight="bold" if r.accepted else "normal")
    text.set_title("verdict: the tests above, then the choice among the significant ones",
                   fontsize=9)
    axes[0].set_yticks(y, [r.label for r in rows], fontsize=8)
    for tick, r in zip(axes[0].get_yticklabels(), rows, strict=True):
        tick.set_fontweight("bold" if r.accepted else "normal")
    axes[0].set_ylim(len(rows) - 0.5, -0.5)
    fig.suptitle("candidate effects: each acceptance test (green passed, red failed, gray not "
                 "judged) and why the accepted one won", fontsize=10)
    fig.text(0.01, 0.005, "score test: the share of the base model's residual a candidate "
             "explains to first order, before its refit; it starts the refit and decides "
             "only whether a second effect is tried (>= 5 %), not the acceptance",
             fontsize=7.5, style="italic")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.savefig(out / "candidates.png", dpi=110)
    plt.close(fig)
    return "candidates.png"


def write_figures(cal: Calibration, models, out: Path) -> dict[str, str]:
    """Write the figures into ``out``; returns ``{role: file name}``."""
    return {"validation_plot": _validation_figure(models, cal.base.problem.sigma.position, out),
            "residual_plot": _residual_figure(cal, models, out),
            "candidate_plot": _candidate_figure(cal, models, out)}
