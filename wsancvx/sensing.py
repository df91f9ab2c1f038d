"""Measurement generation z(k) = H x(k) + v(k) and a small open-loop plant run.

The stacked measurement vector holds one scalar z_p^j per (sensor, POI) pair of equation (2),
in the order of :meth:`Scenario.measurement_pairs` (sensor-major). Estimators, the simulator
and the tests all use this order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wsancvx.errors import ConfigError
from wsancvx.faults import SensorFaults
from wsancvx.scenario import Scenario

FloatArray = NDArray[np.float64]


def measure(scenario: Scenario, x: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Noisy scalar readings of the true state ``x`` (R = r_var I over the scalars)."""
    H = scenario.measurement_matrix()
    noise = rng.normal(0.0, np.sqrt(scenario.config.r_var), size=H.shape[0])
    return H @ np.asarray(x, dtype=float) + noise


def hold_input(scenario: Scenario, target: FloatArray | None = None) -> FloatArray:
    """A constant input whose noise-free steady state is as close to ``target`` as B allows.

    Least-squares solution of (I - A) x* = B u; used to keep the states away from 0 so that
    the z = 0 faults of Section VI-B are visible. It is not a controller.
    """
    x_target = scenario.x_star if target is None else np.asarray(target, dtype=float)
    rhs = (np.eye(scenario.n_p) - scenario.A) @ x_target
    u, *_ = np.linalg.lstsq(scenario.B, rhs, rcond=None)
    return np.asarray(u, dtype=float)


@dataclass(frozen=True)
class PlantRun:
    """True states and measurements of an open-loop run.

    Attributes
    ----------
    x
        True states x(0..steps), shape (steps + 1, n_p).
    z
        Measurements z(1..steps) after faults, shape (steps, m); row k-1 is step k.
    z_clean
        The same measurements without faults.
    u
        Inputs u(0..steps-1), shape (steps, n_a); row k-1 drives x(k).
    """

    x: FloatArray
    z: FloatArray
    z_clean: FloatArray
    u: FloatArray


def simulate(
    scenario: Scenario,
    steps: int,
    seed: int,
    x0: FloatArray | None = None,
    P0: FloatArray | None = None,
    u: FloatArray | None = None,
    faults: SensorFaults | None = None,
) -> PlantRun:
    """Run x(k) = A x(k-1) + B u(k-1) + w(k-1), z(k) = H x(k) + v(k) for k = 1..steps.

    Parameters
    ----------
    scenario
        The deployment.
    steps
        Number of steps.
    seed
        Seed of the process and measurement noise (and of x(0) when ``P0`` is given).
    x0, P0
        x(0) is drawn from N(x0, P0) (x0 defaults to Table I's x(0); ``P0=None`` makes
        x(0) = x0).
    u
        Constant input (n_a,) or one row per step (steps, n_a); :func:`hold_input` by default.
    faults
        Sensor faults applied to ``z`` (``z_clean`` keeps the fault-free readings).
    """
    if steps < 1:
        raise ConfigError("steps", "must be a positive integer")
    rng = np.random.default_rng(seed)
    n_p, n_a = scenario.n_p, scenario.n_a
    mean = np.full(n_p, scenario.config.x0) if x0 is None else np.asarray(x0, dtype=float)
    x = mean.copy()
    if P0 is not None:
        x = x + np.linalg.cholesky(np.asarray(P0, dtype=float)) @ rng.standard_normal(n_p)
    inputs = hold_input(scenario) if u is None else np.asarray(u, dtype=float)
    inputs = np.broadcast_to(inputs, (steps, n_a)).astype(float)
    q_std = np.sqrt(scenario.config.q_var)
    xs, zs, clean = [x], [], []
    for k in range(1, steps + 1):
        x = scenario.A @ x + scenario.B @ inputs[k - 1] + rng.normal(0.0, q_std, size=n_p)
        z = measure(scenario, x, rng)
        xs.append(x)
        clean.append(z)
        zs.append(z if faults is None else faults.apply(scenario, z, k))
    m = scenario.measurement_matrix().shape[0]
    return PlantRun(
        x=np.asarray(xs),
        z=np.asarray(zs).reshape(steps, m),
        z_clean=np.asarray(clean).reshape(steps, m),
        u=inputs,
    )
