"""``ekf`` node: encoder angles -> state estimate (Appendix A.4).

Subscribes ``encoders`` (JointState) and ``cmd``; publishes ``state_estimate``
(``step:1, xhat:n``). On encoders of step k it corrects and publishes; on the
command of step k it predicts to k + 1 with the nominal model. The two topics
come from different publishers (or a replayed bag), so their order is not
guaranteed: in lockstep (``mode``, the default) a :class:`StepSequencer` applies them
as encoders(k), command(k), ... In real time (``mode: realtime``) a
:class:`LatestSequencer` lets the newest sample win: encoders newer than the next step
are corrected at once, after predicting over the samples skipped with the commands of
those steps where they came, else the newest command (the plant holds it too); counted
on ``/diagnostics`` (``skipped`` samples, ``held`` and ``late`` commands).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .. import messages as msgs
from .diagnostics import add_diagnostics, level_of
from .event_handlers import WithoutEventHandlers
from .parameter_trace import ParameterTrace
from .params import MAX_LAG, MODE, Param, add_tunables, checked, declare, is_realtime
from .parts import load_parts
from .sequencing import LatestSequencer, StepSequencer
from .spin import run
from .topics import TOPICS, lockstep_qos, loop_qos, unpack_cmd

__all__ = ["EkfNode", "main"]


class EkfNode(WithoutEventHandlers, Node):
    """The EKF of the loop (Appendix A.4): corrects on encoders(k), predicts on cmd(k)."""

    #: The node's name (before remapping), also in start-up errors of a composed process.
    NODE_NAME: ClassVar[str] = "ekf"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self.scn, parts = load_parts(self)
        self.ekf = parts.observer
        self.nominal = np.asarray(parts.nominal, dtype=float)  # converted once
        self.n = parts.model.n
        self.m = parts.model.m
        self.joints = self.scn.spec.joints
        self.dt = self.scn.control_period
        self.rejected = 0
        # in-process hand-off (``ekf_controller`` in real time): called with each
        # estimate's bytes before they are published
        self.handoff: Callable[[bytes], None] | None = None
        vals = declare(self, [
            MODE,
            MAX_LAG,
            Param("Q", [float(v) for v in np.diag(self.ekf.Qc)],
                  "process noise (diagonal, continuous-time density), > 0"),
            Param("R", [float(v) for v in np.diag(self.ekf.Rc)],
                  "measurement noise (diagonal), > 0")])
        self.realtime = checked("mode", lambda: is_realtime(vals))
        self.seq: Any = (LatestSequencer(self._correct, self._predict_latest)
                         if self.realtime else
                         StepSequencer(self._correct, self._predict,
                                       max_lag=int(vals["max_lag_steps"])))
        self.last_u = np.zeros(self.m)
        for name in ("Q", "R"):
            checked(name, lambda: self._cov(name, vals[name]))()
        add_tunables(self, {"Q": lambda v: self._cov("Q", v),
                            "R": lambda v: self._cov("R", v)})
        self.trace = ParameterTrace(self, self.dt)
        self.pub = self.create_publisher(Float64MultiArray, TOPICS["state_estimate"],
                                         lockstep_qos())
        self.enc = msgs.JointStateCodec(self.joints)
        self.est = msgs.codec(msgs.layout("state_estimate", xhat=self.n))
        self.u0 = np.zeros(self.m)  # before the first command (as the plant applies)
        q = loop_qos(self.realtime)
        self.sub_encoders = self.create_subscription(
            JointState, TOPICS["encoders"], self.on_encoders, q, raw=True)
        self.create_subscription(Float64MultiArray, TOPICS["cmd"], self.on_cmd, q,
                                 raw=True)
        add_diagnostics(self, lambda: (
            level_of(self.rejected + self.seq.stale > 0)[0],
            f"rejected {self.rejected}, stale {self.seq.stale}, step {self.seq.k}",
            {"mode": vals["mode"], "rejected": self.rejected, "stale": self.seq.stale,
             "skipped": self.seq.skipped, "step": self.seq.k,
             **({"held": self.seq.held, "late": self.seq.late} if self.realtime
                else {})}))

    def _cov(self, name: str, v: Any) -> Any:
        a = np.asarray(v, dtype=float).reshape(-1)
        size = self.ekf.n if name == "Q" else self.ekf.m
        if a.size != size or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"needs {size} finite entries > 0 (a positive definite "
                             f"diagonal), got {list(v)}")

        def apply() -> None:
            self.ekf.set_noise(**{name: a})

        return apply

    def on_encoders(self, msg: Any) -> None:
        try:
            t, y = self.enc.decode(msg)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected encoder message: {exc}")
            return
        k = int(round(t / self.dt))
        if abs(t - k * self.dt) > 0.01 * self.dt or k < 0:
            self.rejected += 1  # not a sample of this loop's control grid
            self.get_logger().warn(f"rejected encoder message: stamp {t:.9f} s is not "
                                   f"on the {self.dt:g} s control grid")
            return
        self.seq.push_a(k, y)

    def on_cmd(self, msg: Any) -> None:
        f = unpack_cmd(self, msg, self.m)
        if f is None:
            return
        self.seq.push_b(int(f["step"][0]), f["u"])

    def _correct(self, k: int, y: Any) -> None:
        self.trace.step(k)
        self.ekf.update(y)
        raw = self.est.encode_flat([k, *self.ekf.x_view().tolist()])
        if self.handoff is not None:
            self.handoff(raw)
        self.pub.publish(raw)

    def _predict(self, k: int, u: Any) -> None:
        if u is None:  # real time, command late: the plant holds the last one too
            u = self.last_u
        self.last_u = u
        self.ekf.predict(u, self.nominal, self.dt)

    def _predict_latest(self, k: int, u: Any, final: bool) -> None:
        """Real time: predict over step k with its command, the held one, or zero volts
        before the first command (as the plant applies)."""
        self.ekf.predict(self.u0 if u is None else u, self.nominal, self.dt)


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run(EkfNode, args)
