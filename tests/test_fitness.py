"""Fitness functions on a hand-built rollout whose advantages and scores are worked out on paper.

T=5, N=2, gamma=0.9, lambda=0.5 (gamma*lambda = 0.45). Levels: L0, L1, L2.
env 0: episode A = L0, t 0-1 (reward 0.8 at t1); episode B = L0, t 2-3 (no reward);
       t4 = L1, cut by the rollout's end.
env 1: episode C = L1, t 0-2 (reward 0.6 at t2); t 3-4 = L2, cut.
"""

import sys
import textwrap

import numpy as np
import pytest

from evo_ued import Level
from evo_ued.fitness import FITNESS, FitnessContext, get_fitness, l1, learnability, maxmc, oracle_regret, pvl
from evo_ued.envs.rollout import Rollout, compute_gae

T, N = 5, 2
GAMMA, LAM = 0.9, 0.5

# L0: facing east, goal two cells ahead: 2 actions. L1: facing west: 2 turns + 2 moves = 4 actions.
L0 = Level.from_text("#####\n#>.G#\n#...#\n#####\n")
L1 = Level.from_text("#####\n#<.G#\n#...#\n#####\n")
L2 = Level.from_text("#####\n#>..#\n#..G#\n#####\n")

# Hand-computed GAE (every done terminal):
# env0 ep A: d1 = 0.8-0.4 = 0.4, A1 = 0.4; d0 = 0.9*0.4-0.2 = 0.16, A0 = 0.16+0.45*0.4 = 0.34
# env0 ep B: d3 = -0.3, A3 = -0.3; d2 = 0.9*0.3-0.1 = 0.17, A2 = 0.17+0.45*(-0.3) = 0.035
# env0 cut : A4 = -0.5
# env1 ep C: A2 = 0.6-0.6 = 0; d1 = 0.9*0.6-0.3 = 0.24, A1 = 0.24; d0 = 0.9*0.3-0.5 = -0.23, A0 = -0.23+0.45*0.24 = -0.122
# env1 cut : A4 = -0.1; d3 = 0.9*0.1-0.2 = -0.11, A3 = -0.11+0.45*(-0.1) = -0.155
ADV = np.array([[0.34, -0.122], [0.4, 0.24], [0.035, 0.0], [-0.3, -0.155], [-0.5, -0.1]])


def make_rollout() -> Rollout:
    values = np.array([[0.2, 0.5], [0.4, 0.3], [0.1, 0.6], [0.3, 0.2], [0.5, 0.1]], dtype=np.float32)
    rewards = np.zeros((T, N), dtype=np.float32)
    rewards[1, 0], rewards[2, 1] = 0.8, 0.6
    dones = np.zeros((T, N), dtype=bool)
    dones[[1, 3, 4], 0] = True
    dones[[2, 4], 1] = True
    starts = np.zeros((T, N), dtype=bool)
    starts[[0, 2, 4], 0] = True
    starts[[0, 3], 1] = True
    level_idx = np.array([[0, 1], [0, 1], [0, 1], [0, 2], [1, 2]], dtype=np.int64)
    # Episode rows in order of their end: A (t1), C (t2), B (t3), env0 cut, env1 cut.
    return Rollout(
        images=np.zeros((T, N, 5, 5, 3), dtype=np.uint8), directions=np.zeros((T, N), dtype=np.int64),
        actions=np.zeros((T, N), dtype=np.int64), log_probs=np.zeros((T, N), dtype=np.float32),
        values=values, rewards=rewards, dones=dones, starts=starts, level_idx=level_idx, levels=[L0, L1, L2],
        ep_env=np.array([0, 1, 0, 0, 1]), ep_start=np.array([0, 0, 2, 4, 3]), ep_len=np.array([2, 3, 2, 1, 2]),
        ep_level=np.array([0, 1, 0, 1, 2]), ep_return=np.array([0.8, 0.6, 0.0, 0.0, 0.0], dtype=np.float32),
        ep_complete=np.array([True, True, True, False, False]),
    )


@pytest.fixture
def rollout() -> Rollout:
    return compute_gae(make_rollout(), gamma=GAMMA, lam=LAM)


CTX = FitnessContext(gamma=GAMMA, lam=LAM, max_steps=250, max_returns=np.array([0.9, 0.6, -np.inf]))


def test_hand_computed_advantages(rollout):
    np.testing.assert_allclose(rollout.advantages, ADV, atol=1e-6)


def check(out, expected):
    assert out.dtype == np.float64 and out.shape == (3,)
    assert not np.isnan(out).any()
    assert out[2] == -np.inf  # L2 only appears in a cut episode
    np.testing.assert_allclose(out[:2], expected, atol=1e-6)


def test_pvl(rollout):
    # A: (0.34+0.4)/2 = 0.37; B: (0.035+0)/2 = 0.0175; C: (0+0.24+0)/3 = 0.08
    check(pvl(rollout, CTX), [(0.37 + 0.0175) / 2, 0.08])


def test_l1(rollout):
    # A: 0.37; B: (0.035+0.3)/2 = 0.1675; C: (0.122+0.24+0)/3
    check(l1(rollout, CTX), [(0.37 + 0.1675) / 2, 0.362 / 3])


def test_maxmc(rollout):
    # L0 (G_max 0.9): A mean(0.7, 0.5) = 0.6, B mean(0.8, 0.6) = 0.7; L1 (0.6): mean(0.1, 0.3, 0.0)
    check(maxmc(rollout, CTX), [0.65, 0.4 / 3])


def test_maxmc_needs_max_returns(rollout):
    with pytest.raises(ValueError, match="max_returns"):
        maxmc(rollout, FitnessContext())
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        maxmc(rollout, FitnessContext(max_returns=np.zeros(2)))


def test_learnability(rollout):
    # L0: one success in two (p = 0.5); L1: one in one (p = 1)
    check(learnability(rollout, CTX), [0.25, 0.0])


def test_oracle_regret(rollout):
    assert L0.optimal_steps() == 2 and L1.optimal_steps() == 4
    best0, best1 = 1 - 0.9 * 2 / 250, 1 - 0.9 * 4 / 250
    check(oracle_regret(rollout, CTX), [best0 - 0.4, best1 - 0.6])
    # Under the lava setting's reward the optimum is +1 minus 0.01 per step before the goal step.
    lava_ctx = FitnessContext(gamma=CTX.gamma, lam=CTX.lam, max_steps=250, reward="lava_paper")
    check(oracle_regret(rollout, lava_ctx), [(1 - 0.01) - 0.4, (1 - 0.03) - 0.6])


def test_needs_advantages():
    with pytest.raises(ValueError, match="compute_gae"):
        pvl(make_rollout(), CTX)


def test_all_registered_functions_meet_the_contract(rollout):
    for name in FITNESS.names():
        out = get_fitness(name)(rollout, CTX)
        assert out.dtype == np.float64 and out.shape == (3,) and not np.isnan(out).any()
        assert out[2] == -np.inf


def test_registry_names_and_unknown_error():
    assert FITNESS.names() == ["l1", "learnability", "maxmc", "oracle_regret", "pvl"]
    assert get_fitness("pvl") is pvl
    with pytest.raises(ValueError, match=r"^unknown fitness 'regret'; known: l1, learnability, maxmc, "
                                         r"oracle_regret, pvl; or module:function$"):
        get_fitness("regret")


def test_module_function_loading(tmp_path, monkeypatch, rollout):
    (tmp_path / "my_fitness_plugin.py").write_text(textwrap.dedent("""
        import numpy as np
        def episode_count(rollout, ctx):
            rows = rollout.complete_episodes()
            return np.bincount(rollout.ep_level[rows], minlength=len(rollout.levels)).astype(np.float64)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    fn = get_fitness("my_fitness_plugin:episode_count")
    np.testing.assert_array_equal(fn(rollout, CTX), [2.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="has no attribute 'nope'"):
        get_fitness("my_fitness_plugin:nope")
    with pytest.raises(ValueError, match="cannot import module 'no_such_module_xyz'"):
        get_fitness("no_such_module_xyz:f")
    sys.modules.pop("my_fitness_plugin", None)
