import textwrap

import numpy as np
import pytest
from deap import algorithms, base
from hypothesis import given, settings, strategies as st

from evo_ued import Level
from evo_ued.levels.individual import make_individual
from evo_ued.operators import (EDITORS, OPERATORS, add, add_cell, add_lava, edit, edit_original, edit_paper,
                               get_editor, get_operator, move_agent, move_goal, remove, remove_cell, remove_lava)

ALL_OPS = [add, remove, add_cell, remove_cell, move_goal, move_agent, add_lava, remove_lava]


def rng(seed=0):
    return np.random.default_rng(seed)


def border_ok(lv: Level) -> bool:
    inner = lv.walls.copy()
    inner[1:-1, 1:-1] = False
    return bool(inner[0].all() and inner[-1].all() and inner[:, 0].all() and inner[:, -1].all())


def test_add_hits_the_only_free_cell_then_does_nothing():
    lv = Level.from_text("#####\n#>###\n#G###\n###.#\n#####\n")
    assert lv.free_cells().sum() == 1
    out = add(lv, rng())
    assert out == (lv,) and out[0] is lv
    assert lv.walls[3, 3] and lv.free_cells().sum() == 0
    before = lv.copy()
    for op in (add, move_goal, move_agent, add_lava, remove_lava):
        op(lv, rng())
    assert lv == before


def test_remove_clears_interior_walls_only():
    lv = Level.from_text("#####\n#>..#\n#.#.#\n#..G#\n#####\n")
    remove(lv, rng())
    assert lv.num_walls() == 0 and border_ok(lv)
    before = lv.copy()
    remove(lv, rng())  # no interior wall left: unchanged
    assert lv == before


def test_move_goal_and_agent_land_on_free_cells():
    lv = Level.from_text("#####\n#>.##\n#.###\n###G#\n#####\n")
    move_goal(lv, rng(1))
    assert lv.goal in [(2, 1), (1, 2)]
    old_goal = lv.goal
    move_agent(lv, rng(2))
    assert lv.agent != old_goal and not lv.walls[lv.agent[1], lv.agent[0]]
    assert lv.agent_dir == 0


def test_lava_ops():
    lv = Level.empty(5)
    for seed in range(3):
        add_lava(lv, rng(seed))
    assert 1 <= lv.num_lava() <= 3 and lv.num_walls() == 0
    lv.validate()
    while lv.num_lava():
        remove_lava(lv, rng())
    assert lv == Level.empty(5)


def test_add_is_uniform_over_free_cells():
    counts = np.zeros((5, 5))
    r = rng(3)
    for _ in range(3500):
        lv = Level.empty(5)  # 9 interior cells, 7 free
        add(lv, r)
        counts += lv.walls
    inner = counts[1:-1, 1:-1]
    assert inner[1 - 1, 1 - 1] == 0 and inner[3 - 1, 3 - 1] == 0  # agent (1,1) and goal (3,3)
    free = inner[inner > 0]
    assert free.size == 7 and np.all(np.abs(free - 500) < 90)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size=st.integers(4, 9), n=st.integers(1, 60))
def test_random_op_sequences_keep_levels_valid(seed, size, n):
    r = rng(seed)
    lv = make_individual(Level.empty(size), uid=1)
    lv.fitness.values = (0.5,)
    for i in r.integers(len(ALL_OPS), size=n):
        ALL_OPS[i](lv, r)
        lv.validate()
        assert border_ok(lv)
    assert lv.fitness.values == (0.5,)  # never touched


def test_edit_applies_num_edits_operators():
    calls = []

    def counting(ind, rng, **kw):
        calls.append(ind)
        return (ind,)

    lv = Level.empty(15)
    edit(lv, rng(), operators=[counting, "add"], num_edits=200)
    assert 60 < len(calls) < 140 and lv.num_walls() == 200 - len(calls)
    lv = Level.empty(15)
    edit(lv, rng(), operators="add", num_edits=5)
    assert lv.num_walls() == 5
    before = lv.copy()
    edit(lv, rng(), operators=["add"], num_edits=0)
    assert lv == before
    with pytest.raises(ValueError, match="unknown operator 'teleport'"):
        edit(lv, rng(), operators=["teleport"])


def test_edit_original_follows_the_drawn_cells_and_actions():
    for seed in range(200):
        lv = Level.empty(15, goal=(7, 7), agent=(1, 1))
        for _ in range(5):
            edit_original(lv, rng(seed + 1000))  # some walls to clear
        base_lv = lv.copy()
        edit_original(lv, rng(seed))
        lv.validate()
        # Replay the same draws: 5 cells with replacement -> unique set, then one action each.
        r = rng(seed)
        locs = np.unique(r.integers(169, size=5))
        actions = r.integers(3, size=locs.size)
        cells = [(int(l % 13 + 1), int(l // 13 + 1)) for l in locs]
        goal_edits = [c for c, a in zip(cells, actions) if a == 2]
        for (x, y), a in zip(cells, actions):
            assert lv.walls[y, x] == (a == 0)
        if goal_edits:
            assert lv.goal == goal_edits[-1]
        elif base_lv.goal not in cells:
            assert lv.goal == base_lv.goal
        if base_lv.agent not in cells:  # otherwise it was re-placed at random (validate() checked it)
            assert lv.agent == base_lv.agent
        changed = {(int(x), int(y)) for y, x in np.argwhere(lv.walls != base_lv.walls)}
        assert changed <= set(cells)
        assert lv.agent_dir == base_lv.agent_dir


def test_edit_original_action_frequencies():
    r = rng(7)
    walls = 0
    for _ in range(600):
        lv = Level.empty(15)
        edit_original(lv, r, num_edits=1)
        walls += lv.num_walls()
    assert abs(walls / 600 - 1 / 3) < 0.07


def test_edit_original_on_a_tiny_full_grid_stays_valid():
    r = rng(0)
    for _ in range(300):
        lv = Level.from_text("####\n#>G#\n#..#\n####\n")
        edit_original(lv, r, num_edits=8)
        lv.validate()


def test_deap_varand_with_the_editor():
    from deap import tools

    toolbox = base.Toolbox()
    toolbox.register("mutate", edit, rng=rng(4), num_edits=3)
    toolbox.register("mate", tools.cxOnePoint)  # unused: cxpb = 0
    pop = [make_individual(Level.empty(15), uid=i) for i in range(4)]
    for ind in pop:
        ind.fitness.values = (1.0,)
    offspring = algorithms.varAnd(pop, toolbox, cxpb=0.0, mutpb=1.0)
    assert all(p.num_walls() == 0 and p.fitness.valid for p in pop)  # parents untouched (cloned)
    assert all(not o.fitness.valid for o in offspring)
    assert any(o != p for o, p in zip(offspring, pop))


def test_registries(tmp_path, monkeypatch):
    assert OPERATORS.names() == sorted(["add", "remove", "add_cell", "remove_cell", "move_goal", "move_agent",
                                        "add_lava", "remove_lava"])
    assert EDITORS.names() == ["flip", "original", "paper", "random_ops"]
    assert get_editor("random_ops") is edit and get_editor("original") is edit_original
    assert get_editor("paper") is edit_paper
    assert get_operator("move_goal") is move_goal
    with pytest.raises(ValueError, match=r"^unknown operator 'x'; known: add, add_cell, add_lava, move_agent, "
                                         r"move_goal, remove, remove_cell, remove_lava; or module:function$"):
        get_operator("x")
    (tmp_path / "my_op_plugin.py").write_text(textwrap.dedent("""
        def turn(ind, rng, **kw):
            ind.agent_dir = (ind.agent_dir + 1) % 4
            return (ind,)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    lv = Level.empty(6)
    edit(lv, rng(), operators=["my_op_plugin:turn"], num_edits=3)
    assert lv.agent_dir == 3
