"""``estimator_bank`` node: the first level (eq. 5.20-5.22).

Subscribes ``state_estimate`` and ``cmd``; publishes ``bank/models``
(``step:1, theta:N*p, prev_errors:N*n, prev_valid:1``): the models of step k and the
identification errors of step k - 1 (``prev_valid`` 0 and zeros in the first message,
which has no previous step). On the estimate of step k it computes the errors of
step k; on the command of step k it integrates the bank to k + 1 (parameters frozen
if the command was saturated) and publishes the models of step k + 1 with the errors
of step k (the models of the first step go out with its estimate), in the order
estimate(k), command(k), ... whatever the order of arrival (:class:`StepSequencer`).
Publishing theta_{k+1} as soon as u_k is known lets the second level and the
controller prepare step k + 1 while the plant and the EKF produce its estimate: three
serial hops per control step instead of five. One message a step carries both, as the
second level needs both (errors(k) to advance the weights, theta(k + 1) to combine),
and every delivery costs both processes CPU.

In real time (``mode: realtime``) the newest estimate wins (:class:`LatestSequencer`): a
bank that fell behind integrates over the steps it missed with the newest estimate and
command it has (held, as the plant holds the command) and publishes the models of the
newest step only, with no errors for a step whose estimate it never had
(``prev_valid`` 0: the second level holds its weights over it); counted on
``/diagnostics`` (``skipped`` estimates, ``held`` and ``late`` commands).

Jump-aware MMTLA (``jump_aware`` settings; lockstep only): the second level decides
(``weights_node``). The bank publishes the errors of step k on ``bank/errors`` as soon
as the estimate of step k is in, and integrates over step k only once the verdict of
step k (``bank/reseed``) has been applied to its models at that estimate: a command
that comes first waits for it. The errors of step k then go out with the models of
step k + 1 as re-seeded (zero for a restarted model), as in process.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from .. import messages as msgs
from .diagnostics import add_diagnostics, level_of, publish_diagnostics
from .event_handlers import WithoutEventHandlers
from .parameter_trace import ParameterTrace
from .params import (
    MAX_LAG,
    MODE,
    Param,
    add_tunables,
    checked,
    declare,
    is_realtime,
    require_structure,
)
from .parts import load_parts
from .sequencing import LatestSequencer, StepSequencer
from .spin import run
from .topics import TOPICS, lockstep_qos, loop_qos, unpack_cmd

__all__ = ["EstimatorBankNode", "main"]


class EstimatorBankNode(WithoutEventHandlers, Node):
    """The first level (eq. 5.20-5.22): the bank of N identification models."""

    #: The node's name (before remapping), also in start-up errors of a composed process.
    NODE_NAME: ClassVar[str] = "estimator_bank"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self.scn, parts = load_parts(self)
        self.scheme = parts.scheme
        self.bank = parts.scheme.bank
        self.est_codec = msgs.codec(msgs.layout("state_estimate", xhat=self.bank.n))
        self.models_codec = msgs.codec(msgs.layout(
            "bank_models", theta=self.bank.N * self.bank.p,
            prev_errors=self.bank.N * self.bank.n))
        self.m = parts.model.m
        g0 = float(self.bank.Gamma[0, 0]) if self.bank.adapt else 0.0
        vals = declare(self, [
            Param("N", int(self.bank.N), "number of models", read_only=True),
            Param("p", int(self.bank.p), "parameters per model", read_only=True),
            Param("adaptation_gain", g0, "Gamma = gain * I of the first-level law",
                  low=0.0, high=1e6),
            MODE,
            MAX_LAG,
            Param("horizon_steps", -1, "steps of the run (-1: the scenario's horizon);"
                  " no models are published past it", read_only=True, low=-1,
                  high=10**9),
            *(Param(name, [float(v) for v in np.ravel(val)], desc, read_only=True)
              for name, val, desc in self._structure())])
        require_structure(vals, N=self.bank.N, p=self.bank.p)
        self.realtime = checked("mode", lambda: is_realtime(vals))
        #: jump-aware: the scheme that applies the second level's verdicts, or None
        self.jump: Any = self.scheme if getattr(self.scheme, "settings", None) else None
        if self.jump is not None and self.realtime:
            raise ValueError(f"parameter mode: scheme {self.scheme.name!r} is jump-aware "
                             "(jump_aware), which runs in lockstep only")
        self.verdict_step = -1  # the last step whose verdict is applied
        self.held_cmds: dict[int, Any] = {}  # commands waiting for their step's verdict
        self.reseeds = 0  # verdicts that restarted models
        self.restarted = 0  # models restarted by them
        self.seq: Any = (LatestSequencer(self._publish, self._step_latest)
                         if self.realtime else
                         StepSequencer(self._publish, self._step, first=None,  # rejoins
                                       max_lag=int(vals["max_lag_steps"])))
        self.last_cmd: Any = None
        for name, val, _ in self._structure():
            if not np.array_equal(np.ravel(vals[name]), np.ravel(val)):
                raise ValueError(f"parameter {name}: structural, fixed by the scenario "
                                 f"({self.scn.source}); got {list(vals[name])}")
        K = int(vals["horizon_steps"])
        self.K = K if K >= 0 else int(round(self.scn.horizon / self.scn.control_period))
        if vals["adaptation_gain"] != g0:
            checked("adaptation_gain", lambda: self._gain(vals["adaptation_gain"]))()

        add_tunables(self, {"adaptation_gain": self._gain})
        self.trace = ParameterTrace(self, self.scn.control_period)
        self.freeze = self.scn.freeze_when_saturated
        self.dt = self.scn.control_period
        self.xh = None
        self.err: Any = None  # identification errors of the current step
        self.err_step = -1  # the step of those errors
        self.rejected = 0
        self.started = False

        self.pub = self.create_publisher(Float64MultiArray, TOPICS["bank_models"],
                                         lockstep_qos())
        q = loop_qos(self.realtime)
        self.create_subscription(Float64MultiArray, TOPICS["state_estimate"],
                                 self.on_estimate, q, raw=True)
        self.create_subscription(Float64MultiArray, TOPICS["cmd"], self.on_cmd, q,
                                 raw=True)
        if self.jump is not None:
            self.pub_errors = self.create_publisher(Float64MultiArray, TOPICS["bank_errors"],
                                                    lockstep_qos())
            self.verdict_layout = msgs.layout("jump_verdict", mask=self.bank.N,
                                              theta=self.bank.N * self.bank.p)
            self.create_subscription(Float64MultiArray, TOPICS["jump_verdict"],
                                     self.on_verdict, lockstep_qos(), raw=True)
        add_diagnostics(self, lambda: (
            level_of(self.rejected + self.seq.stale > 0)[0],
            f"rejected {self.rejected}, projections {self.bank.projection_count}",
            {"mode": vals["mode"], "rejected": self.rejected, "stale": self.seq.stale,
             "skipped": self.seq.skipped,
             **({"held": self.seq.held, "late": self.seq.late} if self.realtime else {}),
             "projection_active": self.bank.projection_count, "step": self.seq.k,
             **({"reseeds_applied": self.reseeds, "models_restarted": self.restarted}
                if self.jump is not None else {})}))

    def _structure(self) -> list[tuple[str, Any, str]]:
        """Read-only parameters that mirror the scenario's bank (shown, checked)."""
        b = self.bank
        return [("box_lower", b.lower, "parameter box, lower bounds (scenario)"),
                ("box_upper", b.upper, "parameter box, upper bounds (scenario)"),
                ("models", b.theta0, "initial models theta_j(0), N*p row-major"),
                ("observer_A", b.A, "observer matrix A, n*n row-major (Hurwitz)")]

    def _gain(self, v: Any) -> Any:
        # imported here, as the runner's parts are (``parts``): core.bank brings SciPy
        from ..core.bank import check_gain

        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise ValueError(f"must be a number >= 0, got {v!r}")
        G = check_gain(float(v), self.bank.p)

        def apply() -> None:
            self.bank.Gamma = G

        return apply

    def on_estimate(self, msg: Any) -> None:
        try:
            f = self.est_codec.decode(msg)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected state estimate: {exc}")
            return
        self.seq.push_a(int(f["step"][0]), f["xhat"].copy())

    def on_cmd(self, msg: Any) -> None:
        f = unpack_cmd(self, msg, self.m)
        if f is None:
            return
        k = int(f["step"][0])
        cmd = (f["u"], f["saturated"][0] > 0.5)
        if self.jump is not None and k > self.verdict_step:
            self.held_cmds[k] = cmd  # integrate once the verdict of step k is applied
            return
        self.seq.push_b(k, cmd)

    def on_verdict(self, msg: Any) -> None:
        """Jump-aware: apply the second level's verdict on step k to the models, at the
        estimate of step k (whose errors it was made on); then its command may go."""
        from ..core.jump import JumpVerdict

        try:
            f = msgs.unpack_raw(msg, self.verdict_layout)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected verdict: {exc}")
            return
        k = int(f["step"][0])
        if k <= self.verdict_step:
            return  # a replayed history
        if k != self.err_step:
            raise RuntimeError(f"verdict of step {k} without the estimate of that step "
                               f"(the bank is at step {self.err_step})")
        action = int(f["action"][0])
        if action:
            mask = f["mask"] > 0.5
            self.jump.apply_bank(JumpVerdict(action, mask, f["theta"].reshape(
                self.bank.N, self.bank.p)), self.xh)
            self.err = self.bank.errors(self.xh)
            self.reseeds += 1
            self.restarted += int(mask.sum())
            # reported at once, as the second level reports its verdicts: a recorder sees
            # every restart however soon the run ends after it (a lockstep run can end
            # within the 1 s of the periodic report; seen in CI: the bag's last status
            # of the bank predated the re-seeding it had applied)
            publish_diagnostics(self)
        self.verdict_step = k
        cmd = self.held_cmds.pop(k, None)
        if cmd is not None:
            self.seq.push_b(k, cmd)

    def _models(self, k: int, prev_errors: Any) -> None:
        """Publish the models of step k with the errors of step k - 1 (or none)."""
        valid = prev_errors is not None
        if not valid:
            prev_errors = np.zeros((self.bank.N, self.bank.n))
        self.pub.publish(self.models_codec.encode_flat(
            [k, *self.bank.theta.ravel().tolist(), *prev_errors.ravel().tolist(),
             1.0 if valid else 0.0]))

    def _publish(self, k: int, xh: Any) -> None:
        self.trace.step(k)
        if not self.started:  # zero initial state error (method notes)
            self.scheme.reset(xh)
            self.started = True
            self._models(k, None)
        self.xh = xh
        self.err = self.bank.errors(xh)
        self.err_step = k
        if self.jump is not None:
            self.pub_errors.publish(msgs.pack_raw([("step", [k]), ("errors", self.err)]))

    def _step(self, k: int, cmd: Any) -> None:
        if cmd is None:  # real time, command late: hold the last one (as the plant)
            cmd = self.last_cmd if self.last_cmd is not None else (
                np.zeros(self.m), False)
        self.last_cmd = cmd
        u, saturated = cmd
        self.scheme.step_bank(self.xh, u, self.dt, self.freeze and saturated)
        if k + 1 < self.K:
            self._models(k + 1, self.err)

    def _step_latest(self, k: int, cmd: Any, final: bool) -> None:
        """Real time: integrate over step k with the newest estimate and its command (or
        the held one, or zero volts before the first); publish the models of k + 1 after
        the last step of a catch-up, with the errors of k if its estimate came."""
        u, saturated = (np.zeros(self.m), False) if cmd is None else cmd
        self.scheme.step_bank(self.xh, u, self.dt, self.freeze and saturated)
        if final and k + 1 < self.K:
            self._models(k + 1, self.err if self.err_step == k else None)


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run(EstimatorBankNode, args)
