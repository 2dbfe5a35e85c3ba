"""``report.md``: the calibration in a page, made from the ``report.json`` dict."""

from __future__ import annotations

from collections.abc import Mapping

#: what a chosen candidate's verdict adds when the starting model was kept
KEPT_NOTE = "; but the starting model was kept: it predicts the held-out runs at least as well"


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def verdict_paragraph(report: Mapping) -> str:
    """The finding, and what the written model leaves of the held-out runs (with the
    fitted model's figure too when the starting model was kept)."""
    effects = report["effects"]
    if report["kept_start"]:
        text = ("**Nothing better than the starting model was found**: the parameter file "
                "calibrated from predicts the held-out runs at least as well as the fitted "
                "model, so `calibrated.toml` holds the starting model (`effect: null`).")
    elif not effects:
        text = ("**No effect added** (`effect: null`): no candidate effect is significant "
                "on the held-out runs.")
    else:
        text = "**Effect found: " + ", ".join(
            f"`{name}` (" + ", ".join(f"{k} = {_fmt(v)}" for k, v in p.items()) + ")"
            for name, p in effects.items()) + "**, added to the model."
    structure = report["structure"]
    text = f"{text} {_sentence(structure['message'])}."
    if report["kept_start"]:  # the fitted model is not the one written: its figure too
        text += (f" (By comparison, {structure['fitted']['message']}, in the calibration's "
                 "own simulation.)")
    return text


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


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
        verdict = f"**accepted** ({c['choice']})" if c["accepted"] else \
            "; ".join(c["reasons"]) or f"significant, {c['choice']}" + (
                KEPT_NOTE if report["kept_start"] and c["choice"].startswith("chosen") else "")
        rows.append(f"| {c['round']} | `{c['name']}` | {_cell(c['signal'])} | {explains} | "
                    f"{_fmt(c['bic_drop'])} | {gain} | {_cell(verdict)} |")
    return rows


def _fit_cell(report: Mapping, model: str) -> str:
    value = report[f"fit_{model}"]
    note = report["fit_notes"].get(model)
    text = "-" if value is None else f"{value:.2f}"
    return f"{text} ({note})" if note else text


def _interval_rows(report: Mapping) -> list[str]:
    intervals = report["parameter_intervals"]
    if not intervals:
        return ["No fitted parameters: the starting model was kept."]
    rows = ["| parameter | value | 95 % interval |", "|---|---|---|"]
    for key, (low, high) in intervals.items():
        rows.append(f"| `{key}` | {_fmt(report['parameters'].get(key))} | "
                    f"[{_fmt(low)}, {_fmt(high)}] |")
    return rows


def summary_markdown(report: Mapping) -> str:
    """The text of ``report.md``."""
    files = report["files"]
    lines = [
        f"# Calibration of the {report['axis']} gimbal",
        "",
        verdict_paragraph(report),
        "",
        "Fit % (3.9) of the position on the held-out validation runs, pooled over their "
        "samples (each run's spread about its own mean), with the plant code of models/:",
        "",
        "| model | fit % | position RMS |",
        "|---|---|---|",
        f"| starting model (the file calibrated from) | {_fit_cell(report, 'start')} | "
        f"{1e6 * report['position_rms_start']:.1f} µrad |",
        f"| base model fitted (**before**) | {_fit_cell(report, 'before')} | "
        f"{1e6 * report['position_rms_before']:.1f} µrad |",
        f"| calibrated model written (**after**) | {_fit_cell(report, 'after')} | "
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
        *(["Not considered: " + "; ".join(f"`{k}` ({v})" for k, v in
                                           report["not_considered"].items()), ""]
          if report["not_considered"] else []),
        "## Parameters",
        "",
        "Fitted values with their 95 % intervals (from the Jacobian of the weighted residual,"
        " with the samples of a run counted as correlated: calibration/uncertainty.py):",
        "",
        *_interval_rows(report),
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
