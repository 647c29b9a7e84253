"""Unit and property tests of the knowledge-exchange mathematics (formula 2 of the paper)."""

from __future__ import annotations

import math
import random
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.knowledge import (
    ExpertState,
    FusionResult,
    Offer,
    fuse,
    fusion_weights,
    mutation_variance,
    order_offers,
    validate_offer,
)
from swarm.config import ExchangeConfig

CFG = ExchangeConfig()

experts = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
offers_st = st.builds(Offer, st.tuples(unit, unit), st.floats(min_value=0.0, max_value=1e4))
seeds = st.integers(min_value=0, max_value=2**32 - 1)
BAD_EXPERTS = [-1.0, -1e-300, math.nan, math.inf, -math.inf, "3", None, True]


def offers_of(*experts_: float) -> list[Offer]:
    return [Offer((0.5, 0.5), e) for e in experts_]


# ---- weights ---------------------------------------------------------------------------------


@given(st.lists(experts, min_size=1, max_size=20))
def test_weights_proportional_to_expert_state(values):
    weights = fusion_weights(offers_of(*values))
    assert len(weights) == len(values)
    assert all(w >= 0 for w in weights)
    assert math.fsum(weights) == pytest.approx(1.0, abs=1e-12)
    total = sum(Fraction(v) for v in values)
    for w, v in zip(weights, values):
        exact = float(Fraction(v) / total) if total else 1 / len(values)
        assert w == pytest.approx(exact, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_all_zero_expert_states_weigh_equally(n):
    assert fusion_weights(offers_of(*[0.0] * n)) == pytest.approx([1 / n] * n)


def test_weights_by_hand():
    assert fusion_weights(offers_of(1.0, 3.0)) == pytest.approx([0.25, 0.75])
    assert fusion_weights(offers_of(0.0, 5.0)) == [0.0, 1.0]  # a zero among others: no weight
    assert fusion_weights(offers_of(1e308, 1e308)) == [0.5, 0.5]  # no overflow


@pytest.mark.parametrize("bad", BAD_EXPERTS)
def test_invalid_expert_states_raise(bad):
    with pytest.raises(ValueError):
        fusion_weights([Offer((0.5, 0.5), 1.0), Offer((0.5, 0.5), bad)])
    with pytest.raises(ValueError):
        mutation_variance(bad, CFG)
    with pytest.raises(ValueError):
        fuse([Offer((0.5, 0.5), bad)], random.Random(0), CFG)


def test_empty_sets_raise():
    with pytest.raises(ValueError):
        fusion_weights([])
    with pytest.raises(ValueError):
        fuse([], random.Random(0), CFG)


@pytest.mark.parametrize(
    "thresholds",
    [(math.nan, 0.5), (0.5, math.inf), (-0.01, 0.5), (0.5, 1.01), (0.5,), (0.5, 0.5, 0.5)],
)
def test_invalid_thresholds_raise(thresholds):
    offer = Offer(thresholds, 1.0)
    with pytest.raises(ValueError):
        validate_offer(offer)
    with pytest.raises(ValueError):
        fuse([Offer((0.5, 0.5), 1.0), offer], random.Random(0), CFG)
    with pytest.raises(ValueError):
        order_offers([offer])


# ---- mutation ------------------------------------------------------------------------------


def test_mutation_variance_values():
    assert mutation_variance(0.0, CFG) == pytest.approx(0.2, rel=1e-15)
    assert mutation_variance(100.0, CFG) == pytest.approx(0.2 / math.e, rel=1e-15)
    assert mutation_variance(50.0, CFG) == pytest.approx(0.2 * math.exp(-0.5), rel=1e-15)
    assert 0.0 <= mutation_variance(5000.0, CFG) < 1e-22
    assert mutation_variance(1e6, CFG) == 0.0


def test_mutation_variance_comes_from_config():
    cfg = ExchangeConfig(sigma2_scale=0.5, sigma2_decay=10.0)
    assert mutation_variance(10.0, cfg) == pytest.approx(0.5 / math.e, rel=1e-15)
    with pytest.raises(ValueError):
        mutation_variance(1.0, ExchangeConfig(sigma2_decay=0.0))


@given(experts, experts)
def test_mutation_variance_falls_with_expertise(a, b):
    lo, hi = sorted((a, b))
    assert 0.0 <= mutation_variance(hi, CFG) <= mutation_variance(lo, CFG) <= 0.2


# ---- fusion: statistics ----------------------------------------------------------------------


# Weights 1/7, 2/7, 4/7; the fused value has mean ~0.53 or ~0.47 and sd ~0.11, so it is
# > 4 sd away from 0 and 1 and clipping (probability ~4e-5 per draw) is negligible.
STAT_OFFERS = [Offer((0.40, 0.60), 60.0), Offer((0.45, 0.55), 120.0), Offer((0.60, 0.40), 240.0)]
N_DRAWS = 20_000
N_SE = 5.0  # tolerance: 5 standard errors; a false failure has probability ~1e-6 per check


def _moments(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = math.fsum(values) / n
    return mean, math.fsum((v - mean) ** 2 for v in values) / (n - 1)


@pytest.mark.parametrize("seed", [1, 2024])
def test_fused_mean_and_variance_match_formula(seed):
    rng = random.Random(seed)
    results = [fuse(STAT_OFFERS, rng, CFG).thresholds for _ in range(N_DRAWS)]
    w = fusion_weights(STAT_OFFERS)
    var = [mutation_variance(o.expert, CFG) for o in STAT_OFFERS]
    for r in range(2):
        expected_mean = math.fsum(wa * o.thresholds[r] for wa, o in zip(w, STAT_OFFERS))
        expected_var = math.fsum(wa * wa * va for wa, va in zip(w, var))
        mean, sample_var = _moments([t[r] for t in results])
        # Standard errors of the mean and of the sample variance of a normal variable.
        se_mean = math.sqrt(expected_var / N_DRAWS)
        se_var = expected_var * math.sqrt(2.0 / (N_DRAWS - 1))
        assert abs(mean - expected_mean) < N_SE * se_mean
        assert abs(sample_var - expected_var) < N_SE * se_var
        # The test has power: the likely mistakes lie far outside the tolerance.
        unsquared = math.fsum(wa * va for wa, va in zip(w, var))  # w instead of w^2
        sigma2_as_sigma = math.fsum(wa * wa * va * va for wa, va in zip(w, var))
        for wrong in (unsquared, sigma2_as_sigma):
            assert abs(sample_var - wrong) > 10 * N_SE * se_var
        unweighted = math.fsum(o.thresholds[r] for o in STAT_OFFERS) / len(STAT_OFFERS)
        assert abs(mean - unweighted) > 2 * N_SE * se_mean


def test_draw_order_is_offers_then_r_then_b():
    offers = [Offer((0.3, 0.7), 2.0), Offer((0.6, 0.4), 30.0), Offer((0.5, 0.5), 0.0)]
    got = fuse(offers, random.Random(7), CFG)
    ref = random.Random(7)
    w = fusion_weights(offers)
    fused = [0.0, 0.0]
    for wa, o in zip(w, offers):
        sigma = math.sqrt(mutation_variance(o.expert, CFG))
        for r in range(2):
            fused[r] += wa * ref.gauss(o.thresholds[r], sigma)
    assert got == FusionResult(tuple(min(1.0, max(0.0, v)) for v in fused), tuple(w))


# ---- fusion: experts, clipping ---------------------------------------------------------------


@given(seeds)
def test_the_expert_dominates(seed):
    expert = Offer((0.8, 0.2), 1000.0)
    newcomer = Offer((0.1, 0.9), 1.0)
    for offers in ([expert, newcomer], [newcomer, expert]):
        result = fuse(offers, random.Random(seed), CFG)
        assert result.thresholds == pytest.approx(expert.thresholds, abs=0.02)
        assert max(result.weights) == pytest.approx(1000 / 1001)


@given(seeds, st.tuples(unit, unit))
def test_single_expert_returns_its_own_thresholds(seed, thresholds):
    result = fuse([Offer(thresholds, 5000.0)], random.Random(seed), CFG)
    assert result.thresholds == pytest.approx(thresholds, abs=1e-9)
    assert result.weights == (1.0,)
    exact = fuse([Offer(thresholds, 1e6)], random.Random(seed), CFG)  # sigma^2 == 0.0
    assert exact.thresholds == thresholds


@given(seeds, st.lists(st.tuples(st.sampled_from([0.0, 1.0]), st.sampled_from([0.0, 1.0]))))
def test_fused_thresholds_never_leave_unit_interval(seed, corners):
    offers = [Offer(t, 0.0) for t in corners] or [Offer((0.0, 1.0), 0.0)]
    result = fuse(offers, random.Random(seed), CFG)
    assert all(0.0 <= t <= 1.0 for t in result.thresholds)


@given(seeds, st.lists(offers_st, min_size=1, max_size=8))
def test_any_fusion_stays_in_unit_interval(seed, offers):
    result = fuse(offers, random.Random(seed), CFG)
    assert all(0.0 <= t <= 1.0 for t in result.thresholds)
    assert math.fsum(result.weights) == pytest.approx(1.0)


def test_clipping_happens_at_the_bounds():
    # One newcomer at the corners (sigma^2 = 0.2): about half of the draws fall outside.
    rng = random.Random(3)
    results = [fuse([Offer((0.0, 1.0), 0.0)], rng, CFG).thresholds for _ in range(1000)]
    clipped = sum(1 for t in results if t == (0.0, 1.0))
    assert 150 < clipped < 350  # P(both clipped) = 1/4
    assert any(t[0] > 0.0 for t in results) and any(t[1] < 1.0 for t in results)


# ---- determinism -----------------------------------------------------------------------------


@given(seeds, st.lists(offers_st, min_size=1, max_size=6))
def test_same_seed_same_offers_same_result(seed, offers):
    a = fuse(offers, random.Random(seed), CFG)
    b = fuse(list(offers), random.Random(seed), CFG)
    assert a == b


@settings(max_examples=50)
@given(
    seeds,
    st.lists(offers_st, min_size=1, max_size=6).flatmap(
        lambda o: st.tuples(st.just(o), st.permutations(o))
    ),
)
def test_order_offers_makes_fusion_order_independent(seed, pair):
    offers, permuted = pair
    canonical = order_offers(offers)
    assert order_offers(permuted) == canonical
    assert order_offers(canonical) == canonical
    a = fuse(canonical, random.Random(seed), CFG)
    b = fuse(order_offers(permuted), random.Random(seed), CFG)
    assert a == b


def test_order_offers_sorts_by_expert_then_thresholds():
    offers = [Offer((0.9, 0.1), 5.0), Offer((0.2, 0.3), 1.0), Offer((0.1, 0.8), 5.0)]
    assert order_offers(offers) == [offers[1], offers[2], offers[0]]


def test_without_canonical_order_the_draws_differ():
    offers = [Offer((0.3, 0.7), 0.0), Offer((0.6, 0.4), 10.0)]
    a = fuse(offers, random.Random(11), CFG)
    b = fuse(offers[::-1], random.Random(11), CFG)
    assert a.thresholds != b.thresholds  # why the exchange sorts with order_offers


# ---- expert state ----------------------------------------------------------------------------


def test_expert_state_ema_by_hand():
    state = ExpertState(CFG.beta)
    assert state.value == 0.0
    assert state.update(1.0, 0.0) == pytest.approx(0.2)
    assert state.update(2.0, 0.0) == pytest.approx(0.2 + 0.2 * (2.0 - 0.2))  # 0.56
    assert state.update(3.0, 1.0) == pytest.approx(0.56 + 0.2 * (4.0 - 0.56))  # 1.248
    assert state.value == pytest.approx(1.248)


def test_expert_state_uses_beta_from_config():
    state = ExpertState.from_config(ExchangeConfig(beta=0.5))
    state.update(10.0, 2.0)
    assert state.value == pytest.approx(6.0)
    assert ExpertState(1.0).update(7.0, 3.0) == pytest.approx(10.0)  # beta = 1: no smoothing


def test_expert_state_converges_to_a_constant_input():
    state = ExpertState(CFG.beta)
    for _ in range(200):
        state.update(40.0, 2.0)
    assert state.value == pytest.approx(42.0, rel=1e-12)


@pytest.mark.parametrize("beta", [0.0, -0.1, 1.5])
def test_expert_state_rejects_bad_beta(beta):
    with pytest.raises(ValueError):
        ExpertState(beta)
