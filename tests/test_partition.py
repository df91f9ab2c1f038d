"""One solve split by independent subsystems, serially and on a Dask LocalCluster (issue 17,
item 5): valid sub-problems, the same answer as the unpartitioned method, Dask equal to
serial bit for bit, the whole problem certified, a quiet shutdown."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from wsancvx.cli import main
from wsancvx.cli.simulate import partitioned_controller
from wsancvx.problem import PrimalProblem, Status
from wsancvx.problem.construction import first_step_problem
from wsancvx.scenario import build_scenario, preset
from wsancvx.simulation import SimulationConfig, simulate
from wsancvx.solvers import make_method
from wsancvx.solvers import partition as part
from wsancvx.solvers.partition import (
    DaskExecutor,
    PartitionedMethod,
    SerialExecutor,
    partition,
    subsystem_labels,
)

pytest.importorskip("distributed")


@cache
def problem(n: int = 300) -> PrimalProblem:
    return first_step_problem(build_scenario(preset(f"scaled-{n}"), 0))


@pytest.fixture(scope="module")
def cluster() -> DaskExecutor:
    with DaskExecutor(workers=2, processes=False) as executor:
        yield executor  # type: ignore[misc]


def test_chunks_are_independent_valid_sub_problems() -> None:
    pb = problem()
    chunks = partition(pb, 4)
    assert 2 <= len(chunks) <= 4
    for name, size in (("pois", pb.n_p), ("actuators", pb.n_a), ("rows", pb.m_delay)):
        joined = np.sort(np.concatenate([getattr(c, name) for c in chunks]))
        assert np.array_equal(joined, np.arange(size)), name
    poi_label, act_label = subsystem_labels(pb)
    for a in chunks:
        for b in chunks:
            if a.index != b.index:  # no subsystem is cut
                assert not set(poi_label[a.pois]) & set(poi_label[b.pois])
                assert not set(act_label[a.actuators]) & set(act_label[b.actuators])
    rng = np.random.default_rng(0)
    lo, hi = pb.box
    for _ in range(3):  # J and every row are sums over the chunks
        u = rng.uniform(lo, hi)
        assert pb.objective(u) == pytest.approx(
            sum(c.problem.objective(u[c.actuators]) for c in chunks), rel=1e-12)
        delay = pb.delay_values(u)
        for c in chunks:
            assert np.allclose(c.problem.delay_values(u[c.actuators]), delay[c.rows],
                               rtol=1e-13, atol=0)
            assert np.array_equal(c.problem.delay.poi, np.searchsorted(c.pois,  # type: ignore[union-attr]
                                                                       pb.delay.poi[c.rows]))  # type: ignore[union-attr]


def test_serial_partition_agrees_with_the_unpartitioned_method() -> None:
    pb = problem()
    whole = make_method("lda").solve(pb)
    split = PartitionedMethod("lda", chunks=3).solve(pb)
    assert whole.status is split.status is Status.OPTIMAL
    assert split.certificate is not None and split.certificate.is_optimal()
    assert np.allclose(split.u, whole.u, rtol=1e-7, atol=1e-9)  # type: ignore[arg-type]
    assert split.objective == pytest.approx(whole.objective, rel=1e-9)
    timing = split.extras["partition"]
    assert timing["chunks"] == len(timing["chunk_solve_s"]) >= 2
    assert timing["overhead_s"] >= 0


def test_dask_equals_serial_bit_for_bit_over_warm_steps(cluster: DaskExecutor) -> None:
    pb = problem()
    serial = PartitionedMethod("lda", SerialExecutor(), chunks=4)
    dask = PartitionedMethod("lda", cluster, chunks=4)
    prev_s = prev_d = None
    for _ in range(3):
        rs, rd = serial.solve(pb, warm_start=prev_s), dask.solve(pb, warm_start=prev_d)
        assert rs.status is rd.status is Status.OPTIMAL
        assert np.array_equal(rs.u, rd.u)  # type: ignore[arg-type]
        assert np.array_equal(rs.lam_delay, rd.lam_delay)  # type: ignore[arg-type]
        assert rs.extras["lda_state"] == rd.extras["lda_state"]
        assert rd.extras["partition"]["executor"] == "dask"
        assert rd.extras["partition"]["scatter_s"] > 0
        prev_s, prev_d = rs, rd


def test_closed_loop_on_dask_equals_the_serial_loop(cluster: DaskExecutor) -> None:
    sc = build_scenario(preset("scaled-100"), 1)
    config = SimulationConfig(steps=4)
    serial = simulate(sc, config)
    dask = simulate(sc, config, controller=partitioned_controller("lda", cluster, 3))
    for a, b in zip(serial.records, dask.records, strict=True):
        assert a["status"] == b["status"] == "optimal"
        assert np.allclose(a["u"], b["u"], rtol=1e-7, atol=1e-9)
        assert a["J"] == pytest.approx(b["J"], rel=1e-9)


def test_the_whole_certificate_decides_not_the_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    pb = problem()
    honest = part._assemble

    def tampered(*args: object) -> object:
        raw = honest(*args)  # type: ignore[arg-type]
        raw.u = raw.u * 0.9 + 0.1 * pb.box[1]  # chunks claim optimal; the point is not
        return raw

    monkeypatch.setattr(part, "_assemble", tampered)
    result = PartitionedMethod("lda", chunks=3).solve(pb)
    assert result.claimed_status is Status.OPTIMAL
    assert result.status is Status.OPTIMAL_INACCURATE
    assert result.certificate is not None and not result.certificate.is_optimal()


def test_iteration_limits_of_a_chunk_are_reported() -> None:
    result = PartitionedMethod("lda", chunks=3, max_outer=1).solve(problem())
    assert result.claimed_status is Status.ITERATION_LIMIT
    assert result.status in (Status.ITERATION_LIMIT, Status.OPTIMAL)


def test_local_cluster_closes_quietly(capfd: pytest.CaptureFixture[str]) -> None:
    with DaskExecutor(workers=2, processes=False) as executor:
        result = PartitionedMethod("lda", executor, chunks=2).solve(problem(100))
    assert result.status is Status.OPTIMAL
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Error" not in err


def test_cli_solve_with_chunks_and_option_errors(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "pp.json"
    path.write_text(json.dumps(problem(100).to_dict()))
    assert main(["solve", str(path), "--method", "lda", "--json"]) == 0
    whole = json.loads(capsys.readouterr().out)
    assert main(["solve", str(path), "--method", "lda", "--chunks", "3", "--json"]) == 0
    split = json.loads(capsys.readouterr().out)
    assert whole["status"] == split["status"] == "optimal"
    assert np.allclose(whole["u"], split["u"], rtol=1e-7, atol=1e-9)
    assert split["partition"]["chunks"] >= 2
    assert main(["solve", str(path), "--method", "lda", "--scheduler", "tcp://x:1"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    with pytest.raises(Exception, match="chunks"):
        PartitionedMethod("lda", chunks=0)


def test_split_is_reused_while_the_structure_holds() -> None:
    pb = problem(100)
    method = PartitionedMethod("lda", chunks=3)
    first = method.solve(pb)
    split = method._split
    again = method.solve(pb.replace(x_hat=pb.x_hat + 0.1), warm_start=first)
    assert method._split is split  # same A, B objects and delay supports
    fresh = PartitionedMethod("lda", chunks=3).solve(pb.replace(x_hat=pb.x_hat + 0.1),
                                                     warm_start=first)
    assert np.array_equal(again.u, fresh.u)  # type: ignore[arg-type]
    method.solve(pb.replace(delay=None))
    assert method._split is not split  # the delay supports changed: split again
