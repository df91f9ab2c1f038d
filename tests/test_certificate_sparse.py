"""The certificate's NNLS fit by independent blocks equals the one dense fit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from wsancvx.problem import certificate
from wsancvx.problem.construction import first_step_problem
from wsancvx.scenario import build_scenario, preset
from wsancvx.solvers import make_method


@pytest.mark.parametrize("name, seed", [("paper", 0), ("scaled-300", 1)])
def test_blockwise_nnls_equals_the_dense_fit(monkeypatch, name, seed):
    problem = first_step_problem(build_scenario(preset(name), seed))
    u = make_method("clarabel").solve(problem).u
    dense = certificate.estimate_multipliers(problem, u)
    monkeypatch.setattr(certificate, "NNLS_DENSE_ENTRIES", 0)  # force the block path
    blocks = certificate.estimate_multipliers(problem, u)
    assert np.count_nonzero(dense[0]) + np.count_nonzero(dense[1]) > 0  # rows are active
    for a, b in zip(dense, blocks, strict=True):
        assert np.all(b >= 0)
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(a).max()))


def test_blockwise_nnls_on_a_known_system(monkeypatch):
    # two independent blocks and an untouched column: c = (1, 2 | 0 | 0)
    M = sparse.csc_array(np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                                   [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]]))
    rhs = np.array([1.0, 2.0, -3.0, 5.0])
    monkeypatch.setattr(certificate, "NNLS_DENSE_ENTRIES", 0)
    np.testing.assert_array_equal(certificate._nnls(M, rhs), [1.0, 2.0, 0.0, 0.0])
