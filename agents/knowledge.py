"""Knowledge-exchange mathematics that the agent needs in every mode. Pure, no I/O.

The expert state is kept in every mode (it is telemetry); the fusion of formula 2 comes
with the knowledge exchange (hybrid mode). METHOD.md, "Knowledge exchange level":

    t_i^r = sum over a in D of (w_a / sum of w) * that_a^r,
    that_a^r ~ N(t_a^r, sigma_a^2),  sigma_a^2 = sigma2_scale * exp(-e(a) / sigma2_decay),
    w_a proportional to e(a); all equal when every e(a) is 0.

The fusing agent is itself one of the offers in D (D = {i, j} in a pairwise exchange,
D = A on a death), so its own thresholds are mutated too. Every constant comes from
:class:`~swarm.config.ExchangeConfig`.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

from swarm.config import ExchangeConfig

N_RESOURCES = 2  # thresholds (t_R, t_B), in the order of swarm.config.RESOURCE_TYPES


class ExpertState:
    """e = lifetime + performance, smoothed by an exponential moving average of factor beta,
    updated once per simulated second (METHOD.md's reading of the paper's moving average)."""

    def __init__(self, beta: float) -> None:
        if not 0 < beta <= 1:
            raise ValueError(f"beta must be in (0, 1], got {beta!r}")
        self.beta = beta
        self.value = 0.0

    @classmethod
    def from_config(cls, cfg: ExchangeConfig) -> ExpertState:
        return cls(cfg.beta)

    def update(self, lifetime: float, performance: float) -> float:
        raw = lifetime + performance
        self.value += self.beta * (raw - self.value)
        return self.value


@dataclass(frozen=True)
class Offer:
    """What one agent contributes to a fusion: its thresholds (t_R, t_B) and expert state.

    Anonymous by construction: no name, no address, only what formula 2 needs.
    """

    thresholds: tuple[float, float]
    expert: float


@dataclass(frozen=True)
class FusionResult:
    """The new thresholds (clipped to [0, 1]) and the normalised weights, in offer order,
    that produced them (for telemetry)."""

    thresholds: tuple[float, float]
    weights: tuple[float, ...]


def _is_real(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def check_expert(expert: float) -> float:
    """``expert`` as a float, or ValueError: an expert state is a finite number >= 0.

    A negative, NaN or infinite value would make the weights meaningless (or NaN), so it
    must never enter a fusion.
    """
    if not _is_real(expert):
        raise ValueError(f"expert state must be a number, got {expert!r}")
    value = float(expert)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"expert state must be finite and >= 0, got {expert!r}")
    return value


def validate_offer(offer: Offer) -> Offer:
    """``offer`` unchanged, or ValueError: thresholds are two finite numbers in [0, 1] and
    the expert state passes :func:`check_expert`."""
    if not isinstance(offer, Offer):
        raise ValueError(f"expected an Offer, got {type(offer).__name__}")
    t = offer.thresholds
    if not isinstance(t, tuple) or len(t) != N_RESOURCES:
        raise ValueError(f"thresholds must be a tuple of {N_RESOURCES} numbers, got {t!r}")
    for value in t:
        if not _is_real(value) or not math.isfinite(value) or not 0.0 <= value <= 1.0:
            raise ValueError(f"thresholds must be finite numbers in [0, 1], got {t!r}")
    check_expert(offer.expert)
    return offer


def mutation_variance(expert: float, cfg: ExchangeConfig) -> float:
    """sigma^2 = sigma2_scale * exp(-e / sigma2_decay): experts are copied almost exactly,
    newcomers arrive mutated."""
    if cfg.sigma2_scale < 0 or cfg.sigma2_decay <= 0:
        raise ValueError("exchange: sigma2_scale must be >= 0 and sigma2_decay > 0")
    return cfg.sigma2_scale * math.exp(-check_expert(expert) / cfg.sigma2_decay)


def fusion_weights(offers: Sequence[Offer]) -> list[float]:
    """w_a = e(a) / sum of e, in offer order; all equal when every e(a) is 0.

    The expert states are scaled by their maximum before summing, so the sum cannot
    overflow even for huge (finite) expert states.
    """
    if not offers:
        raise ValueError("no offers to weigh")
    experts = [check_expert(o.expert) for o in offers]
    top = max(experts)
    if top == 0.0:
        return [1.0 / len(experts)] * len(experts)
    scaled = [e / top for e in experts]
    total = sum(scaled)  # in [1, len(offers)]
    return [s / total for s in scaled]


def order_offers(offers: Sequence[Offer]) -> list[Offer]:
    """The offers in a canonical, content-based order: by (expert, thresholds).

    :func:`fuse` draws its random numbers in offer order, so the exchange sorts the offers
    it received with this before fusing: answers that arrive in any order (network timing)
    then give the same draws and the same thresholds, which lockstep determinism needs.
    Offers with equal content are interchangeable, so ties do not matter.
    """
    for offer in offers:
        validate_offer(offer)
    return sorted(offers, key=lambda o: (float(o.expert), tuple(map(float, o.thresholds))))


def fuse(offers: Sequence[Offer], rng: random.Random, cfg: ExchangeConfig) -> FusionResult:
    """Formula 2 over the set D = ``offers`` (the fusing agent's own offer included).

    For each offer in the given order, and for each resource R then B, one draw
    that_a^r = rng.gauss(t_a^r, sigma_a); draws are made even when sigma_a or w_a is 0, so
    the stream advances the same way whatever the expert states. ``rng`` should be the
    agent's own exchange stream. Only the weighted sum is clipped to [0, 1], not the draws.
    Call :func:`order_offers` first when the order of ``offers`` is not already fixed.
    """
    if not offers:
        raise ValueError("cannot fuse an empty set D of offers")
    for offer in offers:
        validate_offer(offer)
    weights = fusion_weights(offers)
    fused = [0.0] * N_RESOURCES
    for offer, w in zip(offers, weights):
        sigma = math.sqrt(mutation_variance(offer.expert, cfg))
        for r in range(N_RESOURCES):
            fused[r] += w * rng.gauss(float(offer.thresholds[r]), sigma)
    clipped = tuple(min(1.0, max(0.0, v)) for v in fused)
    return FusionResult((clipped[0], clipped[1]), tuple(weights))
