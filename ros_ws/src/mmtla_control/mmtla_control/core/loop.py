"""The in-process closed loop: plant + estimator scheme + controller, step by step.

One control period ``Tc`` (zero-order hold on the input) at tick ``k``:

1. measure ``x_k`` (plus seeded noise) and form the errors ``E_k = xhat_k - x_k``;
2. the scheme decides its parameter (``theta_s`` for MMTLA, the switched model
   for the baseline) and the controller computes ``u_k``;
3. the plant is integrated over ``[t_k, t_k + Tc]`` by RK4 with ``substeps``
   steps and ``u_k`` held, with the true parameter of the schedule
   (``continuous_control=True`` instead emulates the continuous-time loop of
   the thesis's simulations: the control law is evaluated at every RK4 stage
   with the scheme's estimate held, and the bank is integrated jointly with the
   plant from the continuous state and input, so no sampling residual enters
   the identification errors);
4. the bank is integrated over the same period with ``x_k`` and ``u_k`` held
   (or jointly with the plant, see 3), and the weights with ``E_k`` held.

This is the same sequence of step functions that the ROS nodes run, which is
why a lockstep distributed run can equal it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .bank import EstimatorBank, NonlinearEstimatorBank
from .integrate import rk4_step
from .switching import SwitchingSelector
from .weights import SecondLevelWeights

__all__ = ["Scheme", "SimResult", "ThetaSchedule", "simulate"]

FloatArray = NDArray[np.float64]
PlantF = Callable[[float, FloatArray, float, FloatArray], FloatArray]


class ThetaSchedule:
    """Piecewise-constant true parameter: ``initial``, then ``value`` from each ``t``."""

    def __init__(self, initial: ArrayLike, changes: Sequence[tuple[float, ArrayLike]] = ()) -> None:
        self.initial = np.asarray(initial, dtype=float).reshape(-1)
        ch = sorted(((float(t), np.asarray(v, dtype=float).reshape(-1)) for t, v in changes),
                    key=lambda c: c[0])
        for t, v in ch:
            if v.shape != self.initial.shape:
                raise ValueError(f"parameter change at t = {t} has {v.size} entries, "
                                 f"expected {self.initial.size}")
        self.changes = ch

    def __call__(self, t: float) -> FloatArray:
        val = self.initial
        for tc, v in self.changes:
            if t + 1e-12 >= tc:
                val = v
        return val


class Scheme:
    """An estimation scheme: a bank plus its way of producing the control parameter.

    * MMTLA: adaptive bank + :class:`SecondLevelWeights` (``theta_s``).
    * single adaptive model: adaptive bank with N = 1, no weights.
    * switching: fixed bank + :class:`SwitchingSelector`.
    """

    def __init__(self, name: str, bank: EstimatorBank | NonlinearEstimatorBank,
                 weights: SecondLevelWeights | None = None,
                 selector: SwitchingSelector | None = None, label: str | None = None) -> None:
        if weights is not None and selector is not None:
            raise ValueError("a scheme has either second-level weights or a switching selector")
        if weights is not None and weights.N != bank.N:
            raise ValueError(f"weights for {weights.N} models, bank has {bank.N}")
        if selector is not None and selector.N != bank.N:
            raise ValueError(f"selector for {selector.N} models, bank has {bank.N}")
        self.name = name
        self.label = label or name
        self.frozen_steps = 0
        #: the end of the current period once observed (s): the clock of a start-up
        #: recovery window (:mod:`.recovery_window`)
        self.t = 0.0
        self.bank = bank
        self.weights = weights
        self.selector = selector

    def reset(self, x0: ArrayLike) -> None:
        self.frozen_steps = 0
        self.t = 0.0
        self.bank.reset(x0)
        if self.weights is not None:
            self.weights.reset()
        if self.selector is not None:
            self.selector.reset()

    def observe(self, x: FloatArray, dt: float) -> FloatArray:
        """Errors at the new measurement; the selector decides here."""
        self.t += dt
        E = self.bank.errors(x)
        if self.selector is not None:
            self.selector.update(E, dt)
        return E

    def theta_control(self) -> FloatArray:
        """Parameter handed to the controller."""
        b = self.bank
        if self.selector is not None:
            return b.theta[self.selector.current].copy()
        if self.weights is not None:
            return self.weights.combine(b.theta, b.lower, b.upper)
        return b.theta[0].copy()

    def step_bank(self, x: FloatArray, u: Any, dt: float, freeze: bool = False) -> None:
        """Step the bank; ``freeze`` holds every model's parameters (anti-windup)."""
        if freeze and self.bank.adapt:
            self.bank.adapt = False
            try:
                self.bank.step(x, u, dt)
            finally:
                self.bank.adapt = True
            self.frozen_steps += 1
        else:
            self.bank.step(x, u, dt)

    def advance(self, x: FloatArray, u: Any, E: FloatArray, dt: float,
                freeze: bool = False) -> None:
        """Step bank and weights over one period."""
        self.step_bank(x, u, dt, freeze)
        if self.weights is not None:
            self.weights.step(E, dt)

    def counters(self) -> dict[str, int]:
        c = {"projection_active": self.bank.projection_count,
             "adaptation_frozen": self.frozen_steps}
        if isinstance(self.bank, NonlinearEstimatorBank):
            c["d_floor_active"] = self.bank.floor_count
        if self.selector is not None:
            c["switches"] = self.selector.switch_count
        return c


@dataclass
class SimResult:
    """Recorded signals of one run, sampled every ``record_every`` control periods."""

    scheme: str
    t: FloatArray
    x: FloatArray
    yd: FloatArray
    u: FloatArray
    theta_c: FloatArray
    theta_true: FloatArray
    theta_bank: FloatArray
    w: FloatArray | None
    selected: NDArray[np.int64] | None
    counters: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    #: Plant state at the end of the horizon (the bank has advanced to it too).
    x_final: FloatArray | None = None

    @property
    def y(self) -> FloatArray:
        return self.x[:, 0]


def simulate(
    plant: PlantF,
    x0: ArrayLike,
    scheme: Scheme,
    controller: Callable[[FloatArray, FloatArray, FloatArray], float],
    reference: Any,
    ref_order: int,
    horizon: float,
    control_period: float,
    schedule: ThetaSchedule,
    substeps: int = 1,
    noise_std: ArrayLike = 0.0,
    seed: int = 0,
    record_every: int = 1,
    continuous_control: bool = False,
) -> SimResult:
    """Run the closed loop for ``horizon`` seconds; deterministic for a given seed."""
    import time

    if not (control_period > 0 and horizon > 0 and substeps >= 1 and record_every >= 1):
        raise ValueError("need horizon > 0, control_period > 0, substeps >= 1, record_every >= 1")
    K = int(round(horizon / control_period))
    x = np.asarray(x0, dtype=float).copy()
    n = x.size
    std = np.broadcast_to(np.asarray(noise_std, dtype=float), (n,))
    rng = np.random.default_rng(seed)
    scheme.reset(x)
    times = np.arange(K) * control_period
    ref = reference.derivatives(times, ref_order).T  # (K, order+1)
    h = control_period / substeps
    h2 = 0.5 * h
    if continuous_control:
        # the reference at every RK4 stage time (half steps), exact
        ref_fine = reference.derivatives(np.arange(2 * K * substeps + 1) * h2, ref_order).T
    nrec = (K + record_every - 1) // record_every
    N, p = scheme.bank.N, scheme.bank.p
    rec_x = np.empty((nrec, n))
    rec_u = np.empty(nrec)
    rec_tc = np.empty((nrec, p))
    rec_tt = np.empty((nrec, p))
    rec_tb = np.empty((nrec, N, p))
    rec_w = np.empty((nrec, N)) if scheme.weights is not None else None
    rec_sel = np.empty(nrec, dtype=np.int64) if scheme.selector is not None else None
    noisy = bool(np.any(std > 0))
    start = time.perf_counter()
    r = 0
    for k in range(K):
        t = times[k]
        th_true = schedule(t)
        xm = x + std * rng.standard_normal(n) if noisy else x
        E = scheme.observe(xm, control_period)
        th_c = scheme.theta_control()
        u = controller(xm, th_c, ref[k])
        if k % record_every == 0:
            rec_x[r] = x
            rec_u[r] = u
            rec_tc[r] = th_c
            rec_tt[r] = th_true
            rec_tb[r] = scheme.bank.theta
            if rec_w is not None:
                rec_w[r] = scheme.weights.w  # type: ignore[union-attr]
            if rec_sel is not None:
                rec_sel[r] = scheme.selector.current  # type: ignore[union-attr]
            r += 1
        tt = t
        if continuous_control:
            bank = scheme.bank
            nb = N * n
            if hasattr(bank, "note_state"):
                bank.note_state(x)
            y = np.concatenate([x, bank.xhat.ravel(), bank.theta.ravel()])

            def joint(yy: FloatArray, idx: int) -> FloatArray:
                xs = yy[:n]
                us = controller(xs, th_c, ref_fine[idx])
                dxh, dth = bank.rhs(yy[n:n + nb].reshape(N, n), yy[n + nb:].reshape(N, p), xs, us)
                return np.concatenate([plant(idx * h2, xs, us, th_true), dxh.ravel(), dth.ravel()])

            for i in range(substeps):
                base = 2 * (k * substeps + i)
                k1 = joint(y, base)
                k2 = joint(y + 0.5 * h * k1, base + 1)
                k3 = joint(y + 0.5 * h * k2, base + 1)
                k4 = joint(y + h * k3, base + 2)
                y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            x = y[:n].copy()
            if not np.all(np.isfinite(x)):
                raise FloatingPointError(
                    f"plant state became non-finite at t = {t + control_period:.4f} s")
            bank.finish(y[n:n + nb].reshape(N, n).copy(), y[n + nb:].reshape(N, p).copy())
            if scheme.weights is not None:
                scheme.weights.step(E, control_period)
            continue
        for _ in range(substeps):
            x = rk4_step(lambda y, tt=tt: plant(tt, y, u, th_true), x, h)
            tt += h
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(
                f"plant state became non-finite at t = {t + control_period:.4f} s")
        scheme.advance(xm, u, E, control_period)
    wall = time.perf_counter() - start
    counters: dict[str, Any] = scheme.counters()
    info = getattr(controller, "info", None)
    if info is not None:
        counters.update(saturated=info.saturated, denominator_guarded=info.denominator_guarded,
                        non_finite_u=info.non_finite)
    return SimResult(scheme.name, times[::record_every], rec_x, ref[::record_every], rec_u,
                     rec_tc, rec_tt, rec_tb, rec_w, rec_sel, counters, wall, x.copy())


@dataclass
class MIMOResult:
    """Recorded signals of a MIMO run with an observer (every ``record_every`` periods)."""

    scheme: str
    t: FloatArray
    x: FloatArray  #: true plant state (n,)
    xhat: FloatArray  #: observer estimate (n,)
    y: FloatArray  #: measured outputs (m,)
    yd: FloatArray  #: reference derivatives (m, order + 1)
    u: FloatArray  #: applied command (m,)
    theta_c: FloatArray
    theta_true: FloatArray
    theta_bank: FloatArray
    w: FloatArray | None
    sigma: FloatArray  #: smallest singular value of the decoupling matrix
    counters: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)  #: seconds per component
    wall_time: float = 0.0


def simulate_mimo(
    plant: Any,
    scheme: Scheme,
    controller: Any,
    reference: Any,
    ref_order: int,
    horizon: float,
    control_period: float,
    observer: Any = None,
    observer_theta: str = "nominal",
    nominal_theta: ArrayLike | None = None,
    record_every: int = 1,
    freeze_when_saturated: bool = True,
    outputs: tuple[int, ...] | None = None,
) -> MIMOResult:
    """Digital closed loop of a MIMO plant with encoders and an observer.

    At tick ``k``: the encoders are read, the observer (EKF) corrects its
    estimate ``xhat_k``; the scheme forms its errors from ``xhat_k`` and its
    parameter; the controller computes ``u_k``; the plant holds ``u_k`` over the
    period; bank and weights advance (parameters frozen while the controller
    saturates, if asked); the observer predicts to ``k + 1`` with its model at the
    nominal parameter or at the controller's estimate (``observer_theta``).
    ``plant`` has ``reset()``, ``step(u, dt)``, ``measure()``, ``state`` and ``theta``;
    ``outputs`` picks the controlled outputs out of the measurement (all if omitted).
    Without an observer the true state is used. A controller with
    ``set_measurement`` (the offset-free one, :mod:`.offset_free`) is handed the
    controlled outputs' encoder readings before each call.
    """
    import time

    if observer_theta not in ("nominal", "estimate"):
        raise ValueError("observer_theta must be 'nominal' or 'estimate'")
    K = int(round(horizon / control_period))
    plant.reset()
    x0 = plant.state
    times, ref = _start_mimo(x0, scheme, controller, observer, reference, ref_order, K,
                             control_period)
    th_nom = None if nominal_theta is None else np.asarray(nominal_theta, dtype=float)
    n, p, N = x0.size, scheme.bank.p, scheme.bank.N
    m = ref.shape[1]
    nrec = (K + record_every - 1) // record_every
    rec = {k: np.empty((nrec,) + shp) for k, shp in (
        ("x", (n,)), ("xhat", (n,)), ("y", (m,)), ("u", (m,)), ("tc", (p,)), ("tt", (p,)),
        ("tb", (N, p)), ("sig", ()))}
    rec_w = np.empty((nrec, N)) if scheme.weights is not None else None
    tim = dict.fromkeys(("plant", "observer", "bank", "weights", "controller"), 0.0)
    feed_outputs = hasattr(controller, "set_measurement")
    clock = time.perf_counter
    start = clock()
    r = 0
    for k in range(K):
        t0 = clock()
        y = plant.measure()
        t1 = clock()
        if observer is not None:
            observer.update(y)
            xh = observer.x_view().copy()
        else:
            xh = plant.state
        t2 = clock()
        E = scheme.observe(xh, control_period)
        th_c = scheme.theta_control()
        t3 = clock()
        if feed_outputs:  # controllers with output integrators read the encoders
            controller.set_measurement(y if outputs is None else y[list(outputs)])
        u = controller(xh, th_c, ref[k])
        t4 = clock()
        if k % record_every == 0:
            rec["x"][r] = plant.state
            rec["xhat"][r] = xh
            rec["y"][r] = y if outputs is None else y[list(outputs)]
            rec["u"][r] = u
            rec["tc"][r] = th_c
            rec["tt"][r] = plant.theta
            rec["tb"][r] = scheme.bank.theta
            rec["sig"][r] = getattr(controller, "sigma_now", np.nan)
            if rec_w is not None:
                rec_w[r] = scheme.weights.w  # type: ignore[union-attr]
            r += 1
        plant.step(u, control_period)
        t5 = clock()
        freeze = freeze_when_saturated and bool(getattr(controller, "saturated_now", False))
        scheme.step_bank(xh, u, control_period, freeze)
        t6 = clock()
        if scheme.weights is not None:
            scheme.weights.step(E, control_period)
        t7 = clock()
        if observer is not None:
            th_obs = th_c if (observer_theta == "estimate" or th_nom is None) else th_nom
            observer.predict(u, th_obs, control_period)
        t8 = clock()
        tim["plant"] += (t1 - t0) + (t5 - t4)
        tim["observer"] += (t2 - t1) + (t8 - t7)
        tim["bank"] += (t3 - t2) + (t6 - t5)
        tim["weights"] += t7 - t6
        tim["controller"] += t4 - t3
    wall = clock() - start
    return MIMOResult(scheme.name, times[::record_every], rec["x"], rec["xhat"], rec["y"],
                      ref[::record_every], rec["u"], rec["tc"], rec["tt"], rec["tb"], rec_w,
                      rec["sig"], _mimo_counters(scheme, controller, observer), tim, wall)


def _start_mimo(x0: FloatArray, scheme: Scheme, controller: Any, observer: Any, reference: Any,
                ref_order: int, K: int, control_period: float
                ) -> tuple[FloatArray, FloatArray]:
    """The start of a MIMO run (this loop's and the compiled one's), after ``plant.reset()``.

    The observer is reset (its state is the first estimate, else the plant's ``x0``),
    the scheme starts at that estimate, a controller with state (the dynamic
    extension) is prepared at the scheme's first parameter. Returns the ``K``
    sample times and the reference's derivatives there, ``(K, m, ref_order + 1)``.
    """
    if observer is not None:
        observer.reset()
        x_est0 = observer.x
    else:
        x_est0 = x0
    scheme.reset(x_est0)
    if hasattr(controller, "prepare"):  # controllers with state (dynamic extension)
        controller.prepare(scheme.theta_control(), x_est0)
    times = np.arange(K) * control_period
    return times, np.moveaxis(reference.derivatives(times, ref_order), -1, 0)


def _mimo_counters(scheme: Scheme, controller: Any, observer: Any) -> dict[str, Any]:
    """The counters of a MIMO run's result: the scheme's, then the controller's and the
    observer's, as the objects hold them at the end of the run."""
    counters: dict[str, Any] = scheme.counters()
    info = getattr(controller, "info", None)
    if info is not None:
        counters.update(saturated=info.saturated, near_singular=info.near_singular,
                        non_finite_u=info.non_finite, min_sigma=info.min_sigma)
    if hasattr(controller, "low_thrust"):
        counters["low_thrust"] = controller.low_thrust
    if hasattr(controller, "integral_counters"):
        counters.update(controller.integral_counters())
    if observer is not None:
        counters["observer_rejected"] = observer.rejected
    return counters
