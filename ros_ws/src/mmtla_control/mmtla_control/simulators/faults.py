"""Sensor faults injected between a simulated rig and its encoders (scenario ``plant.faults``).

:class:`EncoderFaults` wraps any MIMO plant simulator (``measure()``, ``step()``,
``t``): while a fault is active the reading of the named encoder stays at the value
it had when the fault began (a stuck encoder), whatever the joint does. Everything
else is the wrapped plant's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["EncoderFaults", "with_encoder_faults"]


class EncoderFaults:
    """A plant whose encoders stick during ``faults = [(t, duration, index, name), ...]``."""

    def __init__(self, plant: Any, faults: list[tuple[float, float, int, str]]) -> None:
        self._plant = plant
        self.faults = sorted(faults)
        self._held: dict[int, float] = {}
        self.stuck_samples = 0

    def __getattr__(self, name: str) -> Any:  # everything else is the plant's
        return getattr(self._plant, name)

    def reset(self) -> None:
        self._plant.reset()
        self._held = {}
        self.stuck_samples = 0

    def measure(self) -> np.ndarray:
        y = np.array(self._plant.measure(), dtype=float)
        t = float(self._plant.t)
        for i, (t0, dur, idx, _) in enumerate(self.faults):
            if t0 - 1e-12 <= t < t0 + dur - 1e-12:
                held = self._held.setdefault(i, float(y[idx]))
                y[idx] = held
                self.stuck_samples += 1
            else:
                self._held.pop(i, None)
        return y


def with_encoder_faults(plant: Any, faults: list[tuple[float, float, int, str]]) -> Any:
    """``plant`` itself without faults, else wrapped in :class:`EncoderFaults`."""
    return EncoderFaults(plant, faults) if faults else plant
