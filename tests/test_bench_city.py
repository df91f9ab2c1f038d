"""The city-scale benchmark's machinery on small sizes (its numbers are not asserted: speed is
measured in benchmarks, never in tests)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from comparisons.bench import city


def test_slope_recovers_a_power_law() -> None:
    points = [(n, 3e-6 * n**1.5) for n in (100, 300, 1000, 3000)]
    assert city.slope(points) == pytest.approx(1.5, abs=1e-9)
    # fewer than two sizes >= 300: all sizes are used
    assert city.slope([(30, 1.0), (100, 10.0)]) == pytest.approx(math.log(10) / math.log(100 / 30))
    assert city.slope([(30, 1.0)]) is None


def test_a_stage_over_its_cap_is_skipped_with_a_note(tmp_path: Path) -> None:
    out = city.run_stage("build", 30, tmp_path / "x.json", 1, time_cap=0.05, mem_cap_mb=1e6)
    assert out["skipped"].startswith("over the time cap")
    out = city.run_stage("build", 30, tmp_path / "x.json", 1, time_cap=1e3, mem_cap_mb=1.0)
    assert out["skipped"].startswith("over the memory cap")
    out = city.run_stage("lda", 30, tmp_path / "missing.json", 1, 1e3, 1e6)
    assert out["skipped"].startswith("failed:")


def test_quick_run_writes_tables_facts_and_figure(tmp_path: Path) -> None:
    md = tmp_path / "bench_city.md"
    city.main(["--quick", "--sizes", "30", "100", "--loop-max", "30", "--dask-max", "0",
               "--central-max", "30", "--out", str(md)])
    text = md.read_text()
    assert "## Fitted slopes" in text and "| 100 |" in text
    facts = json.loads(md.with_suffix(".json").read_text())["facts"]
    measured = json.loads(facts["measurements"])
    assert set(measured["lda"]) == {"30", "100"} and set(measured["clarabel"]) == {"30"}
    assert measured["lda"]["100"]["status"] == "optimal"
    assert measured["lda"]["100"]["rss_mb"] > 0 and measured["build"]["30"]["build_s"] > 0
    assert measured["loop"]["30"]["steps"] == 10 and "dask" not in facts["stops"]
    assert md.with_suffix(".png").stat().st_size > 10_000
    table = city.table({"lda": {30: {"skipped": "over the time cap (1 s)"}}}, "lda")
    assert "over the time cap" in table
