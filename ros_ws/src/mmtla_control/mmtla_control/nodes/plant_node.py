"""Lockstep ``plant`` node of a simulated MIMO rig (the simulator is injected).

Publishes the encoder angles on ``encoders`` (JointState, stamped with the
simulation time), the true state and parameters on ``debug/true_state``, the
voltage actually applied on ``debug/applied`` (``step, u, watchdog``) and the
simulation time on ``/clock`` (every ``clock_period`` of simulated time, like
Gazebo's ``pub_clock_frequency``: the nodes on sim time read it for their stamps and
logs, while every step message carries its own step and stamp, so a coarser clock
changes no result and saves each sim-time node a delivery per step); subscribes
``cmd``. After the ``start`` service (std_srvs/Trigger):

* ``mode: lockstep`` (default): it publishes step 0; each command of the current
  step k advances the rig one control period and publishes step k + 1.
* ``mode: realtime``: a wall-clock timer advances the rig every control period,
  holding the latest command (zero-order hold); if no command has arrived for
  longer than ``watchdog_timeout`` seconds it applies zero volts (a watchdog
  trip, counted and reported on ``/diagnostics``) until commands return. The rig
  keeps to the wall-clock grid: a tick that comes a period or more late (the plant's
  own process was stalled) integrates every period due, holding the command, and
  sends their samples at once, in order, the newest last (counted
  ``late_samples_total``; nodes in real-time mode read the newest, those in lockstep
  every one). It subscribes to ``cmd`` keep-last 1, best effort (the newest command
  wins) and counts every missed period by its cause: command late (``late_total``),
  command never come (``cmd_gaps_total``). ``publish_timing`` adds ``debug/timing``
  (``step, sent, arrived``: the ``CLOCK_MONOTONIC`` seconds of each sample's
  publication and of its command's arrival, NaN for none by the next tick), one
  message per period.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from itertools import islice
from typing import Any, ClassVar

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from .. import messages as msgs
from ..compile import compile_all
from .clock import steady_clock
from .diagnostics import add_diagnostics, level_of
from .event_handlers import WithoutEventHandlers
from .params import Param, declare
from .parts import load_scenario
from .topics import TOPICS, lockstep_qos, loop_qos, unpack_cmd

__all__ = ["PlantNode", "RealtimeStats"]


class RealtimeStats:
    """Latency from a sample's publication to its command's arrival, and missed periods.

    ``add(seconds, step, from_grid)`` records a latency and, when given, the time from
    the sample's grid point to its command's arrival (the tick's lateness and the
    latency together: what the machine's wake-up floor is compared with end to end);
    ``tick(seconds)`` how late the plant's own timer fired after its grid point (the
    loop's share of the floor). ``window`` steps per row of ``latency_p99_by_window_ms``
    (the p99 of each window of that many steps, in step order: a latency that grows over
    a run shows there); 0: no rows. ``summary(last)`` over the last ``last`` entries only, without
    the rows (cheap enough for a periodic status: the full one over 60000 latencies costs
    the plant milliseconds).
    """

    def __init__(self, keep: int = 200_000, window: int = 0) -> None:
        self.samples: deque[float] = deque(maxlen=keep)
        self.steps: deque[int] = deque(maxlen=keep)
        self.ticks: deque[float] = deque(maxlen=keep)
        self.grid: deque[float] = deque(maxlen=keep)
        self.window = int(window)
        self.periods = 0
        self.missed = 0

    def add(self, seconds: float, step: int = 0, from_grid: float | None = None) -> None:
        self.samples.append(seconds)
        self.steps.append(step)
        if from_grid is not None:
            self.grid.append(from_grid)

    def tick(self, seconds: float) -> None:
        self.ticks.append(seconds)

    def summary(self, last: int | None = None) -> dict[str, float | int | str]:
        pick = (lambda d: list(islice(reversed(d), last))) if last else list
        lat = np.asarray(pick(self.samples), dtype=float) * 1e3
        p50, p99, mx = (np.percentile(lat, [50, 99]).tolist() + [float(lat.max())]
                        if lat.size else [float("nan")] * 3)
        out: dict[str, float | int | str] = {
            "latency_p50_ms": round(p50, 4), "latency_p99_ms": round(p99, 4),
            "latency_max_ms": round(mx, 4), "commands_timed": int(lat.size),
            "periods": self.periods, "missed_periods": self.missed}
        if self.grid:
            gr = np.asarray(pick(self.grid), dtype=float) * 1e3
            g50, g99 = np.percentile(gr, [50, 99]).tolist()
            out.update({"grid_latency_p50_ms": round(g50, 4),
                        "grid_latency_p99_ms": round(g99, 4),
                        "grid_latency_max_ms": round(float(gr.max()), 4)})
        if self.ticks:
            tk = np.asarray(pick(self.ticks), dtype=float) * 1e3
            out["tick_late_p99_ms"] = round(float(np.percentile(tk, 99)), 4)
            out["tick_late_max_ms"] = round(float(tk.max()), 4)
        if self.window > 0 and lat.size and not last:
            steps = np.asarray(self.steps)
            rows = [lat[(steps >= w) & (steps < w + self.window)]
                    for w in range(int(steps.min()), int(steps.max()) + 1, self.window)]
            out["latency_p99_by_window_ms"] = ",".join(
                f"{np.percentile(r, 99):.3f}" for r in rows if r.size)
        return out


class PlantNode(WithoutEventHandlers, Node):
    """The simulated rig of the loop, lockstep or real time.

    ``make_plant(scenario, fidelity)`` returns the simulator (``trms_sim.make_plant``,
    ``heli_sim.make_plant``); each simulator package's ``plant_node.main`` builds it.
    """

    #: The node's name (before remapping), also in start-up errors of a composed process.
    NODE_NAME: ClassVar[str] = "plant"

    def __init__(self, make_plant: Callable[..., Any], **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        vals = declare(self, [
            Param("scenario", "trms_step", "MIMO scenario file or shipped name",
                  read_only=True),
            Param("fidelity", "thesis", "thesis | lab", read_only=True),
            Param("horizon_steps", -1, "steps to run (-1: the scenario's horizon)",
                  read_only=True, low=-1, high=10**9),
            Param("mode", "lockstep", "lockstep | realtime", read_only=True),
            Param("watchdog_timeout", 0.05, "realtime: zero volts after this long "
                  "without a command (s)", low=1e-4, high=10.0),
            Param("clock_period", 0.01, "seconds of simulated time between two "
                  "/clock messages, rounded to whole control periods (at least one;"
                  " 0: every step)", read_only=True, low=0.0, high=3600.0),
            Param("stats_warmup", 1.0, "realtime: seconds at the start left out of "
                  "the latency and missed-period statistics", read_only=True,
                  low=0.0, high=3600.0),
            Param("stats_window", 60.0, "realtime: seconds per row of the p99 latency "
                  "by window in the summary", read_only=True, low=0.0, high=3600.0),
            Param("publish_timing", False, "realtime: publish debug/timing (step, sent,"
                  " arrived) every period", read_only=True),
        ])
        if vals["mode"] not in ("lockstep", "realtime"):
            raise ValueError(f"parameter mode: expected 'lockstep' or 'realtime', "
                             f"got {vals['mode']!r}")
        self.realtime = vals["mode"] == "realtime"
        self.watchdog = float(vals["watchdog_timeout"])
        self.trips = 0
        self.tripped = False
        self.trip_gap = float("nan")  # at the last trip (s): no command for this long
        self.trip_tick_late = float("nan")  # and how late that tick was (s)
        self.last_u = None
        self.last_cmd_time = None
        self.timer = None
        # realtime accounting: sample stamp -> command arrival, missed periods
        self.sent_at: dict[int, float] = {}
        self.last_cmd_step = -1
        self.t0 = 0.0  # the wall-clock time of step 0's grid point
        # whole-run accounting of the missed periods by cause (the statistics leave
        # out the warm-up): sample late (the plant's tick), command late, never come
        # (a gap in the steps of the commands received)
        self.totals = {"periods_total": 0, "missed_total": 0, "late_samples_total": 0,
                       "late_total": 0, "cmd_gaps_total": 0}
        self.u_max_abs = 0.0
        self.timing = bool(vals["publish_timing"])
        self.timing_sent: dict[int, float] = {}
        self.timing_arrived: dict[int, float] = {}
        # lockstep accounting: wall time from the start service to the horizon
        self.started_at: float | None = None
        self.lockstep_rate = float("nan")
        self.scn = load_scenario(vals["scenario"])
        self.plant = make_plant(self.scn, vals["fidelity"])
        compile_all((self.scn.plant,))  # compiled kernels loaded before the start
        self.joints = self.scn.spec.joints
        self.enc = msgs.JointStateCodec(self.joints)  # encoders, serialized
        self.applied_codec = msgs.codec(msgs.layout("applied", u=len(self.scn.outputs)))
        self.true_codec = msgs.codec(msgs.layout(
            "true_state", x=int(np.size(self.plant.state)), theta=int(np.size(self.plant.theta))))
        self.dt = self.scn.control_period
        self.latency = RealtimeStats(window=int(round(float(vals["stats_window"]) / self.dt)))
        self.warmup_steps = int(round(float(vals["stats_warmup"]) / self.dt))
        self.clock_every = max(1, int(round(float(vals["clock_period"]) / self.dt)))
        K = int(vals["horizon_steps"])
        self.K = K if K >= 0 else int(round(self.scn.horizon / self.dt))
        self.k = -1
        self.m = len(self.scn.outputs)
        self.rejected = 0
        q = lockstep_qos()
        self.pub_enc = self.create_publisher(JointState, TOPICS["encoders"], q)
        self.pub_true = self.create_publisher(Float64MultiArray, TOPICS["true_state"], q)
        self.pub_applied = self.create_publisher(Float64MultiArray, "debug/applied", q)
        # reliable, keep-last 1000 like the step topics, so a recorder that lags
        # loses no tick (rclpy's time sources read it best effort, depth 1)
        self.pub_clock = self.create_publisher(Clock, "/clock", q)
        if self.realtime and self.timing:
            self.pub_timing = self.create_publisher(Float64MultiArray, "debug/timing", q)
        self.sub_cmd = self.create_subscription(Float64MultiArray, TOPICS["cmd"],
                                                self.on_cmd, loop_qos(self.realtime),
                                                raw=True)
        # in-process hand-off (``plant_loop`` in real time): called with the newest
        # sample's bytes before they are published
        self.handoff: Callable[[bytes], None] | None = None
        self.create_service(Trigger, "start", self.on_start)
        add_diagnostics(self, lambda: (
            level_of(self.rejected > 0 or self.trips > 0)[0],
            f"step {self.k} of {self.K}, rejected commands {self.rejected}, "
            f"watchdog trips {self.trips}" + (" (zero volts now)" if self.tripped else ""),
            {"step": self.k, "horizon_steps": self.K, "rejected": self.rejected,
             "watchdog_trips": self.trips, "watchdog_active": self.tripped,
             **({**self.realtime_summary(last=1000),
                 "watchdog_last_gap_ms": round(self.trip_gap * 1e3, 3),
                 "watchdog_last_tick_late_ms": round(self.trip_tick_late * 1e3, 3)}
                if self.realtime
                else {"lockstep_steps_per_s": round(self.lockstep_rate, 1)})}),
            # in lockstep stamped with the simulation time, as the loop nodes stamp theirs
            stamp=None if self.realtime else lambda: msgs.stamp_of(max(self.k, 0) * self.dt))

    def realtime_summary(self, last: int | None = None) -> dict[str, Any]:
        """The statistics (over the ``last`` latencies only, if given), the whole-run
        accounting and the largest command applied."""
        # missed periods after the newest command received: not (yet) a gap
        pending = max(0, self.k - 1 - self.last_cmd_step) if self.k > 0 else 0
        return {**self.latency.summary(last), **self.totals, "cmd_pending": pending,
                "u_max_abs": round(self.u_max_abs, 6)}

    def publish_step(self, debug: bool = True) -> None:
        """The sample of step k first (it starts the loop's step), then the
        debug topics and the clock, which no loop node waits for (``debug`` False:
        the sample only, for one a late tick sends behind the newest). In real time with
        a hand-off (``plant_loop``) the newest sample goes to the EKF by a call before its
        publication, so its command has come back when this returns."""
        t = self.k * self.dt
        raw = self.enc.encode(self.plant.measure(), t)
        if not self.realtime:
            self.pub_enc.publish(raw)
        else:
            self.sent_at[self.k] = time.monotonic()
            while len(self.sent_at) > 1000:  # commands that never came
                del self.sent_at[next(iter(self.sent_at))]
            if self.timing:
                self.timing_sent[self.k] = self.sent_at[self.k]
            if debug and self.handoff is not None:
                self.handoff(raw)  # the newest sample, to the EKF of this process
            self.pub_enc.publish(raw)
        if not debug:
            return
        self.pub_true.publish(self.true_codec.encode_flat(
            [self.k, *self.plant.state.ravel().tolist(),
             *np.ravel(self.plant.theta).tolist()]))
        if self.k % self.clock_every == 0:
            self.pub_clock.publish(msgs.clock_raw(t))  # serialized, as rclpy would

    def on_start(self, request: Any, response: Any) -> Any:
        if self.k >= 0:
            response.success = False
            response.message = "already running"
            return response
        self.plant.reset()
        self.k = 0
        self.started_at = time.monotonic()
        self.publish_step()
        if self.realtime:
            self.last_cmd_time = time.monotonic()
            self.t0 = time.monotonic()
            self.timer = self.create_timer(self.dt, self.on_tick, clock=steady_clock())
        response.success = True
        response.message = f"running {self.K} steps"
        return response

    def on_tick(self) -> None:
        """Realtime: advance to the grid step due now (one period, or every period
        missed by a late tick) with the held command or zero volts; send the newest
        sample."""
        if self.k >= self.K:
            if self.timer is not None:
                self.timer.cancel()
                self.timer = None
                self.get_logger().info("realtime summary: " + " ".join(
                    f"{k}={v}" for k, v in self.realtime_summary().items()))
            return
        now = time.monotonic()
        # the grid step due now (a tick up to a tenth of a period early is that step's);
        # none when the last tick, late by most of a period, already closed this one
        # (advancing anyway would put the rig a period ahead of the wall-clock grid)
        due = min(int((now - self.t0) / self.dt + 0.1), self.K)
        if due <= self.k:
            return
        if due - 1 >= self.warmup_steps:
            self.latency.tick(max(0.0, now - (self.t0 + due * self.dt)))
        # the watchdog: no command for longer than its timeout (counted from the
        # start before the first one); before the first command there is nothing
        # to hold, so zero volts, not yet a trip
        stale = (self.last_cmd_time is None or now - self.last_cmd_time > self.watchdog)
        if stale and not self.tripped:
            self.trips += 1
            # what the plant measured at the trip, on its own clock: how long no command
            # had come, and how late this tick was against the grid time of the period it
            # closes first (a tick on time trips within timeout + one period of the last
            # command; a late one, by as much later: the machine's, not the watchdog's)
            gap = float("nan") if self.last_cmd_time is None else now - self.last_cmd_time
            self.trip_gap = gap
            self.trip_tick_late = now - (self.t0 + (self.k + 1) * self.dt)
            self.get_logger().warn(
                f"watchdog: no command for {gap:.4f} s (timeout {self.watchdog:g} s; this "
                f"tick {self.trip_tick_late * 1e3:.1f} ms late), applying zero volts")
        self.tripped = stale
        u = np.zeros(self.m) if stale or self.last_u is None else self.last_u
        first = self.k
        while self.k < due:
            self._close_period(self.k, late_sample=self.k > first)
            self.plant.step(u, self.dt)
            self.k += 1
            if self.k < due:  # a sample already due a period ago: out at once, in order
                self.publish_step(debug=False)
                self._publish_applied(u, stale)
        self.publish_step()  # the newest sample goes out first
        self._publish_applied(u, stale)

    def _publish_applied(self, u: Any, watchdog: bool) -> None:
        """``debug/applied`` of the step just integrated: its voltage, watchdog 1 / 0."""
        self.pub_applied.publish(self.applied_codec.encode_flat(
            [self.k - 1, *np.ravel(u).tolist(), 1.0 if watchdog else 0.0]))

    def _close_period(self, k: int, late_sample: bool) -> None:
        """Realtime: the period of step k ends; its command had to arrive within it
        (``late_sample``: its sample went out only at the end of it, with a late tick)."""
        missed = self.last_cmd_step < k
        self.totals["periods_total"] += 1
        self.totals["missed_total"] += int(missed)
        self.totals["late_samples_total"] += int(late_sample)
        if k >= self.warmup_steps:
            self.latency.periods += 1
            self.latency.missed += int(missed)
        if self.timing:
            self.pub_timing.publish(msgs.pack_raw([
                ("step", [k]), ("sent", [self.timing_sent.pop(k, float("nan"))]),
                ("arrived", [self.timing_arrived.pop(k, float("nan"))])]))

    def on_cmd(self, msg: Any) -> None:
        f = unpack_cmd(self, msg, self.m)
        if f is None:
            return
        if self.realtime:
            now = time.monotonic()
            step = int(f["step"][0])
            sent = self.sent_at.pop(step, None)
            if sent is not None and step >= self.warmup_steps:  # from the sample's
                self.latency.add(now - sent, step,  # publication, and from its grid point
                                 now - (self.t0 + step * self.dt))
            if sent is not None and step < self.k:
                self.totals["late_total"] += 1  # its period ended without it
            elif self.timing:
                self.timing_arrived[step] = now
            if step < self.last_cmd_step:  # out of order: keep the newer command
                self.rejected += 1
                return
            # commands never received: the controller skipped their step, or they were
            # superseded in this reader (keep-last 1) or lost on the way
            self.totals["cmd_gaps_total"] += max(0, step - self.last_cmd_step - 1)
            self.u_max_abs = max(self.u_max_abs, *map(abs, f["u"].tolist()))
            self.last_cmd_step = step
            self.last_u = f["u"].copy()
            self.last_cmd_time = now
            return
        if int(f["step"][0]) != self.k or self.k >= self.K:
            self.rejected += 1
            return
        self.plant.step(f["u"], self.dt)
        self.k += 1
        if self.k < self.K:
            self.publish_step()  # the next sample goes out first
        self._publish_applied(f["u"], False)
        if self.k >= self.K and self.started_at is not None:
            wall = time.monotonic() - self.started_at
            self.lockstep_rate = self.K / wall if wall > 0 else float("nan")
            self.get_logger().info(f"lockstep: {self.K} steps in {wall:.3f} s wall "
                                   f"({self.lockstep_rate:.1f} steps/s)")
