"""Knowledge-exchange mathematics that the agent needs in every mode. Pure, no I/O.

The expert state is kept in every mode (it is telemetry); the fusion of formula 2 comes
with the knowledge exchange.
"""

from __future__ import annotations


class ExpertState:
    """e = lifetime + performance, smoothed by an exponential moving average of factor beta,
    updated once per simulated second (METHOD.md's reading of the paper's moving average)."""

    def __init__(self, beta: float) -> None:
        self.beta = beta
        self.value = 0.0

    def update(self, lifetime: float, performance: float) -> float:
        raw = lifetime + performance
        self.value += self.beta * (raw - self.value)
        return self.value
