"""Fig. 5: estimation RMSE of FKF and CKF, (a) normal, (b) with faulty sensor readings.

Both filters run on the same open-loop plant run; faults are those of Section VI-B
(5 sensors read z = 0 at k = 2–7, 25, 35). FKF isolates with its χ² detector, CKF does not.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from comparisons.paper.common import (
    DEPLOYMENT,
    SUITE,
    axes,
    frame,
    save_figure,
    seeds_note,
    settings,
    standalone,
    write_table,
)
from comparisons.report import LABEL_STEP, integer_ticks
from comparisons.store import Cell


def cells(quick: bool) -> list[Cell]:
    """Normal and faulty runs per seed (40 steps so that k = 25 and 35 are included)."""
    s = settings(quick)
    return [Cell(SUITE, "comparisons.paper.runs:estimation",
                 {"label": "faults" if faults else "normal", "seed": seed,
                  "steps": max(s.steps, 40), "faults": faults, "overrides": DEPLOYMENT})
            for seed in s.seeds for faults in (False, True)]


def finish(rows: list[dict[str, Any]], quick: bool, out_dir: Path) -> str:
    """Draw Fig. 5 and write its per-step table."""
    table = frame(rows)
    fig, ax = axes(2)
    for panel, (label, title) in enumerate((("normal", "(a) normal conditions"),
                                            ("faults", "(b) faulty sensor readings"))):
        part = table[table["label"] == label].groupby("k", as_index=False)[
            ["rmse_fkf", "rmse_ckf"]].mean()
        ax[panel].plot(part["k"], part["rmse_ckf"], label="CKF", marker="x")
        ax[panel].plot(part["k"], part["rmse_fkf"], label="FKF (χ² isolation)", marker=".")
        ax[panel].set(title=title, xlabel=LABEL_STEP,
                      ylabel="RMSE of the estimate x̂(k|k) over POIs (°C)")
        integer_ticks(ax[panel].xaxis)
        ax[panel].legend(fontsize=8)
    png = save_figure(fig, out_dir, "fig5")
    # one seed per row; the RMSE columns are means over the run's steps
    summary = table.groupby(["label", "seed"], as_index=False)[["rmse_fkf", "rmse_ckf"]].mean()
    summary["ckf_over_fkf"] = summary["rmse_ckf"] / summary["rmse_fkf"]
    summary = summary.rename(columns={"rmse_fkf": "rmse_fkf (mean over steps)",
                                      "rmse_ckf": "rmse_ckf (mean over steps)"})
    per_step = table[["label", "seed", "k", "rmse_fkf", "rmse_ckf"]].sort_values(
        ["label", "seed", "k"])
    write_table(per_step, out_dir, "fig5_per_step")
    text = write_table(summary, out_dir, "fig5")
    return (f"### Fig. 5 — FKF against CKF\n\n![Fig. 5](paper/{png})\n\n"
            f"Figure: {seeds_note(table)}. Table: one (condition, seed) per row; `label` normal "
            f"or faulty readings, the RMSE columns (°C) the means over the run's steps of each "
            f"filter's root-mean-square estimation error over POIs, `ckf_over_fkf` their "
            f"ratio.\n\n{text}\n")


if __name__ == "__main__":
    standalone("Fig. 5", cells, finish)
