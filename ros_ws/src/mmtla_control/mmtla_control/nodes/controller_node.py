"""``controller`` node: reference and feedback-linearizing control.

Subscribes ``state_estimate`` and ``theta_s``; when both of step k have arrived
it publishes ``cmd`` (``step:1, u:m, saturated:1``) and ``reference``
(``step:1, yd:m*(order+1)``). Gains per output are tunable parameters, checked
Hurwitz by the on-set callback; a rejected value leaves the controller unchanged.

Reference: ``reference.<output>.type`` (read-only; a params file may choose another
type at start-up) and ``reference.<output>.<field>`` for the fields of that type
(``core.reference``; defaults from the scenario), checked by ``make_reference`` (finite,
period and filter bandwidth > 0). The fields are tunable: a new value takes effect at
the next control step, the reference being evaluated with the new settings on the same
time axis (a new step value is a new step; a changed amplitude of a smoothed square
moves y_d at once, as a step does). The reference actually used is published on
``reference`` every step and is what the scorer reads from the bag.

Degraded mode: if the state estimate of step k is there but its combined estimate
has not come within ``estimate_timeout`` seconds (the bank or the weights node died
or is restarting), the controller holds the last combined estimate it had and goes
on, WARN on ``/diagnostics`` with the step it holds since; while degraded it waits
only a few milliseconds per step (until fresh estimates are seen again, even a step
late), and it leaves the mode at the first step whose fresh estimate arrives in time.
The wait is a one-shot timer armed only while an estimate waits for its combined
estimate (usually the combined estimate is there first), so the controller wakes only
for messages in normal operation.

Real time (``mode: realtime``): the newest state estimate wins and is never made to wait.
It is computed at once with the newest combined estimate there is (an older step's when
that of its own step has not come: counted in ``theta_behind``); an estimate older than
the last one computed is ``stale``, estimates never seen (superseded while the node was
late, or lost) are counted in ``skipped``. Degraded mode there means the newest combined
estimate is older than ``estimate_timeout`` seconds (WARN, as above), and ends when a
fresh one comes. Not even the first estimate waits: until a combined estimate comes the
controller uses that of step 0, the scheme's initial models combined with its initial
weights, as the second level publishes it (a switching scheme's first estimate waits).
Composed with the EKF in one process (``ekf_controller``), a real-time controller takes
each estimate from the EKF by a call instead of the topic (``handoff`` true on
``/diagnostics``); composed with the plant as well (``plant_loop``), it hands each
command to the plant by a call before publishing it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from .. import messages as msgs
from ..core.lyapunov import hurwitz_poly_check
from ..core.reference import (
    REFERENCE_TYPES,
    MultiReference,
    ReferenceSpecError,
    make_reference,
    reference_fields,
    reference_spec,
)
from .clock import steady_clock
from .diagnostics import add_diagnostics, level_of
from .event_handlers import WithoutEventHandlers
from .parameter_trace import ParameterTrace
from .params import MODE, Param, add_tunables, checked, declare, is_realtime, positive_float
from .parts import load_parts
from .spin import run
from .topics import TOPICS, lockstep_qos, loop_qos

__all__ = ["ControllerNode", "main"]


class ControllerNode(WithoutEventHandlers, Node):
    """Reference and feedback-linearizing control of the loop, with degraded mode."""

    #: The node's name (before remapping), also in start-up errors of a composed process.
    NODE_NAME: ClassVar[str] = "controller"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self.scn, parts = load_parts(self)
        self.ctl = parts.controller
        self.reference = self._declare_reference(parts.reference)
        self.order = parts.order
        self.n, self.p, self.m = parts.model.n, parts.model.p, parts.model.m
        self.N = parts.scheme.bank.N
        self.dt = self.scn.control_period
        self.est_codec = msgs.codec(msgs.layout("state_estimate", xhat=self.n))
        self.theta_codec = msgs.codec(msgs.layout("theta_s", theta_s=self.p, w=self.N))
        self.cmd_codec = msgs.codec(msgs.layout("cmd", u=self.m))
        self.ref_codec = msgs.codec(msgs.layout("reference", yd=int(np.size(
            self.reference.derivatives(0.0, self.order)))))
        table = [Param(f"gains_{o}", [float(v) for v in c],
                       f"virtual-input gains of {o} [c on e, e', ...]; Hurwitz")
                 for o, c in zip(self.scn.outputs, self.ctl.c)]
        table.append(MODE)
        table.append(Param("estimate_timeout", 1.0, "seconds to wait for the "
                           "combined estimate of a step before holding the last one "
                           "(degraded mode)", low=1e-3, high=60.0))
        # the limits and guards the controller applies (tunable, > 0)
        self.limits = {"sigma_min": "sigma_min"}
        if hasattr(self.ctl, "v_max"):  # helicopter: motor voltage, low-thrust guard
            self.limits.update(v_max="v_max", z1_min="z1_min")
        else:
            self.limits["u_limit"] = "u_limit"
        for name, attr in self.limits.items():
            table.append(Param(name, float(getattr(self.ctl, attr)),
                               f"controller {name.replace('_', ' ')} (> 0)",
                               low=1e-9, high=1e6))
        vals = declare(self, table)
        self.realtime = checked("mode", lambda: is_realtime(vals))
        for name, attr in self.limits.items():
            setattr(self.ctl, attr, checked(name, lambda n=name: positive_float(
                vals[n], n)))
        add_tunables(self, {
            "estimate_timeout": self._positive("estimate_timeout", self,
                                               "estimate_timeout"),
            **{name: self._positive(name, self.ctl, attr)
               for name, attr in self.limits.items()}})
        self.estimate_timeout = float(vals["estimate_timeout"])
        self.degraded = False
        self.stream_back = False
        self.degraded_steps = 0
        self.held_from = -1  # step whose combined estimate is being held
        self.last_theta: Any = None
        self.next_k = 0
        self.ctl.c = [self._gains(f"gains_{o}", vals[f"gains_{o}"], c.size)
                      for o, c in zip(self.scn.outputs, self.ctl.c)]
        self.add_on_set_parameters_callback(self.on_set)
        self.trace = ParameterTrace(self, self.dt)
        self.pending: dict[int, dict[str, Any]] = {}
        self.rejected = 0
        self.prepared = False
        # real time: the newest combined estimate (its step and arrival), the first
        # estimate while no combined estimate has come, and the skips
        self.theta_k = -1
        self.theta_at = 0.0
        self.first: tuple[int, Any] | None = None
        # ... and the combined estimate of step 0 the second level will publish (the
        # initial models combined with the initial weights), so that not even the first
        # step waits for two more hops (a switching scheme has none: it waits)
        self.initial_theta = (parts.scheme.theta_control() if self.realtime
                              and parts.scheme.selector is None else None)
        self.stale = self.skipped = self.theta_behind = 0
        self.handoff = False  # estimates handed over in the process (ekf_controller)
        # commands handed to the plant in the process (plant_loop): called with each
        # command's bytes before they are published
        self.cmd_handoff: Callable[[bytes], None] | None = None
        q = lockstep_qos()
        self.pub_cmd = self.create_publisher(Float64MultiArray, TOPICS["cmd"], q)
        self.pub_ref = self.create_publisher(Float64MultiArray, TOPICS["reference"], q)
        sub_q = loop_qos(self.realtime)
        self.sub_estimate = self.create_subscription(
            Float64MultiArray, TOPICS["state_estimate"], self.on_estimate, sub_q, raw=True)
        self.create_subscription(Float64MultiArray, TOPICS["theta_s"], self.on_theta,
                                 sub_q, raw=True)
        add_diagnostics(self, self.diagnose)
        # one-shot: armed only while the estimate of the next step waits for its
        # combined estimate (no periodic wake-ups on the sample-to-command path)
        self.watch_timer = self.create_timer(self.estimate_timeout, self._watch,
                                             clock=steady_clock())
        self.watch_timer.cancel()
        self.watch_armed = False

    def diagnose(self) -> tuple[int, str, dict[str, Any]]:
        info = self.ctl.info
        level, word = level_of(self.rejected > 0 or info.near_singular > 0
                               or info.saturated > 0 or self.degraded,
                               info.non_finite > 0)
        why = (f"{word}: saturated {info.saturated}, near-singular {info.near_singular}"
               f" (min sigma {info.min_sigma:.3g}), non-finite {info.non_finite}, "
               f"rejected messages {self.rejected}")
        if self.degraded:
            why = (f"degraded: no fresh combined estimate, holding the one of step "
                   f"{self.held_from} ({self.degraded_steps} steps so far); " + why)
        rt = ({"stale": self.stale, "skipped": self.skipped,
               "theta_behind": self.theta_behind, "handoff": self.handoff}
              if self.realtime else {})
        return level, why, {"mode": "realtime" if self.realtime else "lockstep", **rt,
                            "saturated": info.saturated,
                            "near_singular": info.near_singular,
                            "min_sigma": info.min_sigma, "non_finite": info.non_finite,
                            "rejected": self.rejected, "degraded": self.degraded,
                            "degraded_steps": self.degraded_steps,
                            "held_from": self.held_from}

    def _declare_reference(self, scenario: MultiReference) -> MultiReference:
        """Declare ``reference.<output>.*`` (scenario defaults); the checked result."""
        specs = [reference_spec(r) for r in scenario.refs]
        kinds = declare(self, [Param(
            f"reference.{o}.type", sp["type"], f"reference type of {o}: one of "
            f"{sorted(REFERENCE_TYPES)} (fields: reference.{o}.<field>)",
            read_only=True) for o, sp in zip(self.scn.outputs, specs)])
        table, self.ref_fields = [], {}
        for o, sp in zip(self.scn.outputs, specs):
            kind = kinds[f"reference.{o}.type"]
            fields = checked(f"reference.{o}.type", lambda k=kind: reference_fields(k))
            self.ref_fields[o] = (kind, list(fields))
            for name, default in fields.items():
                v = sp[name] if kind == sp["type"] else default
                table.append(Param(f"reference.{o}.{name}",
                                   float("nan") if v is None else float(v),
                                   f"{kind} reference of {o}: {name} (SI units, rad, "
                                   "s, rad/s; tunable)"))
        vals = declare(self, table)
        self.ref_values = {o: {name: vals[f"reference.{o}.{name}"] for name in names}
                           for o, (_, names) in self.ref_fields.items()}
        for (o, (kind, names)), sp in zip(self.ref_fields.items(), specs):
            for name in names:  # a type other than the scenario's: fields given?
                v = self.ref_values[o][name]
                if kind != sp["type"] and isinstance(v, float) and math.isnan(v):
                    raise ValueError(
                        f"parameter reference.{o}.{name}: needed by reference.{o}.type"
                        f" = {kind} (it has no default)")
        return MultiReference(tuple(self._reference_of(o, {}, "parameter ")
                                    for o in self.scn.outputs))

    def _reference_of(self, out: str, changes: dict[str, Any], lead: str = "") -> Any:
        """The reference of ``out`` with ``changes`` applied; ValueError naming the
        parameter (``reference.<out>.<field>``) and the reason if it is invalid."""
        kind, _ = self.ref_fields[out]
        try:
            return make_reference({"type": kind, **self.ref_values[out], **changes})
        except ReferenceSpecError as exc:
            where = f"reference.{out}" + (f".{exc.field}" if exc.field else "")
            raise ValueError(f"{lead}{where}: {exc}") from None

    def on_set(self, params: list[Any]) -> Any:
        new = list(self.ctl.c)
        ref_changes: dict[str, dict[str, Any]] = {}
        for prm in params:
            if prm.name.startswith("reference."):
                out, _, field = prm.name[len("reference."):].rpartition(".")
                if out not in self.ref_fields or field == "type":
                    continue  # read-only type: refused by rclpy itself
                ref_changes.setdefault(out, {})[field] = prm.value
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
        refs = list(self.reference.refs)
        for out, changes in ref_changes.items():
            try:
                refs[self.scn.outputs.index(out)] = self._reference_of(out, changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        # all checked: everything takes effect at the next control step
        for out, changes in ref_changes.items():
            self.ref_values[out].update(changes)
        self.reference = MultiReference(tuple(refs))
        self.ctl.c = new
        return SetParametersResult(successful=True)

    @staticmethod
    def _positive(name: str, obj: Any, attr: str) -> Any:
        """The check of a tunable number > 0 (a limit, the estimate timeout):
        ``obj.attr`` takes it at the next step."""
        def check(v: Any) -> Any:
            x = positive_float(v, name)
            return lambda: setattr(obj, attr, x)

        return check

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
            f = self.est_codec.decode(msg)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected state estimate: {exc}")
            return
        k = int(f["step"][0])
        if self.realtime:
            self._latest_estimate(k, f["xhat"].copy())
            return
        if k < self.next_k:
            return  # already computed (held estimate); nothing to do
        slot = self._slot(k)
        slot["x"] = f["xhat"].copy()
        slot["t"] = time.monotonic()
        self._try(k)
        self._arm()

    def on_theta(self, msg: Any) -> None:
        try:
            f = self.theta_codec.decode(msg)
        except msgs.MessageError as exc:
            self.rejected += 1
            self.get_logger().warn(f"rejected theta_s: {exc}")
            return
        k = int(f["step"][0])
        if self.realtime:
            self._latest_theta(k, f["theta_s"].copy())
            return
        if k < self.next_k:  # late: that step was computed with the held estimate
            if self.degraded and k >= self.next_k - 2:
                # the stream is back, one step behind: hold the freshest estimate
                # and wait for the next step's as in normal operation
                self.last_theta = f["theta_s"].copy()
                self.stream_back = True
            return
        self._slot(k)["theta"] = f["theta_s"].copy()
        self._try(k)
        self._arm()

    def _try(self, k: int) -> None:
        s = self.pending.get(k, {})
        if k != self.next_k or "x" not in s or "theta" not in s:
            return
        if self.degraded:
            self.get_logger().info(f"fresh combined estimates again at step {k}: "
                                   f"left degraded mode after {self.degraded_steps} "
                                   "steps")
            self.degraded = False
            self.stream_back = False
        self._compute(k, s["x"], s["theta"])

    def _waiting(self) -> float | None:
        """Seconds left before the next step holds the last combined estimate
        (<= 0: now), or None when it is not waiting for one."""
        s = self.pending.get(self.next_k)
        if s is None or "x" not in s or "theta" in s or self.last_theta is None:
            return None
        wait = 0.005 if self.degraded and not self.stream_back else self.estimate_timeout
        return wait - (time.monotonic() - s["t"])

    def _arm(self) -> None:
        """Arm the one-shot watch for the step that waits, or cancel it."""
        left = self._waiting()
        if left is None:
            if self.watch_armed:
                self.watch_timer.cancel()
                self.watch_armed = False
            return
        if not self.watch_armed:
            self.watch_timer.timer_period_ns = max(int(left * 1e9), 100_000)
            self.watch_timer.reset()
            self.watch_armed = True

    def _watch(self) -> None:
        """Degraded mode: hold the last combined estimate when none comes in time."""
        self.watch_timer.cancel()
        self.watch_armed = False
        left = self._waiting()
        if left is None:
            return
        if left > 0:  # fired early (the wait was armed for another estimate)
            self._arm()
            return
        s = self.pending[self.next_k]
        if not self.degraded:
            self.degraded = True
            self.held_from = self.next_k - 1
            self.get_logger().warn(
                f"no combined estimate for step {self.next_k} within "
                f"{self.estimate_timeout:g} s: holding the one of step "
                f"{self.held_from} (degraded mode)")
        self.degraded_steps += 1
        self._compute(self.next_k, s["x"], self.last_theta)
        self._arm()

    def _latest_estimate(self, k: int, x: Any) -> None:
        """Real time: compute the newest estimate at once (see the module's text)."""
        if k < self.next_k or (self.first is not None and k <= self.first[0]):
            self.stale += 1
            return
        self.skipped += k - self.next_k  # never seen, or superseded while waiting
        self.next_k = k
        if self.last_theta is None and self.initial_theta is not None:
            self.theta_k, self.theta_at, self.last_theta = 0, time.monotonic(), \
                self.initial_theta
        if self.last_theta is None:
            self.first = (k, x)  # waits for the first combined estimate
            return
        if self.theta_k < k:
            self.theta_behind += 1
        old = time.monotonic() - self.theta_at > self.estimate_timeout
        if old and not self.degraded:
            self.degraded = True
            self.held_from = self.theta_k
            self.get_logger().warn(
                f"no combined estimate for {self.estimate_timeout:g} s: holding the one "
                f"of step {self.held_from} (degraded mode)")
        elif not old and self.degraded:
            self.get_logger().info(f"fresh combined estimates again at step {k}: left "
                                   f"degraded mode after {self.degraded_steps} steps")
            self.degraded = False
        self.degraded_steps += int(self.degraded)
        self._command(k, x, self.last_theta)

    def _latest_theta(self, k: int, theta: Any) -> None:
        """Real time: keep the newest combined estimate; the first one starts the loop."""
        if k <= self.theta_k:
            self.stale += 1
            return
        self.theta_k, self.theta_at, self.last_theta = k, time.monotonic(), theta
        if self.first is not None:
            (j, x), self.first = self.first, None
            self.theta_behind += int(k < j)
            self._command(j, x, theta)

    def _compute(self, k: int, x: Any, theta: Any) -> None:
        for j in [j for j in self.pending if j <= k]:
            del self.pending[j]
        self._command(k, x, theta)
        if self.next_k in self.pending:  # its estimate may already be here
            self._try(self.next_k)

    def _command(self, k: int, x: Any, theta: Any) -> None:
        """The control step k: reference, control law, ``cmd`` and ``reference``."""
        self.trace.step(k)
        self.next_k = k + 1
        if not self.prepared and hasattr(self.ctl, "prepare"):
            self.ctl.prepare(theta, x)
        self.prepared = True
        self.last_theta = theta
        yd = self.reference.derivatives(k * self.dt, self.order)
        u = self.ctl(x, theta, yd)
        sat = 1.0 if getattr(self.ctl, "saturated_now", False) else 0.0
        raw = self.cmd_codec.encode_flat([k, *np.ravel(u).tolist(), sat])
        if self.cmd_handoff is not None:
            self.cmd_handoff(raw)  # to the plant of this process (plant_loop)
        self.pub_cmd.publish(raw)
        self.pub_ref.publish(self.ref_codec.encode_flat([k, *np.ravel(yd).tolist()]))


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run(ControllerNode, args)
