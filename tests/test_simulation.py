"""Closed-loop invariants, reproducibility, events, faults, and controller plug-ins."""

from __future__ import annotations

import numpy as np
import pytest

from wsancvx.scenario import build_scenario, preset
from wsancvx.scenario.faults import ActuatorFaults, ModelMismatch
from wsancvx.simulation import (
    ControlOutput,
    SimulationConfig,
    available_controllers,
    event_pattern,
    make_controller,
    register_controller,
    simulate,
)
from wsancvx.simulation.plant import ENERGY_FLOOR
from wsancvx.solvers import available_methods

SCENARIO = build_scenario(preset("paper", deployment="covered"), 0)


@pytest.fixture(scope="module")
def clarabel_run():
    return simulate(SCENARIO, SimulationConfig(steps=25, controller="clarabel"))


@pytest.mark.parametrize("controller", ["clarabel", "gd", "pidnn"])
def test_outputs_within_bounds_and_energy_accounting(controller):
    result = simulate(SCENARIO, SimulationConfig(steps=20, controller=controller))
    u = result.history("u")
    energy = result.history("E_res")
    cfg = SCENARIO.config
    assert np.all(u >= cfg.u_min) and np.all(u <= cfg.u_max)
    assert np.all(energy >= 0)
    spent = cfg.dt * cfg.k_p * u**2
    # Battery: E_res(k+1) = E_res(k) - E_j(k), exactly, until it is empty (below the floor).
    left = energy[:-1] - spent[:-1]
    np.testing.assert_array_equal(energy[1:], np.where(left < ENERGY_FLOOR, 0.0, left))
    assert np.all(spent <= energy + 1e-9)  # never spends more than it holds
    for row in result.records:
        assert row["energy_step"] == pytest.approx(float(spent[row["k"] - 1].sum()))


def test_same_seed_same_trajectory(clarabel_run):
    again = simulate(SCENARIO, SimulationConfig(steps=25, controller="clarabel"))
    np.testing.assert_array_equal(clarabel_run.history("x"), again.history("x"))
    other = simulate(SCENARIO, SimulationConfig(steps=25, controller="clarabel", seed=99))
    assert not np.array_equal(clarabel_run.history("x"), other.history("x"))


def test_records_complete_and_parquet_round_trip(clarabel_run, tmp_path):
    pd = pytest.importorskip("pandas")
    path = tmp_path / "run.parquet"
    clarabel_run.to_parquet(str(path))
    frame = pd.read_parquet(path)
    assert len(frame) == 25
    for column in ("x", "x_hat", "u", "J", "J1", "J2", "E_res", "n_active_events", "status",
                   "iterations_outer", "iterations_inner", "messages", "setup_time_s",
                   "solve_time_s", "relaxed_rows", "estimation_rmse"):
        assert column in frame.columns
    assert not frame.drop(columns=["relaxed_pois"]).isna().any().any()
    np.testing.assert_allclose(np.stack(frame["u"].to_numpy()), clarabel_run.history("u"))


def test_per_step_mode_keeps_the_cap():
    scenario = build_scenario(preset("paper", deployment="covered", energy_mode="per-step"), 0)
    result = simulate(scenario, SimulationConfig(steps=8, controller="clarabel"))
    assert np.all(result.history("E_res") == scenario.config.E0)


def test_sequential_events_start_in_band_and_fire_on_schedule():
    schedule = event_pattern("sequential", 30)
    assert [int(s) for s in (1, 3, 5) if len(schedule.pois_at(s))] == [1, 3, 5]
    x0 = schedule.initial_state(np.full(30, 25.0))
    assert np.all(x0[:10] == 0) and np.all(x0[10:] == 25)
    random = event_pattern("random", 100, p_e=0.3, seed=4)
    assert len(random.pois_at(1)) == 30


def test_failed_actuators_output_zero_from_their_step():
    faults = ActuatorFaults(n_failed=4, start=3, seed=1)
    result = simulate(SCENARIO, SimulationConfig(steps=6, controller="clarabel",
                                                 actuator_faults=faults))
    u = result.history("u")
    failed = faults.failed(SCENARIO)
    assert len(failed) == 4
    assert np.all(u[2:, failed] == 0)
    assert np.any(u[:2, failed] > 0)


def test_model_mismatch_has_the_requested_index():
    mismatch = ModelMismatch(g_d=3.0, seed=2)
    assert mismatch.index(SCENARIO) == pytest.approx(3.0)
    A_t, B_t = mismatch.perturb(SCENARIO)
    assert np.all((A_t.toarray() != 0) == (SCENARIO.A.toarray() != 0)) and np.all(
        (B_t.toarray() != 0) == (SCENARIO.B.toarray() != 0))


def test_infeasible_steps_are_relaxed_and_counted():
    tight = build_scenario(preset("paper", deployment="covered", threshold_rule="responsible"),
                           0)
    result = simulate(tight, SimulationConfig(steps=15, controller="clarabel"))
    assert sum(row["relaxed_rows"] for row in result.records) > 0
    assert all(row["status"] in ("optimal", "optimal_inaccurate") for row in result.records)


def test_plug_in_controller_by_name():
    class Constant:
        name = "constant"

        def reset(self, scenario):
            self.calls = 0

        def control(self, context):
            self.calls += 1
            return ControlOutput(u=np.full(context.problem.n_a, 3.0), status="optimal")

    register_controller("constant", Constant)
    assert "constant" in available_controllers()
    result = simulate(SCENARIO, SimulationConfig(steps=3, controller="constant"))
    np.testing.assert_allclose(result.history("u"), 3.0)


def test_unknown_controller_lists_available():
    from wsancvx.errors import MethodNotFound

    with pytest.raises(MethodNotFound, match="gd"):
        make_controller("mpc")


def test_actuation_delays_follow_definition_3_2(clarabel_run):
    x_hat = clarabel_run.history("x_hat")
    for event in clarabel_run.actuation_delays():
        poi, onset = event["poi"], event["onset"]
        out = np.abs(x_hat[onset - 1:, poi] - 25.0) > 0.5
        assert out[0]
        if event["delay"] is not None:
            assert np.all(out[: event["delay"]]) and not out[event["delay"]]


@pytest.mark.skipif("lda" not in available_methods(), reason="lda not installed")
def test_lda_run_matches_clarabel_run_step_by_step(clarabel_run):
    lda = simulate(SCENARIO, SimulationConfig(steps=25, controller="lda"))
    u_c, u_l = clarabel_run.history("u"), lda.history("u")
    scale = np.maximum(np.abs(u_c), 1.0)
    assert np.max(np.abs(u_l - u_c) / scale) <= 1e-5


def test_entry_point_controllers_are_found(monkeypatch):
    from importlib.metadata import EntryPoint

    import wsancvx.plugins as plugins
    import wsancvx.simulation.controllers as controllers

    fake = EntryPoint(name="third-party-gd", value="baselines.gd:GradientDescentController",
                      group=controllers.ENTRY_POINT_GROUP)
    plugins.plugins.cache_clear()
    monkeypatch.setattr(plugins, "entry_points", lambda group: [fake])
    assert "third-party-gd" in available_controllers()
    controller = make_controller("third-party-gd", iterations=2)
    assert controller.iterations == 2
    plugins.plugins.cache_clear()  # the real entry points again for the other tests
