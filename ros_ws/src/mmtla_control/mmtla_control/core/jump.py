"""Jump-aware MMTLA: detect an abrupt parameter change, re-seed the bank, prune models.

The thesis's future work (Section 7.2): models whose contribution stays below a
threshold are removed and new models are added online. This module adds that to
MMTLA as a scheme option, without touching the thesis-exact law.

Why it is needed
----------------
Theorem 3.2 keeps the true parameter ``theta`` in the convex hull ``K(t)`` of the
first-level models *if it was in* ``K(t0)``; the constant-weight argument
(eq. 3.46-3.48) further needs ``sum_j w_j e_j(t0) = 0``. Both are statements about
one constant ``theta``. When ``theta`` jumps at ``t_J`` the models have already
adapted towards the old value (their hull has collapsed onto it), the new value
lies outside ``K(t_J)`` and no convex weights satisfy ``E(t) w = 0`` (eq. 3.48):
the second level has lost its premise, and ``theta_s`` can only follow the slow
first-level adaptation.

The law
-------
At each control period, with identification errors ``E = [e_1 ... e_N]`` (eq. 3.41)
and weights ``w``:

1. **Detector.** The error of the second-level model ``s = E w`` (n,) is the
   quantity the weight law drives to zero (eq. 3.48, 3.57); it stays near the noise
   level while the premise holds and grows when it is lost. With a running
   per-state noise variance ``v_i`` (exponential average of ``s_i^2`` over
   ``noise_tau`` seconds, learned during the hold-off after each seeding and
   afterwards only from in-control samples, ``z < drift``, each state's square
   clipped at ``noise_clip`` times ``v_i + floor_i^2`` if that is set) and a floor
   ``noise_floor`` (state units), the normalized statistic
   ``z = mean_i s_i^2 / (v_i + floor_i^2)`` drives a one-sided CUSUM
   ``g <- max(0, g + dt (min(z, z_cap) - drift))``; an alarm is ``g > threshold``.
   After each seeding (the start of the run included) the detector holds off for
   ``holdoff`` seconds: the weights are converging then, and ``s`` is large by
   design. After a re-seeding the hold-off ends early, once ``z`` has stayed below
   ``drift`` for ``settle`` seconds (the weights have converged): a second jump soon
   after the first is then detected, not learned as noise by the rest of the
   hold-off. The hold-off at the start of the run, which learns the noise from zero,
   and one after an alarm that came within ``holdoff`` seconds of the previous
   seeding (the bank had not settled) always last ``holdoff`` seconds.
2. **Re-seeding** on an alarm, at ``t_r``: every model restarts at the initial
   placement (``theta_j(t_r) = theta_j(t0)``, a placement that spans the box) with
   zero state error (``xhat_j(t_r) = x(t_r)``), and the weights restart at ``w0``
   (:meth:`SecondLevelWeights.reseed`, on the simplex). Then ``E(t_r) = 0``, so
   ``sum_j w_j e_j(t_r) = 0`` for any ``w``, and any ``theta`` of the box lies in
   ``K(t_r)``: both premises hold again, Theorem 3.2 applies from ``t_r`` on, and
   the Lyapunov function of the second level (eq. 3.55) restarts from a finite
   value and is non-increasing (eq. 3.58) until the next change of ``theta``.
   The first-level Lyapunov argument (``V_j = e_j^T P e_j + thetatilde_j^T
   Gamma^-1 thetatilde_j``) restarts the same way: the reset is a jump of the state
   to a bounded value, after which ``V_j`` is again non-increasing. A false alarm
   therefore costs a transient (the one of the start of the run), never stability.
3. **Pruning and re-adding.** A model whose weight stays below ``prune_weight`` for
   ``prune_dwell`` seconds (outside a hold-off) contributes nothing (the thesis's
   observation in 7.2): its weight is set to zero and the others renormalized
   (:meth:`SecondLevelWeights.drop`), and it is added back where the hull needs
   it: at the point of the initial placement farthest from the convex hull of the
   models kept (its own initial point if the kept hull already covers the whole
   placement), with zero state error, unless it is already within ``prune_band``
   of that point (then moving it would only reset its state error, which breaks
   the superposition the weights rely on for nothing). The bank keeps N models (fixed array
   sizes, as every topic layout needs), so each removal is paired with one
   addition. Since the dropped weight is below ``prune_weight``, ``theta_s`` moves
   by at most ``prune_weight`` times the model's distance from it; the re-added
   model has weight zero, so ``sum_j w_j e_j = 0`` is unchanged at that instant.
   A model kept far out in the box lets the second level follow a later jump
   within the hull, without waiting for the detector.

Counters: ``detections``, ``reseedings``, ``pruned``, ``added`` and the times of the
detections (``detection_times``, s).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import placement
from .bank import EstimatorBank, NonlinearEstimatorBank
from .loop import Scheme
from .weights import SecondLevelWeights

__all__ = ["PRUNE", "RESEED", "JumpAwareScheme", "JumpDetector", "JumpSettings",
           "JumpVerdict"]

FloatArray = NDArray[np.float64]

#: :attr:`JumpVerdict.action`: every model re-seeded at the placement, weights at w0.
RESEED = 1
#: :attr:`JumpVerdict.action`: the masked models dropped and re-added at ``theta``.
PRUNE = 2


@dataclass(frozen=True)
class JumpVerdict:
    """What jump-aware MMTLA re-seeds in one period (:meth:`JumpAwareScheme.decide`).

    Attributes
    ----------
    action : int
        :data:`RESEED` (an alarm: every model back at the initial placement, zero state
        error, weights at ``w0``) or :data:`PRUNE` (the masked models get weight zero and
        restart at their rows of ``theta`` with zero state error).
    mask : (N,) bool
        The models restarted.
    theta : (N, p)
        Their new parameters (rows outside the mask are the models as they are).
    """

    action: int
    mask: NDArray[np.bool_]
    theta: FloatArray


@dataclass(frozen=True)
class JumpSettings:
    """Settings of jump-aware MMTLA (see the module docstring for the law).

    Attributes
    ----------
    threshold : float
        CUSUM alarm level ``h`` (normalized excess times seconds), > 0.
    drift : float
        CUSUM drift ``nu``: the normalized statistic ``z`` (mean 1 on noise) counts
        only above it, > 1.
    z_cap : float
        Cap of ``z`` per sample (an outlier adds at most ``dt (z_cap - drift)``),
        > drift.
    holdoff : float
        Seconds without alarms after each seeding (and at the start), >= 0.
    settle : float
        After a re-seeding, the hold-off ends as soon as ``z`` has stayed below
        ``drift`` for this many seconds, >= 0 (0: always the full ``holdoff``).
    noise_tau : float
        Time constant (s) of the running noise variance, > 0.
    noise_floor : float or (n,)
        Floor of the noise standard deviation per state (state units), > 0.
    noise_clip : float
        Outside a hold-off, each state's ``s_i^2`` enters the running variance clipped
        at ``C (v_i + floor_i^2)``, ``C = noise_clip`` (a winsorized average). From
        ``v <- v + a (min(s_i^2, C (v + f^2)) - v)``, ``a = min(1, dt / noise_tau)``:
        ``v' <= v (1 + a (C - 1)) + a C f^2``, so an error growing under the alarm level
        raises its own normalization ``v_i + floor_i^2`` at the rate ``(C - 1) /
        noise_tau`` once ``v_i >> floor_i^2`` and at most ``C / noise_tau``. Unclipped,
        the gate ``z < drift`` alone lets one state's square reach ``n drift (v_i +
        floor_i^2)`` and still count, so only ``C < n drift`` changes anything. The
        hold-offs learn unclipped; on Gaussian noise, without the floor and the gate, the
        clipped average settles at ``0.99 sigma^2`` at ``C = 8`` (``0.90`` at 4, ``0.54``
        at 2). 0 (the default): unclipped. 0 or > 1.
    prune : bool
        Remove models whose weight stays low and add them back where the hull
        needs them.
    prune_weight : float
        Weight below which a model counts as unused, in [0, 1 / N).
    prune_dwell : float
        Seconds a model must stay below ``prune_weight`` before it is moved, > 0;
        longer than the slowest period of the reference, so that a model the
        second level uses once per cycle is kept (case 4.2: 2 pi s).
    prune_band : float
        A model within this fraction of the box width (every coordinate) of the point
        where it would be re-added is left alone (moving it would only reset its
        state error), in [0, 1).
    """

    threshold: float = 0.2
    drift: float = 9.0
    z_cap: float = 100.0
    holdoff: float = 1.0
    settle: float = 0.1
    noise_tau: float = 1.0
    noise_floor: float | tuple[float, ...] = 1e-2
    noise_clip: float = 0.0
    prune: bool = True
    prune_weight: float = 1e-3
    prune_dwell: float = 10.0
    prune_band: float = 0.02

    def __post_init__(self) -> None:
        def bad(key: str, what: str) -> None:
            raise ValueError(f"jump_aware.{key}: expected {what}, got {getattr(self, key)!r}")

        for key in ("threshold", "noise_tau", "prune_dwell"):
            v = getattr(self, key)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and v > 0):
                bad(key, "a finite number > 0")
        for key in ("holdoff", "settle"):
            v = getattr(self, key)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and v >= 0):
                bad(key, "a finite number >= 0")
        if not (math.isfinite(self.drift) and self.drift > 1.0):
            bad("drift", "a finite number > 1 (z has mean 1 on noise)")
        if not (math.isfinite(self.z_cap) and self.z_cap > self.drift):
            bad("z_cap", f"a finite number > drift = {self.drift}")
        fl = np.asarray(self.noise_floor, dtype=float)
        if fl.ndim > 1 or not np.all(np.isfinite(fl)) or not np.all(fl > 0):
            bad("noise_floor", "a number or a list of numbers > 0")
        c = self.noise_clip
        if isinstance(c, bool) or not (isinstance(c, (int, float)) and math.isfinite(c)
                                       and (c == 0 or c > 1)):
            bad("noise_clip", "0 (unclipped) or a finite number > 1")
        if not (math.isfinite(self.prune_band) and 0.0 <= self.prune_band < 1.0):
            bad("prune_band", "a number in [0, 1)")
        if not (math.isfinite(self.prune_weight) and 0.0 <= self.prune_weight < 1.0):
            bad("prune_weight", "a number in [0, 1)")
        if not isinstance(self.prune, bool):
            bad("prune", "true or false")

    @classmethod
    def from_mapping(cls, d: dict[str, Any] | None) -> JumpSettings:
        """Settings from a scenario's ``jump_aware`` mapping; unknown keys are refused."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"jump_aware: unknown key {unknown[0]!r}; expected one of "
                             f"{sorted(known)}")
        if isinstance(d.get("noise_floor"), list):
            d["noise_floor"] = tuple(float(v) for v in d["noise_floor"])
        try:
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"jump_aware: {exc}") from None

    def as_dict(self) -> dict[str, Any]:
        """Plain mapping (for rows and parameter files)."""
        d = asdict(self)
        if isinstance(d["noise_floor"], tuple):
            d["noise_floor"] = list(d["noise_floor"])
        return d


class JumpDetector:
    """CUSUM on the normalized error of the second-level model (module docstring, 1).

    Parameters
    ----------
    n : int
        Number of states of the identification error.
    settings : JumpSettings
        Threshold, drift, cap, hold-off, noise time constant, floor and clip.
    """

    def __init__(self, n: int, settings: JumpSettings) -> None:
        self.n = int(n)
        self.settings = settings
        floor = np.broadcast_to(np.asarray(settings.noise_floor, dtype=float), (self.n,))
        self.floor2 = floor * floor
        self.reset()

    def reset(self) -> None:
        """Forget the noise estimate, clear the CUSUM, start a hold-off."""
        self.var = np.zeros(self.n)
        self.g = 0.0
        self.z = 0.0
        self.since = 0.0
        self.age = 0.0
        self.calm = 0.0
        self.seeded = False
        self.cut = False
        self.alarms = 0

    def rearm(self) -> None:
        """After a seeding: clear the CUSUM and hold off (the noise estimate is kept).

        The hold-off ends early once ``z`` has stayed below ``drift`` for ``settle`` s,
        unless this seeding comes within ``holdoff`` s of the previous one: an alarm that
        soon says the bank had not settled, and the full hold-off then lets the noise
        estimate take in what is left of its transient (no chain of early alarms)."""
        self.cut = not (self.seeded and self.age < self.settings.holdoff)
        self.g = 0.0
        self.since = 0.0
        self.age = 0.0
        self.calm = 0.0
        self.seeded = True

    @property
    def holding(self) -> bool:
        """True during a hold-off."""
        return self.since < self.settings.holdoff

    def update(self, s: ArrayLike, dt: float) -> bool:
        """Feed the second-level error ``s = E w`` (n,) of one period; True on an alarm."""
        st = self.settings
        s2 = np.square(np.asarray(s, dtype=float).reshape(-1))
        if s2.size != self.n:
            raise ValueError(f"error has {s2.size} entries, the detector has {self.n}")
        z = float(np.mean(s2 / (self.var + self.floor2)))
        if not math.isfinite(z):
            raise FloatingPointError("non-finite identification errors")
        self.z = z
        a = min(1.0, dt / st.noise_tau)
        self.age += dt
        if self.since < st.holdoff:
            self.since += dt
            self.var += a * (s2 - self.var)
            self.calm = self.calm + dt if z < st.drift else 0.0
            if self.cut and st.settle > 0 and self.calm >= st.settle - 1e-12:
                self.since = st.holdoff  # the weights have converged: hold-off over
            return False
        if z < st.drift:
            if st.noise_clip:
                s2 = np.minimum(s2, st.noise_clip * (self.var + self.floor2))
            self.var += a * (s2 - self.var)
        self.g = max(0.0, self.g + dt * (min(z, st.z_cap) - st.drift))
        if self.g > st.threshold:
            self.alarms += 1
            self.rearm()
            return True
        return False


class JumpAwareScheme(Scheme):
    """MMTLA with jump detection, re-seeding and pruning (module docstring).

    Parameters
    ----------
    name : str
        Scheme name (the row's ``scheme``).
    bank : EstimatorBank or NonlinearEstimatorBank
        Adaptive first-level bank; its ``theta0`` is the placement re-seeded to.
    weights : SecondLevelWeights
        Second level; its ``w0`` is the weights re-seeded to.
    settings : JumpSettings
        Detector and pruning settings.
    label : str, optional
        Human-readable name.
    """

    def __init__(self, name: str, bank: EstimatorBank | NonlinearEstimatorBank,
                 weights: SecondLevelWeights, settings: JumpSettings | None = None,
                 label: str | None = None) -> None:
        if weights is None:
            raise ValueError("jump-aware MMTLA needs second-level weights (an mmtla scheme)")
        if not bank.adapt:
            raise ValueError("jump-aware MMTLA needs an adaptive bank")
        super().__init__(name, bank, weights, None, label)
        self.settings = settings or JumpSettings()
        if self.settings.prune and self.settings.prune_weight * bank.N >= 1.0:
            raise ValueError(f"jump_aware.prune_weight: {self.settings.prune_weight} * N = "
                             f"{self.settings.prune_weight * bank.N} must be < 1 (some model "
                             f"always has weight >= 1/N)")
        self.detector = JumpDetector(bank.n, self.settings)
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.t = 0.0
        self.detections = 0
        self.reseedings = 0
        self.pruned = 0
        self.added = 0
        self.detection_times: list[float] = []
        self.low_time = np.zeros(self.bank.N)

    def reset(self, x0: ArrayLike) -> None:
        super().reset(x0)
        self.detector.reset()
        self._reset_counters()

    @property
    def _w(self) -> SecondLevelWeights:
        assert self.weights is not None
        return self.weights

    def observe(self, x: FloatArray, dt: float) -> FloatArray:
        """Errors at the new measurement, after detection, re-seeding and pruning."""
        bank = self.bank
        E = bank.errors(x)
        verdict = self.decide(E, self._w.w, bank.theta, dt)
        if verdict is None:
            return E
        self.apply_weights(verdict)
        self.apply_bank(verdict, x)
        return bank.errors(x)

    def decide(self, E: FloatArray, w: FloatArray, theta: FloatArray,
               dt: float) -> JumpVerdict | None:
        """The detector's and the pruning's decision for one period, without applying it.

        ``E`` (N, n) are the identification errors of this period, ``w`` (N,) the
        weights and ``theta`` (N, p) the models before they see them. Updates the
        detector, the dwell times and the counters; returns what to re-seed (None:
        nothing). :meth:`apply_weights` and :meth:`apply_bank` carry it out, on the
        second level and on the bank, which may live in different processes (the
        ``second_level_weights`` node decides, the ``estimator_bank`` node applies it
        to its models at the same step).
        """
        t = self.t
        self.t = t + dt
        if self.detector.update(w @ E, dt):  # an alarm re-arms the detector
            self.detections += 1
            self.detection_times.append(round(t, 9))
            self.low_time[:] = 0.0
            self.reseedings += 1
            return JumpVerdict(RESEED, np.ones(self.bank.N, dtype=bool), self.bank.theta0)
        if self.settings.prune and not self.detector.holding:
            return self._prune(w, theta, dt)
        return None

    def apply_weights(self, verdict: JumpVerdict) -> None:
        """Carry out a verdict on the second level: restart at ``w0`` or drop models."""
        if verdict.action == RESEED:
            self._w.reseed()
        else:
            self._w.drop(verdict.mask)

    def apply_bank(self, verdict: JumpVerdict, x: ArrayLike) -> None:
        """Carry out a verdict on the bank at the measurement ``x`` of its period."""
        if verdict.action == RESEED:
            self.bank.reseed(x)
        else:
            self.bank.reseed(x, verdict.theta, verdict.mask)

    def reseed(self, x: ArrayLike) -> None:
        """Restart every model at the initial placement with zero state error, ``w = w0``."""
        self.bank.reseed(x)
        self._w.reseed()
        self.detector.rearm()
        self.low_time[:] = 0.0
        self.reseedings += 1

    def _prune(self, w: FloatArray, models: FloatArray, dt: float) -> JumpVerdict | None:
        st = self.settings
        low = w < st.prune_weight
        self.low_time = np.where(low, self.low_time + dt, 0.0)
        out = self.low_time >= st.prune_dwell
        if not out.any():
            return None
        keep = ~out
        theta = models.copy()
        cand = self.bank.theta0
        width = self.bank.upper - self.bank.lower
        for j in np.nonzero(out)[0]:
            target = self._hull_need(theta[keep], cand)
            new = cand[j] if target is None else cand[target]
            if np.all(np.abs(new - theta[j]) <= self.settings.prune_band * width):
                out[j] = False  # already where the hull needs it: leave it alone
            else:
                theta[j] = new
            keep[j] = True
        self.low_time[self.low_time >= st.prune_dwell] = 0.0
        if not out.any():
            return None
        k = int(out.sum())
        self.pruned += k
        self.added += k
        return JumpVerdict(PRUNE, out, theta)

    @staticmethod
    def _hull_need(kept: FloatArray, cand: FloatArray) -> int | None:
        """Index of the candidate farthest from conv(kept); None if all are inside."""
        best, dist = None, 0.0
        for i, c in enumerate(cand):
            d = placement.hull_distance(c, kept).distance
            if d > dist + 1e-12:
                best, dist = i, d
        return best

    def counters(self) -> dict[str, Any]:
        c: dict[str, Any] = super().counters()
        c.update(detections=self.detections, reseedings=self.reseedings, pruned=self.pruned,
                 added=self.added, detection_times=list(self.detection_times))
        return c
