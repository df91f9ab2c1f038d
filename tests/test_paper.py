"""The paper suite writes its figures and tables where the report links them."""

from __future__ import annotations

import re

from comparisons.executors import run_cells
from comparisons.paper import fig5
from comparisons.store import ResultStore


def test_fig5_files_exist_where_the_section_links_them(tmp_path):
    store = ResultStore(tmp_path)
    rows = run_cells(fig5.cells(quick=True), store, progress=False)
    section = fig5.finish(rows, True, tmp_path / "paper")
    links = re.findall(r"\]\(([^)]+\.png)\)", section)
    assert links and all((tmp_path / link).is_file() for link in links)
    for suffix in ("pdf", "csv", "md"):
        assert (tmp_path / "paper" / f"fig5.{suffix}").is_file()
    # Normal conditions: the same RMSE up to the χ² test's rare false alarms (FKF isolates,
    # CKF does not; without isolation they agree to 1e-15, see tests/test_estimation.py).
    normal = [row for row in rows if row["label"] == "normal"]
    fkf, ckf = sum(r["rmse_fkf"] for r in normal), sum(r["rmse_ckf"] for r in normal)
    assert abs(fkf - ckf) <= 0.02 * ckf
    # With faulty readings CKF without isolation is worse than FKF with it.
    faulty = [row for row in rows if row["label"] == "faults"]
    assert sum(r["rmse_ckf"] for r in faulty) > 1.1 * sum(r["rmse_fkf"] for r in faulty)
