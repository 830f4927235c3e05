"""Imperfect perception (docs/perception.md, "Imperfect perception"): what a real car's detections do that the
geometric grid does not. Three faults, each seeded per episode so that a batch is the same whatever its workers:

- ``latency_s``: the policy, the speed controller's stops and the person tracker see each perception step's result
  (the grid, its counts, the persons detected) that much later, in whole SUMO steps;
- ``dropout``: each person visible in a perception step is missed in it with this probability, independently (an
  object-level miss: the grid's tiles still show something there, occupied, not free);
- ``noise_m``: each sighting's position is off by a Gaussian of this standard deviation per axis; velocities are
  estimated from the noisy sightings.

The oracle's ground truth is not degraded, and neither are the other vehicles (the MPC's obstacles), which still
come from SUMO."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from occ_cosim.core.params import check_ranges

FAULT_KEYS = {"latency": "latency_s", "dropout": "dropout", "noise": "noise_m"}
RANGES = {"latency_s": (0.0, 2.0), "dropout": (0.0, 0.95), "noise_m": (0.0, 2.0)}
_SEED_TAG = 0x5E115  # the fault stream's own SeedSequence key, apart from the scenario's draws
VELOCITY_WINDOW_S = 1.0  # a person's sightings kept for its velocity when they drop out or wander


@dataclass(frozen=True)
class PerceptionFaults:
    latency_s: float = 0.0
    dropout: float = 0.0
    noise_m: float = 0.0

    def __post_init__(self) -> None:
        check_ranges(self, tuple((name, lo, hi) for name, (lo, hi) in RANGES.items()))

    @property
    def active(self) -> bool:
        return bool(self.latency_s or self.dropout or self.noise_m)

    @property
    def spec(self) -> str:
        """The ``--perception`` text for these faults (``none`` for perfect perception)."""
        if not self.active:
            return "none"
        return ",".join(f"{k}={getattr(self, f):g}" for k, f in FAULT_KEYS.items() if getattr(self, f))

    @classmethod
    def parse(cls, text: str) -> "PerceptionFaults":
        """``latency=S,dropout=P,noise=M`` (any of them, in any order; ``none`` or empty for perfect perception);
        a one-line ValueError naming the key otherwise."""
        text = (text or "").strip()
        if text in ("", "none"):
            return cls()
        kw = {}
        for part in text.split(","):
            key, sep, value = part.partition("=")
            key = key.strip()
            if key not in FAULT_KEYS or not sep:
                raise ValueError(f"perception: expected latency=S,dropout=P,noise=M (got {part.strip()!r}; keys: "
                                 f"{', '.join(FAULT_KEYS)})")
            lo, hi = RANGES[FAULT_KEYS[key]]
            try:
                v = float(value)
            except ValueError:
                v = math.nan
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"perception: {key} must be in [{lo:g}, {hi:g}] (got {value.strip()!r})")
            kw[FAULT_KEYS[key]] = v
        return cls(**kw)

    def latency_steps(self, step_s: float) -> int:
        """The latency in SUMO steps of ``step_s``; a latency that is not a whole number of them is refused."""
        n = self.latency_s / step_s
        if abs(n - round(n)) > 1e-6:
            raise ValueError(f"perception: latency must be a whole number of SUMO steps of {step_s:g} s "
                             f"(got {self.latency_s:g})")
        return int(round(n))


class FaultySensor:
    """The faults of one episode: its own random stream (from the scenario's seed) for the misses and the noise,
    and the queue that delays each perception step's result."""

    def __init__(self, faults: PerceptionFaults, seed: int, step_s: float) -> None:
        self.faults = faults
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), _SEED_TAG]))
        self._queue: deque = deque(maxlen=faults.latency_steps(step_s) + 1)

    def detect(self, visible_ids: tuple[str, ...]) -> tuple[str, ...]:
        """The persons detected out of those visible: each missed with probability ``dropout``."""
        p = self.faults.dropout
        if not p or not visible_ids:
            return visible_ids
        keep = self.rng.random(len(visible_ids)) >= p
        return tuple(pid for pid, k in zip(visible_ids, keep) if k)

    def offsets(self, n: int) -> np.ndarray | None:
        """Position errors (n, 2) in metres (path frame; a round Gaussian's axes may be any), None without noise."""
        if not self.faults.noise_m or n == 0:
            return None
        return self.rng.normal(0.0, self.faults.noise_m, size=(n, 2))

    def delayed(self, item):
        """The item put in ``latency`` SUMO steps ago (at the start, the oldest there is)."""
        self._queue.append(item)
        return self._queue[0]


def velocity_window_steps(faults: PerceptionFaults, step_s: float) -> int:
    """How many SUMO steps back a person's sightings are kept for its velocity: one (the last two sightings, in
    consecutive steps) with perfect detection; ``VELOCITY_WINDOW_S`` when sightings drop out or wander, so that a
    miss does not zero the velocity and the noise averages out."""
    if not (faults.dropout or faults.noise_m):
        return 1
    return max(1, int(math.ceil(VELOCITY_WINDOW_S / step_s - 1e-9)))
