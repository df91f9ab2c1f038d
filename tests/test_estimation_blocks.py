"""Block-stored federated filter (issue 17, item 3) against the global-covariance oracle."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from fkf_global_oracle import GlobalFederatedKF, dense_measurement_matrix
from scipy import sparse

from wsancvx.errors import ConfigError, EstimationError
from wsancvx.estimation import FederatedKF
from wsancvx.estimation.blocks import BlockCovariance, estimation_blocks, nonzero_pattern
from wsancvx.estimation.federated import EstimateRecord
from wsancvx.scenario import Scenario, build_scenario, preset
from wsancvx.scenario.faults import SensorFaults
from wsancvx.scenario.topology import build_topology
from wsancvx.simulation.plant import open_loop

TOL = 1e-12


@cache
def paper(seed: int, deployment: str = "covered") -> Scenario:
    return build_scenario(preset("paper", deployment=deployment), seed)


def close(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to TOL relative to the larger entry."""
    scale = max(float(np.max(np.abs(b), initial=0.0)), 1.0)
    return bool(np.max(np.abs(np.asarray(a) - np.asarray(b)), initial=0.0) <= TOL * scale)


def assert_same(block: EstimateRecord, glob: EstimateRecord) -> None:
    assert isinstance(block.P, BlockCovariance)
    assert close(block.x_hat, glob.x_hat) and close(block.x_pred, glob.x_pred)
    assert close(block.P.toarray(), glob.P)
    for name in ("isolated", "missing", "unseen_states", "local_filters", "diverging_states",
                 "inconsistent_states"):
        assert np.array_equal(getattr(block, name), getattr(glob, name)), name
    assert block.n_used == glob.n_used and block.repairs == glob.repairs


def run_both(sc: Scenario, z: np.ndarray, u: np.ndarray, **options: object) -> int:
    """Step both filters through z, u; returns the isolations seen (to prove coverage)."""
    block, glob = FederatedKF(sc, **options), GlobalFederatedKF(sc, **options)  # type: ignore[arg-type]
    assert close(block.P.toarray(), glob.P)
    isolated = 0
    for k in range(len(z)):
        rb, rg = block.step(z[k], u[k]), glob.step(z[k], u[k])
        assert_same(rb, rg)
        isolated += len(rb.isolated)
    return isolated


def test_blocks_partition_the_states_and_are_unions_of_subsystems() -> None:
    for seed in range(5):
        sc = paper(seed)
        blocks = estimation_blocks(sc)
        assert np.array_equal(np.sort(np.concatenate(blocks)), np.arange(sc.n_p))
        assert [int(b[0]) for b in blocks] == sorted(int(b[0]) for b in blocks)
        block_of = np.empty(sc.n_p, dtype=int)
        for i, b in enumerate(blocks):
            block_of[b] = i
        for sub in sc.subsystems:
            assert len(set(block_of[sub.states])) == 1
        # No link of A, C or B joins two blocks.
        r, c = nonzero_pattern(sc.A)
        assert np.all(block_of[r] == block_of[c])
        pois, actuators = nonzero_pattern(sc.B)
        for j in np.unique(actuators):
            assert len(set(block_of[pois[actuators == j]])) == 1
        s, p = sc.measurement_pairs()
        for sensor in np.unique(s):
            assert len(set(block_of[p[s == sensor]])) == 1


def test_a_shared_sensor_merges_subsystems_into_one_block() -> None:
    sc = paper(0)  # 21 subsystems, 20 blocks: one sensor reads two subsystems
    assert len(estimation_blocks(sc)) == len(sc.subsystems) - 1
    fkf = FederatedKF(sc)
    merged = [b for b in fkf.blocks
              if len({int(s) for s in sc.subsystem_of_state()[b]}) > 1]
    assert len(merged) == 1


def test_sparse_and_dense_matrices_give_the_same_blocks() -> None:
    sc = paper(2)
    dense = estimation_blocks(sc)
    from dataclasses import replace

    sp = replace(sc, A=sparse.csr_array(sc.A), B=sparse.csr_array(sc.B),
                 C=sparse.csr_array(sc.C))
    assert all(np.array_equal(a, b) for a, b in zip(dense, estimation_blocks(sp), strict=True))


@pytest.mark.parametrize("seed", [0, 1, 2, 4])
def test_block_filter_equals_global_filter_without_isolation(seed: int) -> None:
    sc = paper(seed)
    run = open_loop(sc, 30, seed=10 + seed, x0=sc.x_star, P0=np.eye(sc.n_p))
    run_both(sc, run.z, run.u, x0=sc.x_star, P0=1.0, isolate=False)


@pytest.mark.parametrize(("mode", "prior"), [("scalar", "fused"), ("vector", "local")])
def test_block_filter_equals_global_filter_with_faults_and_readmission(mode: str,
                                                                       prior: str) -> None:
    sc = paper(0)
    run = open_loop(sc, 50, seed=3, x0=sc.x_star, P0=np.eye(sc.n_p), faults=SensorFaults())
    isolated = run_both(sc, run.z, run.u, x0=sc.x_star, P0=1.0, chi2_mode=mode,
                        chi2_prior=prior)
    assert isolated >= 10  # the χ² detector and the re-admission gate were exercised


def test_readmission_escape_and_stuck_unstable_mode() -> None:
    sc = paper(3)  # an observable λ = 1.73 mode
    run = open_loop(sc, 40, seed=5, x0=sc.x_star,
                    faults=SensorFaults(steps=tuple(range(2, 8))))
    assert run_both(sc, run.z, run.u, x0=sc.x_star) > 0


def test_block_filter_equals_global_filter_on_undetectable_modes_and_repairs() -> None:
    sc = paper(19, "uniform")  # an unobserved |λ| = 1.6 mode held at the ceiling
    run = open_loop(sc, 40, seed=1, x0=sc.x_star)
    run_both(sc, run.z, run.u, x0=sc.x_star, P0=1.0, isolate=False)
    # Nothing read for long on an observable unstable mode: the counted clamp repairs.
    sc3 = paper(3)
    run3 = open_loop(sc3, 25, seed=0, x0=sc3.x_star)
    block = FederatedKF(sc3, x0=sc3.x_star, variance_ceiling=1e3)
    glob = GlobalFederatedKF(sc3, x0=sc3.x_star, variance_ceiling=1e3)
    repairs = 0
    for k in range(25):
        rb = block.step(np.full_like(run3.z[k], np.nan), run3.u[k])
        assert_same(rb, glob.step(np.full_like(run3.z[k], np.nan), run3.u[k]))
        repairs += rb.repairs
    assert repairs > 0


def test_missing_readings_dead_actuators_and_a_full_P0() -> None:
    sc = paper(1)
    run = open_loop(sc, 5, seed=0)
    z = run.z.copy()
    z[:, [0, 5]] = np.nan
    dead = build_topology(sc, failed_actuators=range(0, sc.n_a, 3))
    sub_of = sc.subsystem_of_state()
    rng = np.random.default_rng(0)
    M = rng.standard_normal((sc.n_p, sc.n_p)) * (sub_of[:, None] == sub_of[None, :])
    P0 = M @ M.T + np.eye(sc.n_p)
    run_both(sc, z, run.u, topology=dead, P0=P0)
    with pytest.raises(ConfigError, match="P0"):
        FederatedKF(sc, P0=np.ones((sc.n_p, sc.n_p)) + np.eye(sc.n_p))
    with pytest.raises(EstimationError, match="P0"):
        FederatedKF(sc, P0=-1.0)


def test_block_covariance_views_match_the_dense_matrix() -> None:
    sc = paper(0)
    run = open_loop(sc, 3, seed=0)
    fkf = FederatedKF(sc)
    for k in range(3):
        rec = fkf.step(run.z[k], run.u[k])
    P, full = rec.P, np.asarray(rec.P)
    assert isinstance(P, BlockCovariance) and full.shape == P.shape == (sc.n_p, sc.n_p)
    assert np.array_equal(P.diagonal(), np.diagonal(full))
    assert P.trace() == pytest.approx(np.trace(full), rel=1e-14)
    idx = np.array([7, 0, 3, 12])
    assert np.array_equal(P.submatrix(idx), full[np.ix_(idx, idx)])
    states, block = P.block(3)
    assert 3 in states and np.array_equal(block, full[np.ix_(states, states)])
    assert np.array_equal(np.asarray(P.T), full.T)
    assert P.nbytes() < full.nbytes


def test_scaled_network_stores_only_blocks() -> None:
    sc = build_scenario(preset("scaled-600"), 0)
    run = open_loop(sc, 2, seed=0)
    fkf = FederatedKF(sc)
    for k in range(2):
        rec = fkf.step(run.z[k], run.u[k])
    assert isinstance(rec.P, BlockCovariance)
    assert rec.P.nbytes() < 8 * sc.n_p**2 / 50  # Σ n_b² is a small part of n_p²
    assert dense_measurement_matrix(sc).shape[0] == len(run.z[0])


def test_cholesky_inverse_is_scipys_cho_solve_bit_for_bit() -> None:
    from scipy.linalg import cho_factor, cho_solve

    from wsancvx.estimation.numerics import cholesky_inverse, symmetrize

    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 7, 20):
        M = rng.standard_normal((n, n))
        S = symmetrize(M @ M.T + 1e-3 * np.eye(n))
        expected = symmetrize(cho_solve(cho_factor(S, lower=True), np.eye(n)))
        assert np.array_equal(cholesky_inverse(S), expected)
    with pytest.raises(np.linalg.LinAlgError):
        cholesky_inverse(-np.eye(2))
