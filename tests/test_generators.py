import textwrap

import numpy as np
import pytest

from evo_ued import Level, LevelError
from evo_ued.levels.generators import GENERATORS, dr, empty, get_generator, jaxued, lava_binomial, lava_empty, lava_uniform


def sample(gen, n, seed=0, **kw):
    r = np.random.default_rng(seed)
    return [gen(r, **kw) for _ in range(n)]


def test_empty_room():
    levels = sample(empty, 3000)
    assert all(lv.size == (15, 15) and lv.num_walls() == 0 and lv.num_lava() == 0 for lv in levels)
    for lv in levels:
        lv.validate()
    goals = {lv.goal for lv in levels}
    assert len(goals) > 160  # nearly all 169 interior cells
    dirs = np.bincount([lv.agent_dir for lv in levels], minlength=4)
    assert np.all(np.abs(dirs - 750) < 110)
    assert empty(np.random.default_rng(0), size=7).size == (7, 7)


def test_dr_follows_the_adversary_action_sequence():
    for seed in range(300):
        lv = dr(np.random.default_rng(seed))
        lv.validate()
        # The same draws: 62 interior locations; the first also sets the block count.
        locs = np.random.default_rng(seed).integers(169, size=62)
        n = int(locs[0]) * 60 // 169
        xy = [(int(l % 13 + 1), int(l // 13 + 1)) for l in locs]
        assert lv.goal == xy[n]  # the goal overwrites a wall
        if xy[n + 1] != xy[n]:
            assert lv.agent == xy[n + 1]
        expected = set(xy[:n]) - {lv.goal, lv.agent}
        got = {(int(x), int(y)) for y, x in np.argwhere(lv.walls[1:-1, 1:-1]) + 1}
        assert got == expected


def test_dr_block_counts():
    levels = sample(dr, 3000, seed=1)
    walls = np.array([lv.num_walls() for lv in levels])
    assert walls.max() <= 59 and walls.max() >= 50
    # n = 0 for 3 of 169 first locations; then only the goal and agent exist.
    assert abs(np.mean(walls == 0) - 3 / 169) < 0.01
    assert 23 < walls.mean() < 28  # ~29.3 attempts on average, fewer distinct cells, goal/agent clear walls


def test_lava_generators():
    for gen in (lava_empty, lava_binomial, lava_uniform):
        for lv in sample(gen, 200):
            lv.validate()
            assert lv.size == (9, 9) and lv.num_walls() == 0
    assert all(lv.num_lava() == 0 for lv in sample(lava_empty, 50))
    binom = np.array([lv.num_lava() for lv in sample(lava_binomial, 2000, seed=2)])
    assert binom.max() <= 20 and 7.5 < binom.mean() < 9.5  # 10 hits on average, some repeated or under goal/agent
    unif = np.array([lv.num_lava() for lv in sample(lava_uniform, 4200, seed=3)])
    counts = np.bincount(unif, minlength=21)
    assert counts.size == 21 and np.all(np.abs(counts - 200) < 60)


def test_registry_and_plugins(tmp_path, monkeypatch):
    assert GENERATORS.names() == ["dr", "empty", "jaxued", "lava_binomial", "lava_empty", "lava_uniform"]
    assert get_generator("dr") is dr
    with pytest.raises(ValueError, match=r"^unknown generator 'maze'; known: dr, empty, jaxued, lava_binomial, "
                                         r"lava_empty, lava_uniform; or module:function$"):
        get_generator("maze")
    (tmp_path / "my_gen_plugin.py").write_text(textwrap.dedent("""
        from evo_ued import Level
        def corner(rng, size=15, **kw):
            return Level.empty(size, agent=(1, 1))
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    lv = get_generator("my_gen_plugin:corner")(np.random.default_rng(0), size=6)
    assert lv == Level.empty(6)


def test_bad_size():
    with pytest.raises(LevelError, match="size"):
        dr(np.random.default_rng(0), size=3)


def test_jaxued_places_walls_then_agent_then_goal():
    for seed in range(200):
        lv = jaxued(np.random.default_rng(seed))
        lv.validate()
        rng = np.random.default_rng(seed)
        locs = rng.integers(169, size=25)
        walls = {(int(l % 13 + 1), int(l // 13 + 1)) for l in locs}
        got = {(int(x), int(y)) for y, x in np.argwhere(lv.walls[1:-1, 1:-1]) + 1}
        assert got == walls  # agent and goal go on free cells: no wall is removed
        assert lv.agent not in walls and lv.goal not in walls and lv.agent != lv.goal
    mean_walls = np.mean([jaxued(np.random.default_rng(s)).num_walls() for s in range(400)])
    assert abs(mean_walls - 169 * (1 - (168 / 169) ** 25)) < 0.3  # 23.3 distinct cells of 25 placements
    with pytest.raises(LevelError, match="no free cell"):
        jaxued(np.random.default_rng(0), size=4, placements=200)
