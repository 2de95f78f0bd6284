import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from evo_ued import Level
from evo_ued.levels.individual import lineage, make_individual
from evo_ued.evolution.population import Population
from evo_ued.evolution.selection import sel_replay


def level(i: int, size: int = 15) -> Level:
    """A distinct level per i: the goal walks the interior row-major."""
    inner = size - 2
    g = i % (inner * inner - 1) + 1
    lv = Level.empty(size, goal=(g % inner + 1, g // inner + 1), agent=(1, 1))
    lv.agent_dir = (i // (inner * inner - 1)) % 4
    return lv


def inds(start: int, n: int, **kw) -> list:
    return [make_individual(level(i), uid=i, **kw) for i in range(start, start + n)]


def filled_pop(scores, staleness=None, **kw) -> Population:
    pop = Population(capacity=kw.pop("capacity", len(scores)), **kw)
    pop.curate(inds(0, len(scores)), np.asarray(scores, dtype=float), np.zeros(len(scores)))
    if staleness is not None:
        pop.staleness[: len(staleness)] = staleness
    return pop


def test_three_level_distribution_by_hand():
    # beta = 1: h = 1/rank. Scores 3, 1, 2 -> ranks 1, 3, 2 -> P_S = (1, 1/3, 1/2) / (11/6) = (6, 2, 3)/11.
    # Staleness 0, 2, 1 -> P_C = (0, 2, 1)/3. P = 0.7 P_S + 0.3 P_C.
    pop = filled_pop([3.0, 1.0, 2.0], [0, 2, 1], beta=1.0, staleness_coef=0.3)
    expected = 0.7 * np.array([6, 2, 3]) / 11 + 0.3 * np.array([0, 2, 1]) / 3
    np.testing.assert_allclose(pop.weights(), expected)
    r = np.random.default_rng(0)
    counts = np.zeros(3)
    for _ in range(6000):
        pop.staleness[:] = [0, 2, 1]
        counts[pop.sample_replay(1, r)[0]] += 1
    assert np.all(np.abs(counts / 6000 - expected) < 0.02)


def test_rank_weights_with_default_temperature():
    pop = filled_pop([0.5, 0.9, 0.1, 0.7], staleness_coef=0.0)  # staleness off
    h = np.array([3, 1, 4, 2], dtype=float) ** (-1 / 0.3)
    np.testing.assert_allclose(pop.weights(), h / h.sum())


@settings(max_examples=60, deadline=None)
@given(cap=st.integers(1, 30), data=st.data())
def test_weights_are_a_distribution_over_filled_slots(cap, data):
    n = data.draw(st.integers(0, cap))
    scores = data.draw(st.lists(st.sampled_from([0.0, 0.1, 0.5, 1.0, 2.0]), min_size=n, max_size=n))
    pop = Population(capacity=cap, beta=data.draw(st.sampled_from([0.1, 0.3, 1.0])),
                     staleness_coef=data.draw(st.floats(0, 1)))
    pop.curate(inds(0, n), np.array(scores), np.zeros(n))
    pop.staleness[pop.filled] = data.draw(st.lists(st.integers(0, 50), min_size=n, max_size=n))
    w = pop.weights()
    assert w.shape == (cap,) and np.all(w >= 0)
    assert np.all(w[~pop.filled] == 0)
    if n:
        assert abs(w.sum() - 1) < 1e-9
        assert np.all(w[pop.filled] > 0) or pop.staleness_coef == 1.0
    else:
        assert w.sum() == 0


def test_staleness_counting():
    pop = filled_pop([1.0, 2.0, 3.0, 4.0, 5.0])
    assert np.all(pop.staleness == 0)  # new levels start at 0
    r = np.random.default_rng(1)
    drawn = pop.sample_replay(20, r)
    # Each counter = draws since that slot was last drawn (or all 20 if never drawn).
    for s in range(5):
        hits = np.flatnonzero(drawn == s)
        expect = 20 if hits.size == 0 else 20 - 1 - hits[-1]
        assert pop.staleness[s] == expect


def test_eviction_rule_lowest_replay_probability_and_score_threshold():
    pop = filled_pop([0.5, 0.9, 0.1, 0.7], [3, 0, 0, 1])
    victim = int(np.argmin(pop.weights()))
    low = inds(100, 1)
    assert not pop.curate(low, [pop.scores[victim] - 0.01], [0.0])[0]
    assert pop.slot_of(low[0]) is None and len(pop) == 4
    high = inds(101, 1)
    old = pop[victim]
    assert pop.curate(high, [pop.scores[victim]], [0.3])[0]  # ties admit (>=)
    assert pop.slot_of(high[0]) == victim and pop.slot_of(old) is None
    assert pop.staleness[victim] == 0 and pop.max_returns[victim] == 0.3
    assert high[0].fitness.values == (pop.scores[victim],)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), cap=st.integers(2, 40), n=st.integers(1, 40))
def test_batched_curate_equals_one_offer_at_a_time(seed, cap, n):
    """The incremental-rank scheme gives exactly what recomputing weights() per offer gives."""
    r = np.random.default_rng(seed)
    base_scores = r.choice([0.0, 0.2, 0.5, 1.0], size=cap)  # ties on purpose
    a = filled_pop(base_scores, r.integers(0, 5, size=cap))
    b = filled_pop(base_scores, a.staleness.copy())
    offers = inds(1000, n)
    offers[-1] = make_individual(a[0], uid=5000)  # a duplicate of a stored level
    scores = r.choice([0.0, 0.2, 0.5, 1.0, 1.5], size=n)
    got = a.curate(offers, scores, np.zeros(n))
    expect = []
    for ind, s in zip(offers, scores):
        w = b.weights()
        key_slot = b.slot_of(ind)
        victim = int(np.argmin(np.where(b.filled, w, np.inf)))
        victim_score = b.scores[victim]
        ok = b.curate([ind], [s], [0.0])[0]
        if key_slot is None:  # full: the argmin-probability slot is the only candidate
            assert ok == (s >= victim_score)
            if ok:
                assert b.slot_of(ind) == victim
        expect.append(ok)
    np.testing.assert_array_equal(got, expect)
    np.testing.assert_array_equal(a.scores, b.scores)
    np.testing.assert_array_equal(a.staleness, b.staleness)
    assert [x.uid for x in a.individuals] == [x.uid for x in b.individuals]
    np.testing.assert_allclose(a.weights(), b.weights())


def test_duplicates_are_stored_once_and_refreshed():
    pop = Population(capacity=10)
    first = inds(0, 3)
    pop.curate(first, [0.1, 0.2, 0.3], [0.0, 0.0, 0.5])
    pop.staleness[1] = 7
    twin = make_individual(level(1), uid=99)
    ok = pop.curate([twin, make_individual(level(1), uid=100)], [0.8, 0.6], [0.4, 0.2])
    assert ok.tolist() == [True, True] and len(pop) == 3
    assert pop.scores[1] == 0.6 and pop.max_returns[1] == 0.4 and pop.staleness[1] == 0
    assert pop[1].uid == 1  # the stored entry (and its lineage) stays


def test_non_finite_scores_are_rejected_and_nan_is_an_error():
    pop = Population(capacity=4)
    assert pop.curate(inds(0, 2), [-np.inf, 0.3], [0.0, 0.0]).tolist() == [False, True]
    assert len(pop) == 1
    with pytest.raises(ValueError, match="NaN"):
        pop.curate(inds(5, 1), [np.nan], [0.0])
    with pytest.raises(ValueError, match="2 individuals but 1 scores"):
        pop.curate(inds(5, 2), [0.1], [0.0])


def test_fill_and_replay_decision_schedule():
    pop = Population(capacity=10, min_fill=0.5, replay_prob=0.8)
    r = np.random.default_rng(0)
    pop.curate(inds(0, 4), np.ones(4), np.zeros(4))
    assert pop.fill == 0.4 and not any(pop.replay_decision(r) for _ in range(200))
    for n_more, p in ((1, 0.5), (5, 0.8)):
        pop.curate(inds(100 + len(pop), n_more), np.ones(n_more), np.zeros(n_more))
        u = np.random.default_rng(3).random(2000)
        r = np.random.default_rng(3)
        got = [pop.replay_decision(r) for _ in range(2000)]
        assert got == list(u < p)
    assert pop.full and pop.fill == 1.0
    dr_pop = Population(capacity=2, replay_prob=0.0)
    dr_pop.curate(inds(0, 2), np.ones(2), np.zeros(2))
    assert not any(dr_pop.replay_decision(r) for _ in range(100))


def test_update_scores():
    pop = filled_pop([0.1, 0.2, 0.3])
    pop.update_scores([0, 2, 0], [0.5, -np.inf, 0.7], [1.0, 0.2, 0.4])
    assert pop.scores.tolist() == [0.7, 0.2, 0.3]
    assert pop.max_returns.tolist() == [1.0, 0.0, 0.2]
    assert pop[0].fitness.values == (0.7,)
    with pytest.raises(ValueError, match="filled slots"):
        Population(capacity=3).update_scores([0], [0.1])


def test_sel_replay_and_state_dict_round_trip(tmp_path):
    pop = Population(capacity=6)
    roots = inds(0, 4, born=3)
    child = make_individual(level(9), uid=9, parent=2, generation=1, born=5)
    lava = make_individual(Level.from_text("#####\n#>.L#\n#..G#\n#####\n"), uid=10)
    pop.curate(roots + [child, lava], [0.1, 0.4, 0.2, 0.3, 0.9, 0.05], np.linspace(0, 1, 6))
    picked = sel_replay(pop, 5, np.random.default_rng(0))
    assert len(picked) == 5 and all(pop.slot_of(p) is not None for p in picked)
    np.savez(tmp_path / "pop.npz", **pop.state_dict())
    with np.load(tmp_path / "pop.npz", allow_pickle=False) as f:
        state = {k: f[k] for k in f.files}
    back = Population(capacity=6)
    back.load_state_dict(state)
    np.testing.assert_allclose(back.weights(), pop.weights())
    for a, b in zip(pop.individuals, back.individuals):
        assert a == b and lineage(a) == lineage(b) and a.fitness.values == b.fitness.values
    np.testing.assert_array_equal(back.staleness, pop.staleness)
    np.testing.assert_array_equal(back.max_returns, pop.max_returns)
    assert back.slot_of(lava) == pop.slot_of(lava)
    with pytest.raises(ValueError, match="capacity"):
        Population(capacity=7).load_state_dict(state)


def test_bad_arguments():
    with pytest.raises(ValueError, match="staleness_coef"):
        Population(staleness_coef=1.5)
    with pytest.raises(ValueError, match="empty population"):
        Population(capacity=3).sample_replay(1, np.random.default_rng(0))


def test_constant_schedule_replays_with_p_once_min_fill_full():
    # At fill 0.5 the proportionate schedule replays with min(0.5, 0.8) = 0.5, the constant one with 0.8.
    for schedule, p in (("proportionate", 0.5), ("constant", 0.8)):
        pop = Population(capacity=10, min_fill=0.5, replay_prob=0.8, schedule=schedule)
        pop.curate(inds(0, 4), np.ones(4), np.zeros(4))
        r = np.random.default_rng(0)
        assert not any(pop.replay_decision(r) for _ in range(100))
        pop.curate(inds(50, 1), np.ones(1), np.zeros(1))
        u = np.random.default_rng(3).random(1000)
        r = np.random.default_rng(3)
        assert [pop.replay_decision(r) for _ in range(1000)] == list(u < p)
        state = pop.state_dict()
        pop.load_state_dict(state)
        assert pop.schedule == schedule
    with pytest.raises(ValueError, match="allowed: proportionate, constant"):
        Population(capacity=4, schedule="linear")
