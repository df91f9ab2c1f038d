"""Table I's configuration and the named presets.

Every number of Table I is a field of :class:`ScenarioConfig`; the named choices where the
paper is ambiguous (deployment, energy mode, delay rows, threshold rule) are fields too,
validated on construction.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Literal

import numpy as np

from wsancvx.errors import ConfigError

Deployment = Literal["uniform", "covered"]
EnergyMode = Literal["battery", "per-step"]
DelayRows = Literal["active", "onset", "none"]
ThresholdRule = Literal["table1", "responsible", "application"]


@dataclass(frozen=True)
class ScenarioConfig:
    """Every number of Table I, plus the named choices where the paper is ambiguous.

    Attributes
    ----------
    n_a, n_s, n_p
        Numbers of actuators, sensors and POIs.
    roi
        Side of the square region of interest (m).
    r_x, r_a, r_s
        Impact range of a state, action range of an actuator, sensing range of a sensor (m).
    alpha
        Energy weight α of the objective.
    T_d
        Communication and computing time (s).
    dt
        Sampling period Δ (s).
    x_star
        User's requirement x* (°C), the same for every POI.
    band
        Tolerance ε_i of Definition 3.1 (°C).
    x0
        Initial state (°C).
    q_var, r_var
        Process and measurement noise variances (Q = q_var I, R = r_var I).
    sensor_r_var
        Per-sensor measurement noise variances, one per sensor (every scalar reading of
        sensor j has variance ``sensor_r_var[j]``, R stays diagonal); ``None`` (default)
        is Table I's R = r_var I. Used by the sensing model and by both filters.
    k_p
        Power coefficient: p_j = k_p u_j².
    u_min, u_max
        Output bounds.
    E0
        Initial residual energy E_j^r(0) (J).
    k_t
        Delay coefficient of Table I's delay model.
    eta_min, eta_max
        Range of the per-actuator delay weights η_j (drawn uniformly).
    lda_eps
        The stopping tolerance ε = 0.01 of Table I for the printed LDA.
    deployment
        ``"uniform"`` or ``"covered"`` (see the module docstring).
    energy_mode
        ``"battery"``: E_j^r(k+1) = E_j^r(k) - E_j(k); ``"per-step"``: E_j^r(k) = E0 every
        step (a per-step cap). Table I's numbers make a 1000 J battery last about one step
        of output 40, so both readings are offered.
    delay_rows
        Which POIs get a delay row: ``"active"`` (every POI whose event is still being
        handled: estimate out of the band after an event, with e_i > 0 since heaters can only
        heat), ``"onset"`` (only at the step where the event occurs), ``"none"``.
    threshold_rule
        T_th per step. ``"table1"``: the mean over all POIs of the maximum over all
        actuators of t_{i,m}^j (Table I as printed, with e_i(k) of the current step,
        negative errors counted as 0); ``"responsible"``: the same mean taken over the POIs
        with a delay row and the maximum over their responsible actuators;
        ``"application"``: T_th = ``T_th_app`` for every row, a threshold the application
        gives ("T_th is determined by the applications", Section III). Under the first two
        T_th contains T_d, so T_d cancels from the delay rows; under ``"application"`` the
        communication and computing time T_d (e.g. a measured network time) matters.
    T_th_app
        The application's threshold T_th (s) of the ``"application"`` rule (unused by the
        others).
    """

    n_a: int = 30
    n_s: int = 100
    n_p: int = 30
    roi: float = 150.0
    r_x: float = 2.0
    r_a: float = 20.0
    r_s: float = 5.0
    alpha: float = 200.0
    T_d: float = 2.0
    dt: float = 0.5
    x_star: float = 25.0
    band: float = 0.5
    x0: float = 0.0
    q_var: float = 0.1
    r_var: float = 0.5
    k_p: float = 1.0
    u_min: float = 0.0
    u_max: float = 50.0
    E0: float = 1000.0
    k_t: float = 2.0
    eta_min: float = 0.0
    eta_max: float = 0.2
    lda_eps: float = 0.01
    deployment: Deployment = "uniform"
    energy_mode: EnergyMode = "battery"
    delay_rows: DelayRows = "active"
    threshold_rule: ThresholdRule = "table1"
    T_th_app: float = 2.5
    sensor_r_var: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("n_a", "n_s", "n_p"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(name, "must be a positive integer")
        for name in ("roi", "r_x", "r_a", "r_s", "alpha", "T_d", "dt", "k_p", "k_t",
                     "T_th_app"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(name, f"must be a finite positive number, got {value}")
        for name in ("band", "q_var", "r_var", "E0", "eta_min", "eta_max"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value < 0:
                raise ConfigError(name, f"must be finite and non-negative, got {value}")
        if self.u_min > self.u_max:
            raise ConfigError("u_min", f"u_min = {self.u_min} exceeds u_max = {self.u_max}")
        if self.eta_min > self.eta_max:
            raise ConfigError("eta_min", "eta_min exceeds eta_max")
        _check_choice("deployment", self.deployment, ("uniform", "covered"))
        _check_choice("energy_mode", self.energy_mode, ("battery", "per-step"))
        _check_choice("delay_rows", self.delay_rows, ("active", "onset", "none"))
        _check_choice("threshold_rule", self.threshold_rule, ("table1", "responsible",
                                                                "application"))
        self._check_sensor_r_var()

    def _check_sensor_r_var(self) -> None:
        if self.sensor_r_var is None:
            return
        try:
            values = np.asarray(self.sensor_r_var, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError("sensor_r_var", f"must be numbers ({exc})") from exc
        if values.shape != (int(self.n_s),):
            raise ConfigError("sensor_r_var", f"needs one variance per sensor ({self.n_s}), "
                              f"got shape {values.shape}")
        if not np.all(np.isfinite(values)) or np.any(values <= 0):
            raise ConfigError("sensor_r_var", "every variance must be finite and positive")
        object.__setattr__(self, "sensor_r_var", tuple(float(v) for v in values))

    def replace(self, **changes: object) -> ScenarioConfig:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def _check_choice(option: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(option, f"{value!r} is not one of {', '.join(allowed)}")


PRESET_NAMES = ("paper", "random-events", "scaled-N")


#: The largest N of ``scaled-N`` (N = 3000 takes about a minute to build; far larger N is a
#: typo that would exhaust memory rather than a scenario).
MAX_SCALED_N = 100_000


def preset(name: str, **overrides: object) -> ScenarioConfig:
    """Return a named configuration.

    Parameters
    ----------
    name
        ``"paper"`` (Table I), ``"random-events"`` (n_a = n_s = n_p = 100 in the same ROI,
        Fig. 4(d)), or ``"scaled-N"`` (n_a = n_p = N, with n_s and the ROI's area scaled
        from Table I so that node density stays constant).
    **overrides
        Fields of :class:`ScenarioConfig` to change.
    """
    base: dict[str, object]
    if name == "paper":
        base = {}
    elif name == "random-events":
        base = {"n_a": 100, "n_s": 100, "n_p": 100}
    elif (match := re.fullmatch(r"scaled-([0-9]{1,9})", name)) is not None:
        n = int(match.group(1))
        if not 1 <= n <= MAX_SCALED_N:
            raise ConfigError("preset", f"scaled-N needs 1 <= N <= {MAX_SCALED_N}, got {n}")
        ratio = n / 30.0
        base = {"n_a": n, "n_p": n, "n_s": max(1, round(100 * ratio)),
                "roi": 150.0 * float(np.sqrt(ratio))}
    else:
        raise ConfigError("preset", f"unknown preset {name!r}; choose from {PRESET_NAMES}")
    base.update(overrides)
    return ScenarioConfig(**base)  # type: ignore[arg-type]
