"""Fig. 7: robustness. (a) n_f failing actuators (u_j = 0 from step 1); (b) an inaccurate
controller model at model-error index g_d (the plant keeps A, B)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from comparisons.paper.common import (
    axes,
    frame,
    lda_controller,
    loop_cell,
    mean_by,
    save_figure,
    seeds_note,
    settings,
    standalone,
    write_table,
)
from comparisons.report import LABEL_J, LABEL_STEP, integer_ticks, line_style, log_axis
from comparisons.store import Cell

FAILED = (0, 2, 4, 6, 8)
MODEL_ERRORS = (0.0, 1.0, 5.0, 10.0, 20.0)


def cells(quick: bool) -> list[Cell]:
    """One run per n_f and per g_d, per seed."""
    s = settings(quick)
    controller = lda_controller()
    out = [loop_cell(f"n_f = {n}", seed, s.steps, controller, n_failed=n)
           for seed in s.seeds for n in FAILED]
    out += [loop_cell(f"g_d = {g}", seed, s.steps, controller, g_d=g)
            for seed in s.seeds for g in MODEL_ERRORS]
    return out


def finish(rows: list[dict[str, Any]], quick: bool, out_dir: Path) -> str:
    """Draw Fig. 7 and write J_a per setting."""
    table = frame(rows)
    fig, ax = axes(2)
    for panel, prefix in enumerate(("n_f", "g_d")):
        part = table[table["label"].str.startswith(prefix)]
        for i, label in enumerate(part["label"].unique()):
            curve = mean_by(part[part["label"] == label], ["k"], "J")
            ax[panel].plot(curve["k"], curve["J"], label=label, **line_style(i))
        ax[panel].set(xlabel=LABEL_STEP, ylabel=LABEL_J,
                      title="(a) actuator failure: n_f failed actuators" if prefix == "n_f"
                      else "(b) inaccurate system model: model error g_d")
        integer_ticks(ax[panel].xaxis)
        log_axis(ax[panel])
        ax[panel].legend(fontsize=7)
    png = save_figure(fig, out_dir, "fig7")
    summary = table.groupby(["label", "seed"], as_index=False, sort=False).agg(
        J_a=("J", "mean"), J1_mean=("J1", "mean"))
    text = write_table(summary, out_dir, "fig7")
    return (f"### Fig. 7 — abnormal conditions\n\n![Fig. 7](paper/{png})\n\n"
            f"Figure: {seeds_note(table)}. Table: one (setting, seed) per row; `J_a` and "
            f"`J1_mean` are the means of J(k) and of the control error J1(k) over the run's "
            f"steps (°C²).\n\n{text}\n")


if __name__ == "__main__":
    standalone("Fig. 7", cells, finish)
