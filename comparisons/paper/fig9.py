"""Fig. 9: J_a under different node configurations (n_s = 100, 150 m ROI, uniform
deployment as the paper's "randomly deployed"): Case 1, n_p = 50 and n_a from 50 to 100;
Case 2, n_a = 50 and n_p from 50 to 100."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from comparisons.paper.common import (
    axes,
    frame,
    lda_controller,
    loop_cell,
    save_figure,
    seeds_note,
    settings,
    standalone,
    write_table,
)
from comparisons.report import LABEL_J_A, log_axis, value_ticks
from comparisons.store import Cell


def sizes(quick: bool) -> tuple[int, ...]:
    """The swept sizes."""
    return (50, 75, 100) if quick else (50, 60, 70, 80, 90, 100)


def cells(quick: bool) -> list[Cell]:
    """One run per configuration and seed."""
    s = settings(quick)
    controller = lda_controller()
    out = []
    for seed in s.seeds:
        for n in sizes(quick):
            out.append(loop_cell(f"case 1: n_a = {n}", seed, s.steps, controller,
                                 overrides={"n_p": 50, "n_a": n, "deployment": "uniform"}))
            out.append(loop_cell(f"case 2: n_p = {n}", seed, s.steps, controller,
                                 overrides={"n_p": n, "n_a": 50, "deployment": "uniform"}))
    return out


def finish(rows: list[dict[str, Any]], quick: bool, out_dir: Path) -> str:
    """Draw Fig. 9 and write J_a per configuration."""
    table = frame(rows)
    summary = table.groupby(["label", "n_a", "n_p", "seed"], as_index=False).agg(
        J_a=("J", "mean"))
    summary["case"] = summary["label"].str.slice(0, 6)
    summary = summary.sort_values(["case", "n_a", "n_p", "seed"])
    curves = summary.groupby(["label", "n_a", "n_p"], as_index=False)["J_a"].mean()
    fig, ax = axes(2)
    case1 = curves[curves["label"].str.startswith("case 1")].sort_values("n_a")
    case2 = curves[curves["label"].str.startswith("case 2")].sort_values("n_p")
    ax[0].plot(case1["n_a"], case1["J_a"], marker="o", label="J_a, n_p = 50")
    ax[0].set(title="(a) n_p = 50 POIs", xlabel="number of actuators n_a", ylabel=LABEL_J_A)
    ax[1].plot(case2["n_p"], case2["J_a"], marker="o", label="J_a, n_a = 50")
    ax[1].set(title="(b) n_a = 50 actuators", xlabel="number of POIs n_p", ylabel=LABEL_J_A)
    for panel, values in ((ax[0], case1["n_a"]), (ax[1], case2["n_p"])):
        log_axis(panel)  # J_a spans orders of magnitude where a POI cannot be reached
        value_ticks(panel, list(values))
        panel.legend(fontsize=8)
    png = save_figure(fig, out_dir, "fig9")
    text = write_table(summary[["case", "n_a", "n_p", "seed", "J_a"]], out_dir, "fig9")
    return (f"### Fig. 9 — node configurations\n\n![Fig. 9](paper/{png})\n\n"
            f"Figure: {seeds_note(table)}. Table: one (configuration, seed) per row; `case` "
            f"the configuration swept, `n_a` actuators, `n_p` POIs, `J_a` the mean of J(k) "
            f"over the run's steps (°C²).\n\n{text}\n")


if __name__ == "__main__":
    standalone("Fig. 9", cells, finish)
