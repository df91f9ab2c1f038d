"""Measurement generation z(k) = H x(k) + v(k), its noise variances, and the hold input.

The stacked measurement vector holds one scalar z_p^j per (sensor, POI) pair of equation (2),
in the order of :meth:`Scenario.measurement_pairs` (sensor-major). Estimators, the simulator
and the tests all use this order.
"""

from __future__ import annotations

import numpy as np

from wsancvx.scenario.deployment import Scenario
from wsancvx.typing import FloatArray


def sensor_variances(scenario: Scenario) -> FloatArray:
    """Measurement noise variance of each sensor: ``sensor_r_var``, or r_var for all."""
    cfg = scenario.config
    if cfg.sensor_r_var is None:
        return np.full(scenario.n_s, float(cfg.r_var))
    return np.asarray(cfg.sensor_r_var, dtype=float)


def reading_variances(scenario: Scenario) -> FloatArray:
    """The diagonal of R: the noise variance of each scalar reading (``measurement_pairs``
    order; a reading has its sensor's variance)."""
    sensors, _ = scenario.measurement_pairs()
    return np.asarray(sensor_variances(scenario)[sensors], dtype=float)


def measure(scenario: Scenario, x: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Noisy scalar readings of the true state ``x`` (R = diag(:func:`reading_variances`)).

    With Table I's R = r_var I the draws are those of every earlier version (same seed,
    same readings).
    """
    _, pois = scenario.measurement_pairs()
    cfg = scenario.config
    scale = (np.sqrt(cfg.r_var) if cfg.sensor_r_var is None
             else np.sqrt(reading_variances(scenario)))
    noise = rng.normal(0.0, scale, size=len(pois))
    # H x of measurement_matrix() without forming it (m × n_p dense): every row of H has
    # one non-zero, so the product is c_p^j x_p, bit for bit.
    return np.asarray(scenario.C.data * np.asarray(x, dtype=float)[pois] + noise, dtype=float)


def hold_input(scenario: Scenario, target: FloatArray | None = None) -> FloatArray:
    """A constant input whose noise-free steady state is as close to ``target`` as B allows.

    Least-squares solution of (I - A) x* = B u; used to keep the states away from 0 so that
    the z = 0 faults of Section VI-B are visible. It is not a controller. The minimum-norm
    solution is dense (n_p × n_a): a tool for networks small enough to simulate.
    """
    x_target = scenario.x_star if target is None else np.asarray(target, dtype=float)
    rhs = x_target - scenario.A @ x_target
    u, *_ = np.linalg.lstsq(scenario.B.toarray(), rhs, rcond=None)
    return np.asarray(u, dtype=float)
