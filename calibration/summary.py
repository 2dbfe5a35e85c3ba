"""``report.md``: the calibration in a page, made from the ``report.json`` dict."""

from __future__ import annotations

from collections.abc import Mapping


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _verdict(report: Mapping) -> str:
    effects = report["effects"]
    if not effects:
        text = ("**No effect added** (`effect: null`): no candidate effect is significant "
                "on the held-out runs.")
    else:
        text = "**Effect found: " + ", ".join(
            f"`{name}` (" + ", ".join(f"{k} = {_fmt(v)}" for k, v in p.items()) + ")"
            for name, p in effects.items()) + "**, added to the model."
    return f"{text} {report['structure']['message'].capitalize()}."


def _cell(text: str) -> str:
    """``text`` safe in a Markdown table cell (a ``|`` would end the cell)."""
    return text.replace("|", "\\|")


def _candidate_rows(report: Mapping) -> list[str]:
    rows = ["| round | candidate | follows | explains (correlation r; in position) | "
            "BIC drop | validation gain | verdict |", "|---|---|---|---|---|---|---|"]
    for c in report["candidates"]:
        explains = "-" if c["explains"] is None else (
            f"{100 * c['explains']:.1f} % (r = {c['correlation']:.2f}; "
            f"{100 * c['position_share']:.0f} %)")
        gain = "-" if c["validation_gain"] is None else f"{100 * c['validation_gain']:+.1f} %"
        verdict = "**accepted**" if c["accepted"] else "; ".join(c["reasons"]) or "significant"
        rows.append(f"| {c['round']} | `{c['name']}` | {_cell(c['signal'])} | {explains} | "
                    f"{_fmt(c['bic_drop'])} | {gain} | {_cell(verdict)} |")
    return rows


def summary_markdown(report: Mapping) -> str:
    """The text of ``report.md``."""
    files = report["files"]
    lines = [
        f"# Calibration of the {report['axis']} gimbal",
        "",
        _verdict(report),
        "",
        "Fit % (3.9) of the position on the held-out validation runs (mean over runs), with "
        "the plant code of models/:",
        "",
        "| model | fit % | position RMS |",
        "|---|---|---|",
        f"| thesis model (the file calibrated from) | {report['fit_thesis']:.2f} | "
        f"{1e6 * report['position_rms_thesis']:.1f} µrad |",
        f"| base model fitted (**before**) | {report['fit_before']:.2f} | "
        f"{1e6 * report['position_rms_before']:.1f} µrad |",
        f"| calibrated model (**after**) | {report['fit_after']:.2f} | "
        f"{1e6 * report['position_rms_after']:.1f} µrad |",
        "",
        f"Estimation runs ({len(report['estimation'])}): "
        + ", ".join(f"`{n}`" for n in report["estimation"]),
        "",
        f"Validation runs ({len(report['validation'])}, held out): "
        + ", ".join(f"`{n}`" for n in report["validation"]),
        "",
        f"Measurement noise (the residual weights): position "
        f"{1e6 * report['noise']['position']:.1f} µrad, current "
        f"{1e3 * report['noise']['current']:.2f} mA.",
        "",
        "## Candidate effects",
        "",
        *_candidate_rows(report),
        "",
        "## Parameters",
        "",
        "| parameter | value |",
        "|---|---|",
        *(f"| `{k}` | {_fmt(v)} |" for k, v in report["parameters"].items()),
        "",
        f"Parameter file: `{files['parameters']}` (load it as a plant FMU's `parameter_file`, "
        f"a scenario's `parameters`, or bake it with `build.py --calibrated`); the base model "
        f"alone: `{files['base_parameters']}`.",
    ]
    plots = [files[k] for k in ("validation_plot", "residual_plot", "candidate_plot")
             if k in files]
    if plots:
        lines += ["", "Figures: " + ", ".join(f"[{p}]({p})" for p in plots) + "."]
    if report.get("warnings"):
        lines += ["", "## Warnings", "", *(f"- {w}" for w in report["warnings"])]
    lines += ["", f"Calibration time: {report['seconds']:.1f} s.", ""]
    return "\n".join(lines)
