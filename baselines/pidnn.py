"""PIDNN: the PID neural-network baseline of the paper's refs [13], [30].

One 2-3-1 network per actuator j:

* inputs: the set-point r_j and the measured state y_j of the POIs it serves, each the
  B-weighted mean over those POIs (weights b_ij / Σ_i b_ij), divided by max(1, |x*|);
* hidden layer: a proportional, an integral and a derivative neuron, each with net input
  v_1h r_j + v_2h y_j and outputs saturated at ±1: P = sat(net), I = sat(I(k−1) + net),
  D = sat(net − net(k−1));
* output: v_j = Σ_h w_h o_h, applied as u_j = u_max v_j (then clipped to the admissible box
  by the loop).

Initialisation from a PID law: v_1h = +1, v_2h = −1 (every hidden neuron starts from the
error e = r − y) and (w_P, w_I, w_D) = (K_p, K_i, K_d). Training is online back-propagation
of E = ½ e(k)², with the plant's Jacobian replaced by its sign (+1: heaters heat), the
standard PIDNN simplification:

    w_h  ← w_h  + η e(k) o_h(k−1)
    v_ih ← v_ih + η e(k) w_h sat'(net_h(k−1)) input_i(k−1)

PIDNN minimises the control error only: energy and delay enter through the loop's
projection, which is why it needs steps to train and converges more slowly than LDA/SUMT.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from wsancvx.options import Option, number, positive, validate_options
from wsancvx.scenario import Scenario
from wsancvx.simulation.controllers import ControlOutput, StepContext
from wsancvx.typing import FloatArray


def _three_finite_numbers(value: Any) -> bool:
    return len(value) == 3 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        for v in value)


class PIDNNController:
    """Per-actuator 2-3-1 PID neural networks, trained online.

    Parameters
    ----------
    gains
        Initial (K_p, K_i, K_d).
    learning_rate
        η of the back-propagation updates.
    """

    name = "pidnn"
    OPTIONS: ClassVar[dict[str, Option]] = {
        "gains": Option((0.4, 0.05, 0.05), (list, tuple), "initial (K_p, K_i, K_d)",
                        _three_finite_numbers, "three finite numbers"),
        "learning_rate": number(0.02, "back-propagation step", positive, "> 0"),
    }

    def __init__(self, **options: Any) -> None:
        values = validate_options("controller 'pidnn'", self.OPTIONS, options)
        self.gains = np.asarray(values["gains"], dtype=float)
        self.learning_rate: float = values["learning_rate"]
        self._weights: FloatArray | None = None

    def reset(self, scenario: Scenario) -> None:
        """Initialise every network from the PID law."""
        n_a = scenario.n_a
        B = np.abs(scenario.B.toarray())  # a dense baseline: small networks
        served = B.sum(axis=0)
        self._mix = np.divide(B, served, out=np.zeros_like(B), where=served > 0)  # n_p × n_a
        self._active = served > 0
        self._scale = max(1.0, float(np.max(np.abs(scenario.x_star))))
        self._weights = np.tile(self.gains, (n_a, 1))  # w_h per actuator
        self._input_weights = np.tile(np.array([[1.0], [-1.0]]), (n_a, 1, 3))  # v_ih
        self._integral = np.zeros((n_a, 3))
        self._net_prev = np.zeros((n_a, 3))
        self._out_prev = np.zeros((n_a, 3))
        self._inputs_prev = np.zeros((n_a, 2))
        self._trained = False

    def _hidden(self, inputs: FloatArray) -> tuple[FloatArray, FloatArray]:
        net = np.einsum("ai,aih->ah", inputs, self._input_weights)
        out = np.empty_like(net)
        out[:, 0] = np.clip(net[:, 0], -1.0, 1.0)
        out[:, 1] = np.clip(self._integral[:, 1] + net[:, 1], -1.0, 1.0)
        out[:, 2] = np.clip(net[:, 2] - self._net_prev[:, 2], -1.0, 1.0)
        return net, out

    def _train(self, error: FloatArray) -> None:
        assert self._weights is not None
        eta = self.learning_rate
        unsaturated = (np.abs(self._out_prev) < 1.0).astype(float)
        delta = error[:, None] * self._weights * unsaturated  # back through the output
        self._weights += eta * error[:, None] * self._out_prev
        self._input_weights += eta * self._inputs_prev[:, :, None] * delta[:, None, :]

    def control(self, context: StepContext) -> ControlOutput:
        """Train on the error just measured, then compute u(k)."""
        assert self._weights is not None, "reset() must be called first"
        setpoint = self._mix.T @ context.problem.x_star / self._scale
        measured = self._mix.T @ context.x_hat / self._scale
        error = np.where(self._active, setpoint - measured, 0.0)
        if self._trained:
            self._train(error)
        inputs = np.stack([setpoint, measured], axis=1)
        net, out = self._hidden(inputs)
        u = np.where(self._active, context.problem.u_max * (out * self._weights).sum(axis=1), 0.0)
        self._integral[:, 1] = out[:, 1]
        self._net_prev, self._out_prev, self._inputs_prev = net, out, inputs
        self._trained = True
        return ControlOutput(u=np.clip(u, context.problem.u_min, context.problem.u_max),
                             status="optimal", iterations_outer=1, iterations_inner=0)
