"""``loop.json``, ``loop.md`` and ``loop.png`` of ``gimbal loop``: the model-versus-device
error before (thesis model) and after (calibrated model), per gimbal, and the flare's max
mRMS of the thesis tuning and the controllers tuned on the calibrated models."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

STAGES = (("step_tests_validation", "step tests held out of the calibration"),
          ("step_tests_all", "all step tests"),
          ("flare", "flare scenario (closed loop, final controllers)"))
COLOURS = {"thesis": "tab:gray", "calibrated": "tab:blue"}
#: the tunings and where they ran, as loop.md and loop.png name them
TUNINGS = {"thesis_tuning": "thesis tuning", "tuned": "tuned"}
WHERE = {"rig": "rig", "model": "calibrated model"}


def _table(entry: dict) -> list[str]:
    rows = ["| runs | thesis model | calibrated model | error ratio |", "|---|---|---|---|"]
    for key, label in STAGES:
        before, after = entry[key]["thesis"], entry[key]["calibrated"]
        ratio = before["position_rms"] / after["position_rms"]
        rows.append(f"| {label} | {1e6 * before['position_rms']:.1f} µrad "
                    f"(fit {before['fit_mean']:.1f} %) | {1e6 * after['position_rms']:.1f} µrad "
                    f"(fit {after['fit_mean']:.1f} %) | {ratio:.1f} x smaller |")
    return rows


def _finding(entry: dict) -> str:
    if entry["kept_start"]:
        return "nothing better than the thesis model (it was kept)"
    effect = entry["effect"]
    if not effect:
        return "no effect (`effect: null`), the base model refitted"
    return f"`{effect}` (" + ", ".join(f"{k} = {v:.4g}" for k, v in
                                       entry["effect_parameters"].items()) + ")"


def loop_markdown(summary: dict, rig: Path) -> str:
    mrms = summary["flare_max_mrms"]
    lines = ["# The loop on the rig", "", f"Rig: `{rig}` (the virtual gimbal).", ""]
    for axis, entry in summary["axes"].items():
        lines += [
            f"## The {axis} gimbal",
            "",
            f"The calibration found {_finding(entry)}; details in "
            f"[calibration/{axis}/report.md](calibration/{axis}/report.md).",
            "",
            "Model-versus-device position error (RMS of model minus device, fit % (3.9) of "
            "the device's position), model-in-the-loop reruns of what ran on the rig:",
            "",
            *_table(entry),
            "",
        ]
    lines += [
        "## Flare scenario",
        "",
        "Max mRMS (4.3) tracking error per gimbal (calibrated: both plants calibrated):",
        "",
        "| run | " + " | ".join(mrms["rig"]) + " |",
        "|---|" + "---|" * len(mrms["rig"]),
        *(f"| {run} | " + " | ".join(f"{1e3 * v:.3f} mrad" for v in mrms[run].values()) + " |"
          for run in ("rig", "thesis", "calibrated")),
        "",
        *_tuning_lines(summary.get("tuning", {})),
        "![loop](loop.png)",
        "",
    ]
    return "\n".join(lines)


def _tuning_lines(tuning: dict) -> list[str]:
    """The section on the controllers tuned on the calibrated models (none: no lines)."""
    if not tuning:
        return []
    mrad = 1e3
    lines = ["## Tuning on the calibrated models", "",
             "Each gimbal's final controller tuned on its calibrated model, as `gimbal tune "
             "--plant-parameters calibrated.toml` would (docs/tuning.md): "
             + ", ".join(f"[{axis}]({entry['report']})" for axis, entry in tuning.items())
             + ". Flare scenario, max mRMS (4.3) tracking error (mrad) of the thesis tuning "
             "and of the tuned controllers, on the rig and model-in-the-loop with both "
             "calibrated plants:", "",
             "| gimbal | tuning | " + " | ".join(WHERE.values())
             + " | tuning's own figures on the model: nominal / one extra sample / worst case |",
             "|---|---|" + "---|" * len(WHERE) + "---|"]
    for axis, entry in tuning.items():
        for key, label in TUNINGS.items():
            prefix = "baseline_" if key == "thesis_tuning" else ""
            own = " / ".join(f"{mrad * entry[f'{prefix}{figure}']:.3f}"
                             for figure in ("max_mrms", "max_mrms_delayed", "max_mrms_worst"))
            lines.append(f"| {axis} | {label} | " + " | ".join(
                f"{mrad * entry['flare_max_mrms'][key][where]:.3f}" for where in WHERE)
                + f" | {own} |")
    lines += ["", "Tuned gains: " + "; ".join(
        f"{axis} " + ", ".join(f"{g} = {v:.4g}" for g, v in entry["gains"].items())
        for axis, entry in tuning.items())
        + (". Feasible in every case of its tuning (below 24 V, clear of the end stops): "
           + ", ".join(f"{axis} {'yes' if entry['feasible'] else 'no'}"
                       for axis, entry in tuning.items())) + ".", ""]
    return lines


def _log_axis_with_every_bar(ax, values) -> None:
    """A log y axis whose floor lies below the smallest bar (matplotlib's automatic floor
    can cut a small bar, the calibrated one, off entirely), each bar labelled."""
    positive = [v for v in values if v > 0]
    ax.set_yscale("log")
    if positive:
        ax.set_ylim(bottom=min(positive) / 3, top=max(positive) * 3)
    for container in ax.containers:
        ax.bar_label(container, fmt="%.0f", fontsize=6, padding=1)


def loop_plot(summary: dict):
    """loop.png's figure (matplotlib; the caller saves and closes it). The legends sit
    outside the panels, where no bar or bar label can be (the models' colours once above the
    panels, the tunings' below their panel): inside, one covered the labels of the tallest
    bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_names = list(summary["axes"])
    tuning = summary.get("tuning", {})
    extra = [1.4] + ([1.6] if tuning else [])
    fig, panels = plt.subplots(1, len(axes_names) + len(extra),
                               figsize=(6 * len(axes_names) + 4 * len(extra), 5.4),
                               gridspec_kw={"width_ratios": [3] * len(axes_names) + extra})
    for ax, axis in zip(panels, axes_names, strict=False):
        runs = [r for r in summary["runs"] if r["role"] != "flare" and r["axis"] == axis]
        names = sorted({r["name"] for r in runs})
        x = np.arange(len(names))
        shown = []
        for offset, model in ((-0.2, "thesis"), (0.2, "calibrated")):
            values = [next(1e6 * r["rms"] for r in runs
                           if r["name"] == n and r["model"] == model) for n in names]
            ax.bar(x + offset, values, 0.4, color=COLOURS[model], label=f"{model} model")
            shown += values
        held = [n for n in names if any(r["name"] == n and r["role"] == "validation"
                                        for r in runs)]
        ax.set_xticks(x, [n.replace(".csv", "") + (" *" if n in held else "") for n in names],
                      rotation=60, ha="right", fontsize=7)
        _log_axis_with_every_bar(ax, shown)
        ax.set_ylabel("position RMS, model - device (µrad)")
        ax.set_title(f"{axis} gimbal step tests (* held out of the calibration)")
    if tuning:
        _tuning_panel(panels[-1], tuning)
    flare = panels[len(axes_names)]
    flare_runs = [r for r in summary["runs"] if r["role"] == "flare"]
    labels = [f"{r['axis']}\n{r['model']}" for r in flare_runs]
    flare_values = [1e6 * r["rms"] for r in flare_runs]
    flare.bar(labels, flare_values, color=[COLOURS[r["model"]] for r in flare_runs])
    _log_axis_with_every_bar(flare, flare_values)
    flare.set_ylabel("position RMS, model - device (µrad)")
    flare.set_title("flare scenario")
    fig.suptitle("model-versus-device error before (thesis model) and after (calibrated)"
                 + ("; flare max mRMS, thesis tuning vs tuned" if tuning else ""))
    handles, names = panels[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.93), ncol=2,
               fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.88))
    return fig


def loop_figure(summary: dict, out: Path) -> None:
    import matplotlib.pyplot as plt

    fig = loop_plot(summary)
    fig.savefig(out / "loop.png", dpi=110)
    plt.close(fig)


def _tuning_panel(ax, tuning: dict) -> None:
    """The flare's max mRMS per gimbal: thesis tuning and tuned, rig and model."""
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    x = np.arange(len(tuning))
    bars = [(key, where) for key in TUNINGS for where in WHERE]
    width = 0.8 / len(bars)
    shown = []
    for k, (key, where) in enumerate(bars):
        values = [1e3 * entry["flare_max_mrms"][key][where] for entry in tuning.values()]
        ax.bar(x + (k - (len(bars) - 1) / 2) * width, values, width,
               label=f"{TUNINGS[key]}, {WHERE[where]}",
               color="tab:gray" if key == "thesis_tuning" else "tab:green",
               hatch="" if where == "rig" else "//", edgecolor="white")
        shown += values
    ax.set_xticks(x, list(tuning))
    ax.set_yscale("log")
    ax.set_ylim(min(shown) / 2, max(shown) * 3)
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    for container in ax.containers:
        ax.bar_label(container, fmt="%.2f", fontsize=6, padding=1)
    ax.set_ylabel("flare max mRMS (4.3) (mrad)")
    ax.set_title("tuned on the calibrated models")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2)


def write_loop_files(summary: dict, settings, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "loop.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    (out / "loop.md").write_text(loop_markdown(summary, settings.rig))
    loop_figure(summary, out)
