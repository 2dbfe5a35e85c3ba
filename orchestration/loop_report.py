"""``loop.json``, ``loop.md`` and ``loop.png`` of ``gimbal loop``: the model-versus-device
error before (thesis model) and after (calibrated model)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

STAGES = (("step_tests_validation", "step tests held out of the calibration"),
          ("step_tests_all", "all step tests"),
          ("flare", "flare scenario (closed loop, final controllers)"))


def _table(summary: dict) -> list[str]:
    rows = ["| runs | thesis model | calibrated model | error ratio |", "|---|---|---|---|"]
    for key, label in STAGES:
        before, after = summary[key]["thesis"], summary[key]["calibrated"]
        ratio = before["position_rms"] / after["position_rms"]
        rows.append(f"| {label} | {1e6 * before['position_rms']:.1f} µrad "
                    f"(fit {before['fit_mean']:.1f} %) | {1e6 * after['position_rms']:.1f} µrad "
                    f"(fit {after['fit_mean']:.1f} %) | {ratio:.1f} x smaller |")
    return rows


def loop_markdown(summary: dict, rig: Path) -> str:
    effect = summary["effect"]
    found = (f"`{effect}` (" + ", ".join(f"{k} = {v:.4g}" for k, v in
                                        summary["effect_parameters"].items()) + ")"
             if effect else "no effect (`effect: null`)")
    mrms = summary["flare_max_mrms"]
    lines = [
        "# The loop on the rig",
        "",
        f"Rig: `{rig}` (the virtual gimbal). The calibration found {found}; details in "
        "[calibration/report.md](calibration/report.md).",
        "",
        "Model-versus-device position error (RMS of model minus device, fit % (3.9) of the "
        "device's position), model-in-the-loop reruns of what ran on the rig:",
        "",
        *_table(summary),
        "",
        "Flare scenario, max mRMS (4.3) tracking error per gimbal:",
        "",
        "| run | " + " | ".join(mrms["rig"]) + " |",
        "|---|" + "---|" * len(mrms["rig"]),
        *(f"| {run} | " + " | ".join(f"{1e3 * v:.3f} mrad" for v in mrms[run].values()) + " |"
          for run in ("rig", "thesis", "calibrated")),
        "",
        "![loop](loop.png)",
        "",
    ]
    return "\n".join(lines)


def loop_figure(summary: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [r for r in summary["runs"] if r["role"] != "flare"]
    names = sorted({r["name"] for r in runs})
    fig, (steps, flare) = plt.subplots(1, 2, figsize=(12, 4.5),
                                       gridspec_kw={"width_ratios": [3, 1]})
    x = np.arange(len(names))
    for offset, model, colour in ((-0.2, "thesis", "tab:gray"), (0.2, "calibrated", "tab:blue")):
        values = [next(1e6 * r["rms"] for r in runs if r["name"] == n and r["model"] == model)
                  for n in names]
        steps.bar(x + offset, values, 0.4, color=colour, label=f"{model} model")
    held = [n for n in names if any(r["name"] == n and r["role"] == "validation" for r in runs)]
    labels = [n.replace(".csv", "") + (" *" if n in held else "") for n in names]
    steps.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    steps.set_yscale("log")
    steps.set_ylabel("position RMS, model - device (µrad)")
    steps.set_title("step tests (* held out of the calibration)")
    steps.legend(loc="center left", fontsize=8)
    flare_runs = [r for r in summary["runs"] if r["role"] == "flare"]
    flare.bar([r["model"] for r in flare_runs], [1e6 * r["rms"] for r in flare_runs],
              color=["tab:gray", "tab:blue"])
    flare.set_yscale("log")
    flare.set_title("flare scenario")
    fig.suptitle("model-versus-device error before (thesis model) and after (calibrated)")
    fig.tight_layout()
    fig.savefig(out / "loop.png", dpi=110)
    plt.close(fig)


def write_loop_files(summary: dict, settings, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "loop.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    (out / "loop.md").write_text(loop_markdown(summary, settings.rig))
    loop_figure(summary, out)
