"""``controller`` node: reference and feedback-linearizing control, lockstep.

Subscribes ``state_estimate`` and ``theta_s``; when both of step k have arrived
it publishes ``cmd`` (``step:1, u:m, saturated:1``) and ``reference``
(``step:1, yd:m*(order+1)``). Gains per output are tunable parameters, checked
Hurwitz by the on-set callback; a rejected value leaves the controller unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import messages as msgs
from ..core.lyapunov import hurwitz_poly_check
from .common import TOPICS, Param, add_diagnostics, declare, level_of, load_parts, lockstep_qos, run


class ControllerNode:
    def __new__(cls, argv: list[str]) -> Any:
        from rcl_interfaces.msg import SetParametersResult
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray

        class _Controller(Node):
            def __init__(self) -> None:
                super().__init__("controller")
                self.scn, parts = load_parts(self)
                self.ctl = parts.controller
                self.reference = parts.reference
                self.order = parts.order
                self.n, self.p, self.m = parts.model.n, parts.model.p, parts.model.m
                self.N = parts.scheme.bank.N
                self.dt = self.scn.control_period
                table = [Param(f"gains_{o}", [float(v) for v in c],
                               f"virtual-input gains of {o} [c on e, e', ...]; Hurwitz")
                         for o, c in zip(self.scn.outputs, self.ctl.c)]
                vals = declare(self, table)
                self.ctl.c = [self._gains(f"gains_{o}", vals[f"gains_{o}"], c.size)
                              for o, c in zip(self.scn.outputs, self.ctl.c)]
                self.add_on_set_parameters_callback(self.on_set)
                self.pending: dict[int, dict[str, Any]] = {}
                self.rejected = 0
                self.prepared = False
                q = lockstep_qos()
                self.pub_cmd = self.create_publisher(Float64MultiArray, TOPICS["cmd"], q)
                self.pub_ref = self.create_publisher(Float64MultiArray, TOPICS["reference"], q)
                self.create_subscription(Float64MultiArray, TOPICS["state_estimate"],
                                         self.on_estimate, q)
                self.create_subscription(Float64MultiArray, TOPICS["theta_s"], self.on_theta, q)
                add_diagnostics(self, self.diagnose)

            def diagnose(self) -> tuple[int, str, dict[str, Any]]:
                info = self.ctl.info
                level, word = level_of(self.rejected > 0 or info.near_singular > 0
                                       or info.saturated > 0, info.non_finite > 0)
                why = (f"{word}: saturated {info.saturated}, near-singular {info.near_singular}"
                       f" (min sigma {info.min_sigma:.3g}), non-finite {info.non_finite}, "
                       f"rejected messages {self.rejected}")
                return level, why, {"saturated": info.saturated,
                                    "near_singular": info.near_singular,
                                    "min_sigma": info.min_sigma, "non_finite": info.non_finite,
                                    "rejected": self.rejected}

            def on_set(self, params: list[Any]) -> Any:
                new = list(self.ctl.c)
                for prm in params:
                    if not prm.name.startswith("gains_"):
                        continue
                    out = prm.name[len("gains_"):]
                    if out not in self.scn.outputs:
                        return SetParametersResult(successful=False, reason=f"no output {out}")
                    i = self.scn.outputs.index(out)
                    try:
                        new[i] = self._gains(prm.name, prm.value, new[i].size)
                    except ValueError as exc:
                        return SetParametersResult(successful=False, reason=str(exc))
                self.ctl.c = new  # takes effect at the next control step
                return SetParametersResult(successful=True)

            @staticmethod
            def _gains(name: str, value: Any, size: int) -> Any:
                """Gains of one output, checked: the size, finite, Hurwitz."""
                c = np.asarray(value, dtype=float).reshape(-1)
                if c.size != size:
                    raise ValueError(f"parameter {name} needs {size} gains, got {c.size}")
                try:
                    hurwitz_poly_check(c)
                except ValueError as exc:
                    raise ValueError(f"parameter {name}: {exc}") from None
                return c

            def _slot(self, k: int) -> dict[str, Any]:
                return self.pending.setdefault(k, {})

            def on_estimate(self, msg: Any) -> None:
                try:
                    f = msgs.unpack(msg, [("step", 1), ("xhat", self.n)])
                except msgs.MessageError as exc:
                    self.rejected += 1
                    self.get_logger().warn(f"rejected state estimate: {exc}")
                    return
                k = int(f["step"][0])
                self._slot(k)["x"] = f["xhat"].copy()
                self._try(k)

            def on_theta(self, msg: Any) -> None:
                try:
                    f = msgs.unpack(msg, [("step", 1), ("theta_s", self.p), ("w", self.N)])
                except msgs.MessageError as exc:
                    self.rejected += 1
                    self.get_logger().warn(f"rejected theta_s: {exc}")
                    return
                k = int(f["step"][0])
                self._slot(k)["theta"] = f["theta_s"].copy()
                self._try(k)

            def _try(self, k: int) -> None:
                s = self.pending.get(k, {})
                if "x" not in s or "theta" not in s:
                    return
                del self.pending[k]
                if not self.prepared and hasattr(self.ctl, "prepare"):
                    self.ctl.prepare(s["theta"], s["x"])
                self.prepared = True
                yd = self.reference.derivatives(k * self.dt, self.order)
                u = self.ctl(s["x"], s["theta"], yd)
                sat = 1.0 if getattr(self.ctl, "saturated_now", False) else 0.0
                self.pub_cmd.publish(msgs.pack([("step", [k]), ("u", u), ("saturated", [sat])]))
                self.pub_ref.publish(msgs.pack([("step", [k]), ("yd", yd)]))

        return _Controller()


def main(argv: list[str] | None = None) -> int:
    return run(ControllerNode, argv)
