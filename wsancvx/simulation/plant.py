"""The plant: one step of x(k+1) = A x(k) + B u(k) + w(k) and the battery bookkeeping,
shared by the closed loop, the noise-free sequence of the suites and open-loop runs.

A and B may be dense arrays or scipy.sparse matrices: a step is two matrix–vector products
(``@``), so its cost and memory follow the non-zeros, and nothing here forms an n × n array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wsancvx.errors import ConfigError
from wsancvx.estimation.blocks import nonzero_pattern
from wsancvx.scenario.deployment import Scenario
from wsancvx.scenario.faults import SensorFaults
from wsancvx.scenario.sensing import hold_input, measure
from wsancvx.typing import BoolArray, FloatArray


def plant_step(scenario: Scenario, x: FloatArray, u: FloatArray,
               noise: FloatArray | None = None) -> FloatArray:
    """x(k+1) = A x(k) + B u(k) (+ the process noise w(k) when given)."""
    x_next = np.asarray(scenario.A @ x + scenario.B @ u, dtype=float).ravel()
    return x_next if noise is None else x_next + noise


def controllable_states(scenario: Scenario) -> BoolArray:
    """States that some actuator reaches (a non-zero in their row of B)."""
    out = np.zeros(scenario.n_p, dtype=bool)
    out[nonzero_pattern(scenario.B)[0]] = True
    return out


#: Residual energy below which a battery counts as empty (J). Spending at the energy radius
#: otherwise leaves 1e-11, 1e-15, 1e-20 J step after step, boxes of width 1e-6 and below,
#: and per-step problems that interior-point methods cannot scale.
ENERGY_FLOOR = 1e-6


def deplete(energy: FloatArray, spent: FloatArray, floor: float = ENERGY_FLOOR) -> FloatArray:
    """Battery bookkeeping: E_res(k+1) = E_res(k) - E_j(k), and 0 below ``floor``."""
    left = energy - spent
    return np.where(left < floor, 0.0, left)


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


def open_loop(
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
        x = plant_step(scenario, x, inputs[k - 1], rng.normal(0.0, q_std, size=n_p))
        z = measure(scenario, x, rng)
        xs.append(x)
        clean.append(z)
        zs.append(z if faults is None else faults.apply(scenario, z, k))
    m = len(scenario.measurement_pairs()[1])
    return PlantRun(
        x=np.asarray(xs),
        z=np.asarray(zs).reshape(steps, m),
        z_clean=np.asarray(clean).reshape(steps, m),
        u=inputs,
    )
