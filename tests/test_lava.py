"""The lava setting (paper section 4.1): generators, full observation, lava semantics, held-out sets,
the full-view student, and (slow) an ACCEL run whose population grows lava while the student keeps up."""

from __future__ import annotations

import gymnasium
import minigrid  # noqa: F401  (registers MiniGrid-* ids)
import numpy as np
import pytest
import torch
from minigrid.wrappers import FullyObsWrapper
from scipy import stats as sps

from evo_ued.levels import heldout
from evo_ued.config import preset_config, validate
from evo_ued.envs import BatchedMaze, to_minigrid
from evo_ued.student.evaluate import evaluate
from evo_ued.levels.generators import lava_binomial, lava_empty, lava_uniform
from evo_ued.levels.level import Level
from evo_ued.algorithms.learner import make_student
from evo_ued.student import Student

SIZE = 9
CELLS = (SIZE - 2) ** 2  # 49 interior cells
FORWARD, LEFT, RIGHT = 2, 0, 1


def _goal_agent_never_lava(levels: list[Level]) -> None:
    for lv in levels:
        assert lv.goal != lv.agent
        assert not lv.lava[lv.goal[1], lv.goal[0]] and not lv.lava[lv.agent[1], lv.agent[0]]
        assert not lv.lava[lv.walls].any()
        lv.validate()


# ----------------------------------------------------------------------------- generators
def test_lava_empty_has_no_lava_and_random_poses():
    levels = [lava_empty(np.random.default_rng(s)) for s in range(600)]
    assert all(lv.size == (SIZE, SIZE) and lv.num_lava() == 0 and lv.num_walls() == 0 for lv in levels)
    _goal_agent_never_lava(levels)
    # goal and agent each cover the whole interior; all four start directions occur
    assert len({lv.goal for lv in levels}) == CELLS and len({lv.agent for lv in levels}) == CELLS
    assert {lv.agent_dir for lv in levels} == {0, 1, 2, 3}


def binomial_lava_moments(placements: int = 20, cells: int = CELLS, excluded: int = 2) -> tuple[float, float]:
    """Exact mean and variance of lava_binomial's lava count.

    Each of the ``placements`` draws puts lava on a given cell with probability q = 1/(2 * cells)
    (uniform cell, fair coin), independently, so a cell is lava with p1 = 1 - (1 - q)^k and two given
    cells both are with p2 = 1 - 2(1 - q)^k + (1 - 2q)^k. The goal and agent cells (``excluded``) are
    cleared, leaving m = cells - excluded cells: E = m p1, Var = m p1 + m(m - 1) p2 - E^2.
    """
    q = 1.0 / (2 * cells)
    k = placements
    p1 = 1 - (1 - q) ** k
    p2 = 1 - 2 * (1 - q) ** k + (1 - 2 * q) ** k
    m = cells - excluded
    mean = m * p1
    return mean, m * p1 + m * (m - 1) * p2 - mean ** 2


def test_binomial_moments_formula_by_enumeration():
    # The formula against brute-force enumeration on a tiny case: 3 cells, 2 placements, 1 excluded.
    # Outcomes per placement: (cell, coin) with 6 equally likely values.
    counts = []
    for a in range(6):
        for b in range(6):
            lava = {p // 2 for p in (a, b) if p % 2 == 0}
            lava.discard(0)  # cell 0 plays the goal
            counts.append(len(lava))
    mean, var = binomial_lava_moments(placements=2, cells=3, excluded=1)
    assert mean == pytest.approx(np.mean(counts), abs=1e-12)
    assert var == pytest.approx(np.var(counts), abs=1e-12)


def test_lava_binomial_count_distribution():
    n = 3000
    levels = [lava_binomial(np.random.default_rng(s)) for s in range(n)]
    _goal_agent_never_lava(levels)
    counts = np.array([lv.num_lava() for lv in levels], dtype=np.float64)
    mean, var = binomial_lava_moments()
    assert mean == pytest.approx(8.716, abs=1e-3)  # well below Binomial(20, 1/2)'s 10: collisions and skips
    assert counts.max() <= 20
    se_mean = np.sqrt(var / n)
    assert abs(counts.mean() - mean) < 4 * se_mean, (counts.mean(), mean)
    # The sample variance's standard error is about var * sqrt(2 / n) (near-normal counts): 5 of them.
    assert abs(counts.var(ddof=1) - var) < 5 * var * np.sqrt(2 / n), (counts.var(ddof=1), var)
    # Binomial(20, 1/2) without collisions (mean 10, var 5) is far outside the tolerance
    assert abs(counts.mean() - 10) > 20 * se_mean


def test_lava_uniform_count_distribution():
    # Tiles go on distinct cells other than goal and agent (47 >= 20), so there are no collisions:
    # the count is exactly uniform on 0..20.
    n = 3150
    levels = [lava_uniform(np.random.default_rng(s)) for s in range(n)]
    _goal_agent_never_lava(levels)
    counts = np.array([lv.num_lava() for lv in levels])
    freq = np.bincount(counts, minlength=21)
    assert len(freq) == 21 and freq.min() > 0
    assert sps.chisquare(freq).pvalue > 1e-4
    assert abs(counts.mean() - 10) < 4 * np.sqrt((21 ** 2 - 1) / 12 / n)
    # lava cells are uniform over the interior (each cell's lava share is near 1/49 of all tiles)
    per_cell = np.sum([lv.lava[1:-1, 1:-1] for lv in levels], axis=0).ravel()
    assert sps.chisquare(per_cell).pvalue > 1e-4


# ----------------------------------------------------------------------------- full observation
def random_lava_level(rng: np.random.Generator) -> Level:
    return lava_uniform(rng)


@pytest.mark.parametrize("seed", range(3))
def test_full_observation_equals_minigrid_fully_obs_wrapper(seed):
    rng = np.random.default_rng(100 + seed)
    levels = [random_lava_level(rng) for _ in range(6)]
    max_steps = 30
    env = BatchedMaze(levels, max_steps=max_steps, observation="full", reward="minigrid")
    refs = [FullyObsWrapper(to_minigrid(lv, max_steps=max_steps)) for lv in levels]
    obs = env.reset()
    ref_obs = [r.reset()[0] for r in refs]
    assert obs["image"].shape == (6, SIZE, SIZE, 3)
    for t in range(80):
        for i, ro in enumerate(ref_obs):
            np.testing.assert_array_equal(obs["image"][i], ro["image"], err_msg=f"step {t} env {i}")
            assert obs["direction"][i] == ro["direction"]
            x, y = env.agent_pos[i]
            assert tuple(obs["image"][i, x, y]) == (10, 0, obs["direction"][i])  # the agent cell
        # mostly moves, so that episodes end in lava, at the goal and by time-out
        actions = rng.choice(7, size=6, p=[0.2, 0.2, 0.5, 0.025, 0.025, 0.025, 0.025])
        obs, reward, term, trunc = env.step(actions)
        for i, r in enumerate(refs):
            ro, rr, rt, rtr, _ = r.step(int(actions[i]))
            assert reward[i] == np.float32(rr) and term[i] == rt and trunc[i] == (rtr and not rt)
            ref_obs[i] = r.reset()[0] if (rt or rtr) else ro


# ----------------------------------------------------------------------------- lava semantics
def corridor(lava_at: tuple[int, int] | None = (3, 1), goal: tuple[int, int] = (7, 1)) -> Level:
    """Agent at (1, 1) facing east on the top row of an empty 9x9 room."""
    lv = Level.empty(SIZE, goal=goal, agent=(1, 1), agent_dir=0)
    if lava_at is not None:
        lv.lava[lava_at[1], lava_at[0]] = True
    return lv.validate()


def test_stepping_into_lava_terminates_with_zero_reward_as_minigrid():
    lv = corridor()
    env = BatchedMaze([lv], max_steps=100, reward="minigrid", observation="full")
    ref = to_minigrid(lv, max_steps=100)
    env.reset(), ref.reset()
    _, r, term, trunc = env.step(np.array([FORWARD]))
    _, rr, rt, rtr, _ = ref.step(FORWARD)
    assert (r[0], term[0], trunc[0]) == (0.0, False, False) == (rr, rt, rtr)
    _, r, term, trunc = env.step(np.array([FORWARD]))  # into the lava at (3, 1)
    _, rr, rt, rtr, _ = ref.step(FORWARD)
    assert rt and not rtr and rr == 0 and tuple(ref.unwrapped.agent_pos) == (3, 1)  # MiniGrid: dead on the lava
    assert term[0] and not trunc[0] and r[0] == 0.0
    # auto-reset: the returned episode starts again at the start pose
    assert tuple(env.agent_pos[0]) == (1, 1) and env.step_count[0] == 0


def test_lava_paper_reward_by_hand():
    # +1 on the step that reaches the goal, -0.01 on every other step: turns, no-ops, lava, time-out.
    env = BatchedMaze([corridor(lava_at=None, goal=(4, 1))], max_steps=100, reward="lava_paper", observation="full")
    env.reset()
    rewards = []
    for a in (LEFT, RIGHT, 5, FORWARD, FORWARD):
        _, r, term, _ = env.step(np.array([a]))
        rewards.append(float(r[0]))
        assert not term[0]
    _, r, term, _ = env.step(np.array([FORWARD]))  # (3, 1) -> goal (4, 1)
    assert term[0] and r[0] == np.float32(1.0)
    np.testing.assert_allclose(rewards, [-0.01] * 5, rtol=0, atol=1e-9)
    assert sum(rewards) + float(r[0]) == pytest.approx(0.95, abs=1e-6)  # 1 - 0.01 * 5

    env = BatchedMaze([corridor(lava_at=(2, 1))], max_steps=100, reward="lava_paper", observation="full")
    env.reset()
    _, r, term, trunc = env.step(np.array([FORWARD]))
    assert term[0] and not trunc[0] and r[0] == np.float32(-0.01)  # death costs only the step

    env = BatchedMaze([corridor()], max_steps=3, reward="lava_paper", observation="full")
    env.reset()
    out = [env.step(np.array([LEFT])) for _ in range(3)]
    assert [float(o[1][0]) for o in out] == pytest.approx([-0.01] * 3)
    assert [bool(o[3][0]) for o in out] == [False, False, True] and not any(o[2][0] for o in out)


def test_lava_paper_reward_differs_from_minigrid_only_in_value():
    # Same dynamics and flags under both rewards on random lava levels and random actions.
    rng = np.random.default_rng(7)
    levels = [random_lava_level(rng) for _ in range(8)]
    a = BatchedMaze(levels, max_steps=20, reward="minigrid", observation="full")
    b = BatchedMaze(levels, max_steps=20, reward="lava_paper", observation="full")
    a.reset(), b.reset()
    for _ in range(60):
        acts = rng.integers(0, 3, size=8)
        oa, ra, ta, tra = a.step(acts)
        ob, rb, tb, trb = b.step(acts)
        np.testing.assert_array_equal(oa["image"], ob["image"])
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(tra, trb)
        goal = ra > 0
        np.testing.assert_array_equal(rb[goal], 1.0)
        np.testing.assert_allclose(rb[~goal], -0.01)


# ----------------------------------------------------------------------------- held-out lava sets
def test_lava_names_and_settings():
    assert heldout.names("lava") == ["LavaEmpty", "Lava10Tiles", "Lava20Tiles", "LavaCrossingS9N1"]
    assert list(heldout.LAVA_EVAL) == heldout.names("lava")
    assert "LavaEmpty" not in heldout.names() and heldout.names() == heldout.names("maze")
    with pytest.raises(ValueError, match="unknown held-out setting 'cars'; allowed: maze, lava"):
        heldout.names("cars")
    for name in heldout.names("lava"):
        m = heldout.get(name)
        assert m.setting == "lava" and m.size == SIZE and m.procedural
    for name in heldout.names():
        assert heldout.get(name).setting == "maze"
    assert heldout.get("minigrid-lavacrossings9n1-v0").name == "LavaCrossingS9N1"
    assert heldout.get("10tiles").name == "Lava10Tiles"
    # the lava presets' eval sets resolve (config.validate looks them up)
    for preset in ("lava-accel", "lava-accel-random", "lava-plr", "lava-plr-binomial", "lava-dr", "lava-dr-uniform",
                   "lava-paired", "lava-minimax"):
        validate(preset_config(preset))


@pytest.mark.parametrize("name,count", [("LavaEmpty", 0), ("Lava10Tiles", 10), ("Lava20Tiles", 20)])
def test_random_lava_sets(name, count):
    m = heldout.get(name)
    assert m.max_steps == 100 == preset_config("lava-accel").max_steps
    levels = m.levels(300, seed=3)
    assert all(lv.size == (SIZE, SIZE) and lv.num_lava() == count and lv.num_walls() == 0 for lv in levels)
    assert all(lv.solvable() for lv in levels)
    _goal_agent_never_lava(levels)
    assert len({lv.goal for lv in levels}) > 40 and {lv.agent_dir for lv in levels} == {0, 1, 2, 3}
    if count:
        assert len(set(levels)) == 300  # distinct layouts
    # seeded: same (n, seed) -> same levels; prefixes agree; another seed differs
    assert m.levels(300, seed=3) == levels and m.levels(50, seed=3) == levels[:50]
    assert m.levels(50, seed=4) != levels[:50]
    assert levels[0].meta["name"] == name and levels[0].meta["max_steps"] == "100"


def test_twenty_tiles_needs_the_solvability_filter():
    # Unfiltered, a 20-tile room is often cut off from its goal; the set only keeps solvable rooms.
    rng = np.random.default_rng(0)
    unsolvable = 0
    for _ in range(500):
        picks = rng.choice(CELLS, size=22, replace=False)
        lv = Level.empty(SIZE, goal=(picks[0] % 7 + 1, picks[0] // 7 + 1), agent=(picks[1] % 7 + 1, picks[1] // 7 + 1))
        lv.lava[picks[2:] // 7 + 1, picks[2:] % 7 + 1] = True
        unsolvable += not lv.solvable()
    assert unsolvable > 25  # > 5% of the draws
    rng = np.random.default_rng(1)
    assert all(heldout.lava_room(SIZE, 20, rng).solvable() for _ in range(200))


def test_lava_room_bad_input():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="num_lava must be an int in \\[0, 47\\]"):
        heldout.lava_room(9, 48, rng)
    with pytest.raises(ValueError, match="size must be an int >= 4"):
        heldout.lava_room(3, 0, rng)
    # A full 4x4 room (2x2 inside: goal, agent, 2 lava) is solvable only with goal and agent adjacent;
    # the redraws find such rooms.
    for _ in range(20):
        lv = heldout.lava_room(4, 2, rng)
        assert lv.solvable() and lv.num_lava() == 2
        assert abs(lv.goal[0] - lv.agent[0]) + abs(lv.goal[1] - lv.agent[1]) == 1


def test_lava_crossing_matches_minigrid():
    m = heldout.get("LavaCrossingS9N1")
    env = gymnasium.make("MiniGrid-LavaCrossingS9N1-v0", disable_env_checker=True)
    assert m.max_steps == env.unwrapped.max_steps == 324
    levels = m.levels(5, seed=11)
    for i, lv in enumerate(levels):
        env.reset(seed=11 if i == 0 else None)
        u = env.unwrapped
        enc = u.grid.encode()[:, :, 0]  # [x, y] object types
        assert lv.size == (u.width, u.height) == (SIZE, SIZE)
        np.testing.assert_array_equal(lv.walls.T, enc == 2)
        np.testing.assert_array_equal(lv.lava.T, enc == 9)
        assert enc[lv.goal] == 8 and lv.agent == tuple(int(v) for v in u.agent_pos) and lv.agent_dir == u.agent_dir
        assert lv.num_lava() == SIZE - 3 and lv.solvable()  # one river with one gap
    env.close()
    assert m.levels(5, seed=11) == levels and m.levels(5, seed=12) != levels


def test_lava_crossing_plays_as_minigrid():
    # The converted level in BatchedMaze and MiniGrid's own env, full view, same actions.
    level = heldout.get("LavaCrossingS9N1").levels(1, seed=5)[0]
    ref = FullyObsWrapper(gymnasium.make("MiniGrid-LavaCrossingS9N1-v0", disable_env_checker=True))
    ro, _ = ref.reset(seed=5)
    env = BatchedMaze([level], max_steps=324, observation="full", reward="minigrid")
    obs = env.reset()
    rng = np.random.default_rng(0)
    for t in range(40):
        np.testing.assert_array_equal(obs["image"][0], ro["image"], err_msg=f"step {t}")
        a = int(rng.choice(3, p=[0.3, 0.3, 0.4]))
        obs, r, term, trunc = env.step(np.array([a]))
        ro, rr, rt, rtr, _ = ref.step(a)
        assert r[0] == np.float32(rr) and term[0] == rt
        if rt or rtr:
            break  # MiniGrid's next reset would draw a new crossing
    ref.close()


# ----------------------------------------------------------------------------- the full-view student
@pytest.mark.parametrize("observation", ["centred", "full"])
def test_full_view_student_on_a_lava_batch(observation):
    cfg = preset_config("lava-accel")
    assert cfg.observation == "centred"
    cfg.observation = observation
    student = make_student(cfg)
    side = 2 * SIZE - 5 if observation == "centred" else SIZE
    assert student.observation == observation and student.spatial == (side, side)
    rng = np.random.default_rng(0)
    env = BatchedMaze([random_lava_level(rng) for _ in range(4)], max_steps=100, observation=observation,
                      reward="lava_paper")
    obs = env.reset()
    state = student.initial_state(4)
    with torch.no_grad():
        for _ in range(5):
            logits, value, state = student.step(torch.from_numpy(obs["image"]), torch.from_numpy(obs["direction"]), state)
            assert logits.shape == (4, 7) and value.shape == (4,)
            obs, *_ = env.step(logits.argmax(-1).numpy())
    with pytest.raises(ValueError, match="does not end in"):
        Student(observation="full", grid_shape=(15, 15)).step(torch.from_numpy(obs["image"]),
                                                             torch.from_numpy(obs["direction"]), state)
    # held-out evaluation runs unchanged on the lava sets
    torch.manual_seed(0)
    results = evaluate(student, heldout.names("lava"), episodes=4, seed=0, reward="lava_paper")
    assert [r.name for r in results] == heldout.names("lava")
    for r, name in zip(results, heldout.names("lava")):
        horizon = heldout.get(name).max_steps
        assert r.episodes == 4 and -0.01 * horizon - 1e-6 <= r.mean_return <= 1.0


# ----------------------------------------------------------------------------- acceptance (slow)
# The measured run's settings (docs/lava.md), staleness included: it predates Table 6's 0.5 in the presets.
ACCEPT = dict(num_envs=16, num_steps=128, capacity=200, threads=1, act_threads=1, seed=0, eval_interval=0,
              image_interval=0, staleness_coef=0.3, ppo={"lr": 1e-3})
ACCEPT_UPDATES = 100
HIGH_FROM = 80       # updates after which the student's return must stay high
PROBE_EVERY = 20     # updates between probes of the population
PROBE_LEVELS = 64


def population_lava(loop) -> float:
    pop = loop.population
    return float(np.mean([pop.individuals[i].num_lava() for i in np.flatnonzero(pop.filled)]))


def probe_population(loop, seed: int) -> tuple[float, float, float]:
    """(mean lava, solved rate, mean return) of one whole episode on each of PROBE_LEVELS levels drawn
    uniformly from the population, with generators of its own so the run is not perturbed.

    The loop's replay metrics count only episodes that *complete* inside a 128-step rollout, which
    over-weights short successes (a 100-step time-out completes at most once per rollout, a 10-step
    success many times), so they are no measure of how well the student plays the population."""
    from evo_ued.student.evaluate import play_episodes

    pop = loop.population
    slots = np.random.default_rng(seed).choice(np.flatnonzero(pop.filled), PROBE_LEVELS)
    levels = [pop.individuals[i] for i in slots]
    rets = play_episodes(loop.student, levels, loop.cfg.max_steps, generator=torch.Generator().manual_seed(seed),
                         reward=loop.cfg.reward)
    return float(np.mean([lv.num_lava() for lv in levels])), float((rets > 0).mean()), float(rets.mean())


@pytest.mark.slow
def test_lava_accel_grows_lava_while_the_student_keeps_solving():
    """lava-accel-random (the random lava editor), scaled down (16 envs x 128 steps, K = 200, lr 1e-3 instead of 1e-4), 100 updates:
    the population's mean lava count rises from 0 past 1.5 tiles, and from update 80 on, while it
    keeps rising, the student solves at least 80 % of whole episodes on levels drawn from the
    population with a return of at least 0.7, and solves held-out empty rooms. Figures: docs/lava.md."""
    from evo_ued.config import apply_overrides
    from evo_ued.algorithms.loop import Loop

    loop = Loop(apply_overrides(preset_config("lava-accel-random"), ACCEPT, "test"))
    assert loop.cfg.observation == "centred"
    sets = ["LavaEmpty", "Lava10Tiles"]
    before = evaluate(loop.student, sets, episodes=64, seed=1, reward="lava_paper")
    lava, solved, returns, probes = [], [], [], []
    while loop.updates < ACCEPT_UPDATES:
        m = loop.cycle().metrics
        if "student/replay_solved" not in m:
            continue
        lava.append(population_lava(loop))
        solved.append(m["student/replay_solved"])
        returns.append(m["student/replay_return"])
        if loop.updates == 1 or loop.updates % PROBE_EVERY == 0:
            probes.append((loop.updates, population_lava(loop), *probe_population(loop, seed=loop.updates)))
    after = evaluate(loop.student, sets, episodes=64, seed=1, reward="lava_paper")
    figures = dict(updates=loop.updates, cycles=loop.cycles, lava_first=lava[0], lava_last=lava[-1],
                   probes=[tuple(round(x, 3) for x in p) for p in probes],
                   replay_solved_first5=np.mean(solved[:5]), replay_solved_last10=np.mean(solved[-10:]),
                   replay_return_first5=np.mean(returns[:5]), replay_return_last10=np.mean(returns[-10:]),
                   before={r.name: (r.solved_rate, round(r.mean_return, 3)) for r in before},
                   after={r.name: (r.solved_rate, round(r.mean_return, 3)) for r in after})
    print(figures)
    # probes: (updates, population lava, probe lava, solved, return)
    assert lava[-1] > lava[0] + 1.5, figures
    late = [p for p in probes if p[0] >= HIGH_FROM]
    assert len(late) >= 2 and late[-1][1] > late[0][1], figures          # lava still rising ...
    assert all(p[3] >= 0.8 and p[4] >= 0.7 for p in late), figures      # ... while the return stays high
    assert probes[0][3] < 0.3 and probes[0][4] < 0.0, figures            # which it was not at the start
    empty_b, empty_a = before[0], after[0]
    assert empty_b.solved_rate < 0.5 and empty_a.solved_rate >= 0.9 and empty_a.mean_return >= 0.8, figures


def test_a_whole_grid_student_refuses_levels_of_another_size_in_one_line(tmp_path):
    from evo_ued.levels.level import LevelError
    from evo_ued.student.network import Student

    student = Student(observation="centred", grid_shape=(9, 9))  # the lava setting's: a 13 x 13 input
    small = tmp_path / "small.txt"
    small.write_text("#####\n#A..#\n#...#\n#..G#\n#####\n")
    with pytest.raises(LevelError, match=r"small.txt: its 5x5 levels give a centred observation of shape \(5, 5, 3\), "
                                         r"and this student reads \(13, 13, 3\)"):
        evaluate(student, [str(small)], 2)
    assert evaluate(student, ["LavaEmpty"], 2)[0].episodes == 2  # its own setting's levels play
