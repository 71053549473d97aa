"""``second_level_weights`` node: the second level (eq. 3.57-3.61).

Subscribes ``bank/models`` (the models of step k with the identification errors of
step k - 1); publishes ``theta_s`` (``step:1, theta_s:p, w:N``). On the message of step
k the weights first advance with the errors of step k - 1, then ``theta_s =
Proj_box(sum_j w_j theta_j)`` combines the models of step k: the order models(k - 1),
errors(k - 1), models(k), ... of the in-process loop. With N = 1 it is a pass-through.

One publisher's messages arrive in order, so the node needs no sequencing: a message
of a step already done (a transient-local history replayed to a late or restarted
subscriber) is stale and ignored; a gap (the bank restarted) is counted in
``skipped``, and the weights hold over it (the errors of the step before a gap, or
of the step before the bank's first message, are not there). In real time (``mode:
realtime``) it subscribes keep-last 1, best effort: after a stall it combines the newest
models only, the steps between counted in ``skipped``.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from .. import messages as msgs
from .diagnostics import add_diagnostics, level_of
from .event_handlers import WithoutEventHandlers
from .parameter_trace import ParameterTrace
from .params import MODE, Param, checked, declare, is_realtime, require_structure
from .parts import load_parts
from .spin import run
from .topics import TOPICS, lockstep_qos, loop_qos

__all__ = ["SecondLevelWeightsNode", "main"]


class SecondLevelWeightsNode(WithoutEventHandlers, Node):
    """The second level (eq. 3.57-3.61): weights and the combined estimate theta_s."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("second_level_weights", **kwargs)
        self.scn, parts = load_parts(self)
        bank = parts.scheme.bank
        self.N, self.p, self.n = bank.N, bank.p, bank.n
        self.lower, self.upper = bank.lower, bank.upper
        # imported here, as the runner's parts are (``parts``): the core brings SciPy
        from ..core.weights import SecondLevelWeights

        self.weights = parts.scheme.weights or SecondLevelWeights(1)
        vals = declare(self, [
            MODE,
            Param("N", int(self.N), "number of models", read_only=True),
            Param("gamma", float(self.weights.gamma), "weight-law gain gamma_w (1/s)",
                  low=0.0, high=1e6),
        ])
        require_structure(vals, N=self.N)
        self.weights.gamma = float(vals["gamma"])
        self.add_on_set_parameters_callback(self.on_set)
        self.dt = self.scn.control_period
        self.trace = ParameterTrace(self, self.dt)
        self.rejected = 0
        self.stale = 0
        self.skipped = 0
        self.k: int | None = None  # the last step combined
        self.layout = msgs.layout("bank_models", theta=self.N * self.p,
                                  prev_errors=self.N * self.n)
        realtime = checked("mode", lambda: is_realtime(vals))
        self.pub = self.create_publisher(Float64MultiArray, TOPICS["theta_s"],
                                         lockstep_qos())
        self.create_subscription(Float64MultiArray, TOPICS["bank_models"],
                                 self.on_models, loop_qos(realtime), raw=True)
        add_diagnostics(self, lambda: (
            level_of(self.rejected + self.stale > 0)[0],
            f"rejected {self.rejected}, stale {self.stale}",
            {"mode": vals["mode"], "rejected": self.rejected, "stale": self.stale,
             "skipped": self.skipped, "step": self.k,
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

    def on_models(self, msg: Any) -> None:
        try:
            f = msgs.unpack_raw(msg, self.layout)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected bank models: {exc}")
            return
        k = int(f["step"][0])
        if self.k is not None and k <= self.k:
            self.stale += 1
            return
        self.trace.step(k)
        if self.k is not None and k > self.k + 1:
            self.skipped += k - self.k - 1  # the weights hold over the gap
        elif self.k is not None and f["prev_valid"][0] > 0.5:
            self.weights.step(f["prev_errors"].reshape(self.N, self.n), self.dt)
        self.k = k
        theta = f["theta"].reshape(self.N, self.p)
        if self.N == 1:
            th_s = theta[0].copy()
        else:
            th_s = self.weights.combine(theta, self.lower, self.upper)
        self.pub.publish(msgs.pack_raw([("step", [k]), ("theta_s", th_s),
                                    ("w", self.weights.w)]))


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run(SecondLevelWeightsNode, args)
