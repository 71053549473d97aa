"""``second_level_weights`` node: the second level (eq. 3.57-3.61), lockstep.

Subscribes ``bank/estimates`` and ``bank/errors``; publishes ``theta_s``
(``step:1, theta_s:p, w:N``): ``theta_s = Proj_box(sum_j w_j theta_j)`` with the models
and weights of step k, after which the weights advance with the errors of step k, in
the order models(k), errors(k), ... whatever the order of arrival
(:class:`StepSequencer`). With N = 1 it is a pass-through.
"""

from __future__ import annotations

from typing import Any

from .. import messages as msgs
from .common import (
    MAX_LAG,
    TOPICS,
    Param,
    StepSequencer,
    add_diagnostics,
    declare,
    level_of,
    load_parts,
    lockstep_qos,
    require_structure,
    run,
)


class WeightsNode:
    def __new__(cls, argv: list[str]) -> Any:
        from rcl_interfaces.msg import SetParametersResult
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray

        from ..core.weights import SecondLevelWeights

        class _Weights(Node):
            def __init__(self) -> None:
                super().__init__("second_level_weights")
                self.scn, parts = load_parts(self)
                bank = parts.scheme.bank
                self.N, self.p, self.n = bank.N, bank.p, bank.n
                self.lower, self.upper = bank.lower, bank.upper
                self.weights = parts.scheme.weights or SecondLevelWeights(1)
                vals = declare(self, [
                    MAX_LAG,
                    Param("N", int(self.N), "number of models", read_only=True),
                    Param("gamma", float(self.weights.gamma), "weight-law gain gamma_w (1/s)",
                          low=0.0, high=1e6),
                ])
                require_structure(vals, N=self.N)
                self.weights.gamma = float(vals["gamma"])
                self.add_on_set_parameters_callback(self.on_set)
                self.dt = self.scn.control_period
                self.rejected = 0
                self.seq = StepSequencer(self._combine, self._advance, first=None,  # rejoins
                                         max_lag=int(vals["max_lag_steps"]))
                q = lockstep_qos()
                self.pub = self.create_publisher(Float64MultiArray, TOPICS["theta_s"], q)
                self.create_subscription(Float64MultiArray, TOPICS["bank_estimates"],
                                         self.on_estimates, q)
                self.create_subscription(Float64MultiArray, TOPICS["bank_errors"],
                                         self.on_errors, q)
                add_diagnostics(self, lambda: (
                    level_of(self.rejected + self.seq.stale > 0)[0],
                    f"rejected {self.rejected}, stale {self.seq.stale}",
                    {"rejected": self.rejected, "stale": self.seq.stale,
                     "skipped": self.seq.skipped,
                     "step": self.seq.k,
                     "w": [round(float(v), 6) for v in self.weights.w]}))

            def on_set(self, params: list[Any]) -> Any:
                for prm in params:
                    if prm.name == "gamma":
                        v = prm.value
                        if not isinstance(v, float) or v < 0.0:
                            return SetParametersResult(successful=False,
                                                       reason="gamma must be a float >= 0")
                        self.weights.gamma = v  # takes effect at the next step
                return SetParametersResult(successful=True)

            def _unpack(self, msg: Any, field: str, size: int) -> Any:
                try:
                    f = msgs.unpack(msg, [("step", 1), (field, size)])
                except msgs.MessageError as exc:
                    self.rejected += 1
                    self.get_logger().warn(f"rejected bank {field}: {exc}")
                    return None
                return int(f["step"][0]), f[field].copy()

            def on_estimates(self, msg: Any) -> None:
                got = self._unpack(msg, "theta", self.N * self.p)
                if got is not None:
                    self.seq.push_a(got[0], got[1].reshape(self.N, self.p))

            def on_errors(self, msg: Any) -> None:
                got = self._unpack(msg, "errors", self.N * self.n)
                if got is not None:
                    self.seq.push_b(got[0], got[1].reshape(self.N, self.n))

            def _combine(self, k: int, theta: Any) -> None:
                if self.N == 1:
                    th_s = theta[0].copy()
                else:
                    th_s = self.weights.combine(theta, self.lower, self.upper)
                self.pub.publish(msgs.pack([("step", [k]), ("theta_s", th_s),
                                            ("w", self.weights.w)]))

            def _advance(self, k: int, E: Any) -> None:
                if E is None:  # real time, errors late: the weights hold for this period
                    return
                self.weights.step(E, self.dt)

        return _Weights()


def main(argv: list[str] | None = None) -> int:
    return run(WeightsNode, argv)
