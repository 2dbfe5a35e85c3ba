"""loop.png of ``gimbal loop`` (orchestration/loop_report.py): its legends cover no bar and
no bar label. Drawn from a summary of loop.json's shape with figures of the sizes a loop
gives (thesis model errors of some mrad, calibrated ones of some hundred µrad, the tallest
bars at the right of a panel, where the legends used to sit)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.transforms import Bbox

from orchestration.loop_report import loop_plot

AMPLITUDES = (0.3, 0.35, 0.4, 0.45, 0.5, -0.3, -0.35, -0.4, -0.45, -0.5)  # V


def summary() -> dict:
    """loop.json's ``axes``, ``runs`` and ``tuning``, with seeded figures."""
    rng = np.random.default_rng(3)
    runs = []
    for axis in ("inner", "outer"):
        for k, amplitude in enumerate(AMPLITUDES):
            name = f"{axis}_step_{k:02d}_{amplitude:+.2f}V.csv"
            role = "validation" if k % 3 == 1 else "estimation"
            for model, low, high in (("thesis", 2e-3, 2e-2), ("calibrated", 5e-5, 5e-4)):
                runs.append({"axis": axis, "name": name, "model": model, "role": role,
                             "rms": float(rng.uniform(low, high)), "fit": 90.0})
        runs[-1]["rms"] = runs[-2]["rms"] = 1.5e-2  # the last step test: tall bars, right
        for model, value in (("thesis", 3e-3), ("calibrated", 2e-4)):
            runs.append({"axis": axis, "name": "flare", "model": model, "role": "flare",
                         "rms": value, "fit": 90.0})
    tuning = {axis: {"flare_max_mrms": {
        "thesis_tuning": {"rig": 12.1e-3 * scale, "model": 12.0e-3 * scale},
        "tuned": {"rig": 3.1e-3 * scale, "model": 3.0e-3 * scale}}}
        for axis, scale in (("inner", 1.0), ("outer", 0.1))}
    return {"axes": {"inner": {}, "outer": {}}, "runs": runs, "tuning": tuning}


def test_the_legends_cover_no_bar_and_no_bar_label():
    fig = loop_plot(summary())
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
        assert len(legends) >= 2  # the models' colours and the tunings
        boxes = [leg.get_window_extent(renderer) for leg in legends]
        labels = [t for ax in fig.axes for t in ax.texts]
        # what is seen of each bar: a bar on a log axis is clipped at the axes' bottom
        bars = [Bbox.intersection(b.get_window_extent(renderer), ax.bbox)
                for ax in fig.axes for b in ax.patches]
        assert len(labels) == len(bars) > 40  # every bar labelled
        for box in boxes:
            for text in labels:
                assert not box.overlaps(text.get_window_extent(renderer)), text.get_text()
            for bar in bars:
                assert bar is None or not box.overlaps(bar), bar
        # and the legends stay on the figure
        page = fig.bbox
        for box in boxes:
            assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and \
                box.y1 <= page.y1, box
    finally:
        plt.close(fig)
