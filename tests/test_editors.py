"""The editors' per-step semantics on hand-made levels and their drift in walls against the derivation
in docs/editors.md."""

from __future__ import annotations

import numpy as np
import pytest

from evo_ued import Level
from evo_ued.operators import add_cell, edit, edit_flip, edit_original, edit_paper, remove_cell

WALL, FLOOR, GOAL = 0, 1, 2

ROOM7 = "#######\n#>....#\n#.....#\n#.....#\n#.....#\n#....G#\n#######\n"  # agent (1,1), goal (5,5)


class ScriptedRng:
    """Answers ``integers`` from a script: the paper editor's 5 cells, then its 5 actions, then the
    indices of any uniformly random free cells it asks for (in row-major order of the free cells)."""

    def __init__(self, steps: list[tuple[tuple[int, int], int]], places: tuple[int, ...] = (), width: int = 7):
        iw = width - 2
        self.script = [np.array([(y - 1) * iw + (x - 1) for (x, y), _ in steps]),
                       np.array([a for _, a in steps]), *places]

    def integers(self, high, size=None):
        out = self.script.pop(0)
        assert np.all(np.asarray(out) < high)
        return out


def paper(steps, places=()):
    lv = Level.from_text(ROOM7)
    r = ScriptedRng(steps, places)
    edit_paper(lv, r)
    assert r.script == [], "every scripted draw is used"
    lv.validate()
    return lv


def walls_of(lv: Level) -> set[tuple[int, int]]:
    return {(int(x), int(y)) for y, x in np.argwhere(lv.walls[1:-1, 1:-1]) + 1}


def test_paper_plain_steps():
    lv = paper([((2, 1), WALL), ((3, 1), WALL), ((4, 1), WALL), ((2, 1), FLOOR), ((3, 3), GOAL)])
    assert walls_of(lv) == {(3, 1), (4, 1)} and lv.goal == (3, 3) and lv.agent == (1, 1) and lv.agent_dir == 0


def test_paper_goal_onto_a_wall_clears_it():
    lv = paper([((2, 2), WALL), ((2, 2), GOAL), ((3, 3), WALL), ((4, 4), WALL), ((2, 4), FLOOR)])
    assert walls_of(lv) == {(3, 3), (4, 4)} and lv.goal == (2, 2)


def test_paper_wall_replaces_the_goal_which_the_fourth_step_relocates():
    # Step 4 relocates the lost goal to its own cell whatever its action; step 5 acts normally.
    lv = paper([((5, 5), WALL), ((2, 2), WALL), ((3, 3), FLOOR), ((4, 4), WALL), ((2, 3), WALL)])
    assert walls_of(lv) == {(5, 5), (2, 2), (2, 3)} and lv.goal == (4, 4) and lv.agent == (1, 1)


def test_paper_both_lost_goal_relocated_first_then_agent():
    # Floor on the agent before the final two steps removes it (only the final two make it void).
    lv = paper([((5, 5), WALL), ((1, 1), FLOOR), ((3, 3), WALL), ((4, 4), GOAL), ((2, 2), WALL)])
    assert walls_of(lv) == {(5, 5), (3, 3)} and lv.goal == (4, 4) and lv.agent == (2, 2)


def test_paper_floor_on_goal_or_agent_in_the_final_two_steps_is_void():
    lv = paper([((2, 2), WALL), ((2, 3), WALL), ((2, 4), WALL), ((1, 1), FLOOR), ((5, 5), FLOOR)])
    assert walls_of(lv) == {(2, 2), (2, 3), (2, 4)} and lv.goal == (5, 5) and lv.agent == (1, 1)


def test_paper_wall_on_the_agent_in_step_four_is_relocated_in_step_five():
    lv = paper([((2, 2), WALL), ((2, 2), FLOOR), ((2, 2), WALL), ((1, 1), WALL), ((3, 4), FLOOR)])
    assert walls_of(lv) == {(2, 2), (1, 1)} and lv.agent == (3, 4) and lv.agent_dir == 0


def test_paper_a_loss_in_the_last_step_is_void():
    for action in (WALL, FLOOR):
        lv = paper([((2, 2), FLOOR)] * 4 + [((1, 1), action)])
        assert lv == Level.from_text(ROOM7)
    lv = paper([((2, 2), FLOOR)] * 4 + [((1, 1), GOAL)])  # the goal would replace the agent: void too
    assert lv == Level.from_text(ROOM7)


def test_paper_goal_onto_the_agent_relocates_the_agent():
    lv = paper([((2, 2), WALL), ((1, 1), GOAL), ((3, 3), WALL), ((4, 2), FLOOR), ((4, 3), WALL)])
    assert lv.goal == (1, 1) and lv.agent == (4, 2) and walls_of(lv) == {(2, 2), (3, 3), (4, 3)}


def test_paper_relocation_onto_a_wall_or_the_other_object_takes_a_random_free_cell():
    # Step 4 would put the goal on the wall at (2, 1): the first free cell in row-major order instead.
    lv = paper([((2, 1), WALL), ((5, 5), WALL), ((3, 3), FLOOR), ((2, 1), WALL), ((4, 4), WALL)], places=(0,))
    assert lv.goal == (3, 1) and walls_of(lv) == {(2, 1), (5, 5), (4, 4)}
    # Step 4 would put the goal on the agent.
    lv = paper([((5, 5), WALL), ((2, 2), WALL), ((3, 3), WALL), ((1, 1), FLOOR), ((4, 4), WALL)], places=(0,))
    assert lv.goal == (2, 1) and lv.agent == (1, 1)


def test_paper_on_tiny_and_crowded_levels_stays_valid():
    r = np.random.default_rng(0)
    for text in ("####\n#>G#\n#..#\n####\n", "#####\n#>###\n#G###\n###.#\n#####\n"):
        for n in (0, 1, 2, 3, 5, 9):
            for _ in range(200):
                lv = Level.from_text(text)
                edit_paper(lv, r, num_edits=n)
                lv.validate()


def test_cell_operators_act_only_on_their_cell_kind():
    # Interior: agent, goal, one wall, one floor; each draw is one of the four cells.
    base = Level.from_text("####\n#>G#\n#.##\n####\n")
    r = np.random.default_rng(1)
    seen_add, seen_remove = set(), set()
    for _ in range(400):
        lv = base.copy()
        add_cell(lv, r)
        lv.validate()
        seen_add.add(lv.num_walls())
        assert lv.goal == base.goal and lv.agent == base.agent
        lv = base.copy()
        remove_cell(lv, r)
        seen_remove.add(lv.num_walls())
    assert seen_add == {1, 2} and seen_remove == {0, 1}
    n_add = sum(add_cell(base.copy(), r)[0].num_walls() == 2 for _ in range(4000))
    assert abs(n_add / 4000 - 0.25) < 0.03  # 1 of 4 interior cells is floor


# ----------------------------------------------------------------- drift in walls

N = 13 * 13  # interior cells of the 15x15 mazes


def half_full() -> Level:
    lv = Level.empty(15, goal=(13, 13), agent=(1, 1))
    lv.walls[1:-1, 1:-1] = np.random.default_rng(5).random((13, 13)) < 0.5
    lv.walls[13, 13] = lv.walls[1, 1] = False
    return lv


def drift_cells(w: float, steps: int, p_add: float, p_clear: float, blocked: int = 0) -> float:
    """Expected change in walls after ``steps`` independent uniform-cell edits that make a non-wall
    (not one of ``blocked`` cells) a wall with probability ``p_add`` and clear a wall with ``p_clear``."""
    w0 = w
    for _ in range(steps):
        w += p_add * (N - blocked - w) / N - p_clear * w / N
    return w - w0


def drift_ops(w: int) -> float:
    """add, remove, move_goal drawn uniformly, 5 times: +1 / -1 / 0, remove idle on no wall (exact)."""
    dist = {w: 1.0}
    for _ in range(5):
        nxt: dict[int, float] = {}
        for k, p in dist.items():
            for k2 in (k + 1, max(k - 1, 0), k):
                nxt[k2] = nxt.get(k2, 0.0) + p / 3
        dist = nxt
    return sum(k * p for k, p in dist.items()) - w


UNIQUE5 = N * (1 - (1 - 1 / N) ** 5)  # the original editor's expected number of distinct cells

EDITORS = {
    # name: (editor call, expected drift from walls w); docs/editors.md derives these.
    "paper": (lambda lv, r: edit_paper(lv, r), lambda w: drift_cells(w, 5, 1 / 3, 2 / 3)),
    "original": (lambda lv, r: edit_original(lv, r), lambda w: UNIQUE5 * (1 / 3 - w / N)),
    "random_ops": (lambda lv, r: edit(lv, r, operators="add,remove,move_goal"), drift_ops),
    "cell_ops": (lambda lv, r: edit(lv, r, operators="add_cell,remove_cell,move_goal"),
                 lambda w: drift_cells(w, 5, 1 / 3, 1 / 3, blocked=2)),
    # Each edit flips one of the N - 2 cells off the agent and goal with prob. 1/3 (exact, linear in w).
    "flip": (lambda lv, r: edit_flip(lv, r),
             lambda w: ((N - 2) / 2 - w) * (1 - (1 - 2 / (3 * (N - 2))) ** 5)),
}


@pytest.mark.parametrize("name", list(EDITORS))
@pytest.mark.parametrize("start", ["empty", "half"])
def test_measured_drift_matches_the_derivation(name, start):
    editor, expected = EDITORS[name]
    base = Level.empty(15) if start == "empty" else half_full()
    r = np.random.default_rng(11)
    deltas = []
    for _ in range(6000):
        lv = base.copy()
        editor(lv, r)
        deltas.append(lv.num_walls() - base.num_walls())
    measured = float(np.mean(deltas))
    se = float(np.std(deltas)) / np.sqrt(len(deltas))
    # The derivations ignore goal/agent relocations and void steps (O(2/N) per step).
    assert abs(measured - expected(base.num_walls())) < 4 * se + 0.03, (measured, expected(base.num_walls()))


NOOP, FLIP, MOVE_GOAL = 0, 1, 2


class ListRng:
    """Answers each ``integers`` call with the next scripted value, checking it is below ``high``."""

    def __init__(self, *answers):
        self.answers = list(answers)

    def integers(self, high, size=None):
        out = self.answers.pop(0)
        assert np.all(np.asarray(out) < high)
        return np.asarray(out)


def flip(kinds, picks, text=ROOM7):
    """``edit_flip`` on ``text`` with scripted kinds and, per flip or goal move, the index of the chosen
    cell among the allowed ones in row-major order."""
    lv = Level.from_text(text)
    r = ListRng(np.array(kinds), *picks)
    edit_flip(lv, r, num_edits=len(kinds))
    assert r.answers == [], "every scripted draw is used"
    lv.validate()
    return lv


def test_flip_noop_flip_and_goal_move_by_hand():
    # Interior cells other than agent (1,1) and goal (5,5), row-major: (2,1) is index 0, (1,2) index 4.
    lv = flip([NOOP, FLIP, FLIP], [0, 4])
    assert walls_of(lv) == {(2, 1), (1, 2)} and lv.goal == (5, 5) and lv.agent == (1, 1) and lv.agent_dir == 0
    # Flipping (2,1) twice gives the floor back.
    lv = flip([FLIP, FLIP], [0, 0])
    assert walls_of(lv) == set()
    # The goal moves to a free cell: with (2,1) a wall the free cells start (3,1), (4,1), (5,1), (1,2).
    lv = flip([FLIP, MOVE_GOAL], [0, 3])
    assert walls_of(lv) == {(2, 1)} and lv.goal == (1, 2)


def test_flip_never_touches_agent_or_goal_and_clears_lava():
    text = "#####\n#>L.#\n#..G#\n#####\n"   # agent (1,1), lava (2,1), goal (3,2)
    lv = flip([FLIP], [0])                   # default room: (2,1) becomes a wall
    assert walls_of(lv) == {(2, 1)}
    lv = flip([FLIP], [0], text)             # the lava cell is the first allowed: it becomes a wall
    assert lv.walls[1, 2] and not lv.lava[1, 2]
    rng = np.random.default_rng(0)
    for _ in range(200):
        lv = Level.from_text(ROOM7)
        edit_flip(lv, rng, num_edits=20)
        lv.validate()
        assert lv.agent == (1, 1) and not lv.walls[lv.goal[1], lv.goal[0]]


def test_flip_goal_move_without_a_free_cell_is_a_noop():
    lv = flip([MOVE_GOAL], [], "####\n#>G#\n####\n####\n")
    assert lv.goal == (2, 1)
