"""``second_level_weights`` node: the second level (eq. 3.57-3.61), lockstep.

Subscribes ``bank/estimates``; publishes ``theta_s`` (``step:1, theta_s:p, w:N``):
``theta_s = Proj_box(sum_j w_j theta_j)`` with the weights of step k, after which
the weights advance with the errors of step k. With N = 1 it is a pass-through.
"""

from __future__ import annotations

from typing import Any

from .. import messages as msgs
from .common import TOPICS, Param, add_diagnostics, declare, level_of, load_parts, lockstep_qos, run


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
                    Param("N", int(self.N), "number of models", read_only=True),
                    Param("gamma", float(self.weights.gamma), "weight-law gain gamma_w (1/s)",
                          low=0.0, high=1e6),
                ])
                self.weights.gamma = float(vals["gamma"])
                self.add_on_set_parameters_callback(self.on_set)
                self.dt = self.scn.control_period
                self.rejected = 0
                q = lockstep_qos()
                self.pub = self.create_publisher(Float64MultiArray, TOPICS["theta_s"], q)
                self.create_subscription(Float64MultiArray, TOPICS["bank_estimates"],
                                         self.on_estimates, q)
                add_diagnostics(self, lambda: (
                    level_of(self.rejected > 0)[0], f"rejected {self.rejected}",
                    {"rejected": self.rejected, "w": [round(float(v), 6)
                                                      for v in self.weights.w]}))

            def on_set(self, params: list[Any]) -> Any:
                for prm in params:
                    if prm.name == "gamma":
                        v = prm.value
                        if not isinstance(v, float) or v < 0.0:
                            return SetParametersResult(successful=False,
                                                       reason="gamma must be a float >= 0")
                        self.weights.gamma = v  # takes effect at the next step
                return SetParametersResult(successful=True)

            def on_estimates(self, msg: Any) -> None:
                try:
                    f = msgs.unpack(msg, [("step", 1), ("theta", self.N * self.p),
                                          ("errors", self.N * self.n)])
                except msgs.MessageError as exc:
                    self.rejected += 1
                    self.get_logger().warn(f"rejected bank estimates: {exc}")
                    return
                theta = f["theta"].reshape(self.N, self.p)
                E = f["errors"].reshape(self.N, self.n)
                if self.N == 1:
                    th_s = theta[0].copy()
                else:
                    th_s = self.weights.combine(theta, self.lower, self.upper)
                self.pub.publish(msgs.pack([("step", f["step"]), ("theta_s", th_s),
                                            ("w", self.weights.w)]))
                self.weights.step(E, self.dt)

        return _Weights()


def main(argv: list[str] | None = None) -> int:
    return run(WeightsNode, argv)
