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

import json
from typing import Any, ClassVar

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from .. import messages as msgs
from .diagnostics import add_diagnostics, level_of, publish_diagnostics
from .event_handlers import WithoutEventHandlers
from .parameter_trace import ParameterTrace
from .params import MODE, Param, checked, declare, is_realtime, require_structure
from .parts import load_parts
from .spin import run
from .topics import TOPICS, lockstep_qos, loop_qos

__all__ = ["SecondLevelWeightsNode", "jump_params", "jump_settings", "main"]


def jump_params(settings: Any) -> list[Param]:
    """The read-only node parameters ``jump_aware.<key>`` of a :class:`JumpSettings`,
    defaulting to the scenario's (``noise_floor`` always a list: one or n values)."""
    d = settings.as_dict()
    floor = d["noise_floor"]
    return [
        Param("jump_aware.threshold", float(d["threshold"]), "CUSUM alarm level",
              read_only=True),
        Param("jump_aware.drift", float(d["drift"]), "CUSUM drift (z above it counts)",
              read_only=True),
        Param("jump_aware.z_cap", float(d["z_cap"]), "cap of z per sample", read_only=True),
        Param("jump_aware.holdoff", float(d["holdoff"]), "s without alarms after a seeding",
              read_only=True),
        Param("jump_aware.settle", float(d["settle"]), "s of z below drift that end the "
              "hold-off after a re-seeding (0: the full hold-off)", read_only=True),
        Param("jump_aware.noise_tau", float(d["noise_tau"]), "s, noise variance time constant",
              read_only=True),
        Param("jump_aware.noise_floor",
              [float(v) for v in (floor if isinstance(floor, list) else [floor])],
              "floor of the noise std, one value or one per state (state units)",
              read_only=True),
        Param("jump_aware.noise_clip", float(d["noise_clip"]), "in-control squares enter "
              "the noise variance clipped at this times it (0: unclipped)", read_only=True),
        Param("jump_aware.prune", bool(d["prune"]), "remove unused models, re-add them "
              "where the hull needs them", read_only=True),
        Param("jump_aware.prune_weight", float(d["prune_weight"]), "weight below which a "
              "model is unused", read_only=True),
        Param("jump_aware.prune_dwell", float(d["prune_dwell"]), "s a model must stay unused",
              read_only=True),
        Param("jump_aware.prune_band", float(d["prune_band"]), "fraction of the box width "
              "within which a model is left alone", read_only=True),
    ]


def jump_settings(vals: dict[str, Any]) -> Any:
    """:class:`JumpSettings` from the declared ``jump_aware.<key>`` values; ValueError
    naming the parameter (``parameter jump_aware.<key>: ...``)."""
    from ..core.jump import JumpSettings

    d = {k.split(".", 1)[1]: v for k, v in vals.items() if k.startswith("jump_aware.")}
    floor = [float(v) for v in d["noise_floor"]]
    d["noise_floor"] = floor[0] if len(floor) == 1 else tuple(floor)
    try:
        return JumpSettings(**d)
    except ValueError as exc:
        raise ValueError(f"parameter {exc}") from None


class SecondLevelWeightsNode(WithoutEventHandlers, Node):
    """The second level (eq. 3.57-3.61): weights and the combined estimate theta_s."""

    #: The node's name (before remapping), also in start-up errors of a composed process.
    NODE_NAME: ClassVar[str] = "second_level_weights"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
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
        realtime = checked("mode", lambda: is_realtime(vals))
        self.jump: Any = None  # JumpAwareScheme: the decision (module docstring)
        if getattr(parts.scheme, "settings", None) is not None:
            from ..core.jump import JumpAwareScheme

            if realtime:
                raise ValueError(f"parameter mode: scheme {parts.scheme.name!r} is jump-aware"
                                 " (jump_aware), which runs in lockstep only")
            jv = declare(self, jump_params(parts.scheme.settings))
            vals.update(jv)
            st = jump_settings(jv)
            try:
                self.jump = JumpAwareScheme(parts.scheme.name, bank, self.weights, st)
            except ValueError as exc:
                raise ValueError(f"parameter {exc}") from None
            self.theta = bank.theta0.copy()  # the models of step k (bank/models)
            self.pending: dict[int, Any] = {}  # errors that came before their models
        self.add_on_set_parameters_callback(self.on_set)
        self.dt = self.scn.control_period
        self.trace = ParameterTrace(self, self.dt)
        self.rejected = 0
        self.stale = 0
        self.skipped = 0
        self.k: int | None = None  # the last step combined
        self.theta_codec = msgs.codec(msgs.layout("theta_s", theta_s=self.p, w=self.N))
        self.models_codec = msgs.codec(msgs.layout("bank_models", theta=self.N * self.p,
                                                   prev_errors=self.N * self.n))
        self.pub = self.create_publisher(Float64MultiArray, TOPICS["theta_s"],
                                         lockstep_qos())
        self.create_subscription(Float64MultiArray, TOPICS["bank_models"],
                                 self.on_models, loop_qos(realtime), raw=True)
        if self.jump is not None:
            self.errors_layout = msgs.layout("bank_errors", errors=self.N * self.n)
            self.pub_verdict = self.create_publisher(Float64MultiArray, TOPICS["jump_verdict"],
                                                     lockstep_qos())
            self.create_subscription(Float64MultiArray, TOPICS["bank_errors"],
                                     self.on_errors, lockstep_qos(), raw=True)
        add_diagnostics(self, lambda: (
            level_of(self.rejected + self.stale > 0)[0],
            f"rejected {self.rejected}, stale {self.stale}" + self._jump_message(),
            {"mode": vals["mode"], "rejected": self.rejected, "stale": self.stale,
             "skipped": self.skipped, "step": self.k,
             "w": [round(float(v), 6) for v in self.weights.w], **self._jump_counters()}))

    def _jump_counters(self) -> dict[str, Any]:
        """The jump-aware counters for ``/diagnostics`` (none for other schemes)."""
        j = self.jump
        if j is None:
            return {}
        times = j.detection_times
        return {"detections": j.detections, "reseedings": j.reseedings, "pruned": j.pruned,
                "added": j.added, "last_detection_time": times[-1] if times else None,
                "detection_times": json.dumps(times)}

    def _jump_message(self) -> str:
        j = self.jump
        return "" if j is None else f", {j.detections} jumps detected, {j.pruned} pruned"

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
            f = self.models_codec.decode(msg)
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
        if self.jump is not None:  # theta_s waits for the verdict on the errors of step k
            self.theta = theta.copy()
            E = self.pending.pop(k, None)
            if E is not None:
                self._decide(k, E)
            return
        self._combine(k, theta)

    def on_errors(self, msg: Any) -> None:
        """Jump-aware: the errors of step k (after its models): decide, then combine."""
        try:
            f = msgs.unpack_raw(msg, self.errors_layout)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected bank errors: {exc}")
            return
        k = int(f["step"][0])
        E = f["errors"].reshape(self.N, self.n)
        if self.k is None or k > self.k:  # its models are not here yet (another topic)
            self.pending[k] = E
        elif k == self.k:
            self._decide(k, E)
        else:
            self.stale += 1

    def _decide(self, k: int, E: Any) -> None:
        """Detector and pruning on the errors of step k; the verdict to the bank; theta_s."""
        assert self.jump is not None
        before = (self.jump.detections, self.jump.pruned)
        v = self.jump.decide(E, self.weights.w, self.theta, self.dt)
        if v is None:
            self.pub_verdict.publish(msgs.pack_raw([
                ("step", [k]), ("action", [0.0]), ("mask", np.zeros(self.N)),
                ("theta", self.theta)]))
        else:
            self.jump.apply_weights(v)
            # the models as the bank re-seeds them (clipped onto the box): on this node's
            # copy of the bank, whose state estimates are not used here
            bank = self.jump.bank
            bank.theta = self.theta
            self.jump.apply_bank(v, bank.xhat[0])
            self.theta = bank.theta.copy()
            self.pub_verdict.publish(msgs.pack_raw([
                ("step", [k]), ("action", [float(v.action)]),
                ("mask", v.mask.astype(float)), ("theta", v.theta)]))
            what = "jump detected, every model re-seeded" if v.action == 1 else (
                f"models {np.flatnonzero(v.mask).tolist()} pruned and re-added")
            self.get_logger().info(f"step {k}: {what}")
        self._combine(k, self.theta)
        if (self.jump.detections, self.jump.pruned) != before:
            publish_diagnostics(self)

    def _combine(self, k: int, theta: Any) -> None:
        """theta_s of step k from the models of step k and the current weights."""
        if self.N == 1:
            th_s = theta[0].copy()
        else:
            th_s = self.weights.combine(theta, self.lower, self.upper)
        self.pub.publish(self.theta_codec.encode_flat(
            [k, *np.ravel(th_s).tolist(), *np.ravel(self.weights.w).tolist()]))


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run(SecondLevelWeightsNode, args)
