import copy
import pickle

import numpy as np
import pytest

from evo_ued.envs.rewards import optimal_return

from evo_ued import Level, LevelError

ROOM = """\
name: tiny
max_steps: 50
agent_dir: south
######
#A...#
#.##.#
#...G#
######
"""


def test_parse_fields_and_round_trip():
    lv = Level.from_text(ROOM)
    assert lv.size == (6, 5)
    assert lv.agent == (1, 1) and lv.agent_dir == 1 and lv.goal == (4, 3)
    assert lv.num_walls() == 2 and lv.num_lava() == 0
    assert lv.meta == {"name": "tiny", "max_steps": "50", "agent_dir": "south"}
    assert lv.to_text() == ROOM
    assert Level.from_text(lv.to_text()) == lv


def test_arrow_direction_and_lava_round_trip():
    text = "#####\n#<.L#\n#.LG#\n#####\n"
    lv = Level.from_text(text)
    assert lv.agent_dir == 2 and lv.num_lava() == 2
    assert lv.to_text() == text


def test_direction_change_is_written_back():
    lv = Level.from_text(ROOM)
    lv.agent_dir = 3
    assert "agent_dir: north" in lv.to_text()
    assert Level.from_text(lv.to_text()).agent_dir == 3


def test_equality_hash_on_content_not_meta():
    a = Level.from_text(ROOM)
    b = Level.from_text(ROOM.replace("name: tiny", "name: other"))
    assert a == b and hash(a) == hash(b)
    c = a.copy()
    c.walls[2, 2] = False
    assert c != a and a.walls[2, 2]  # copy is independent
    d = a.copy()
    d.agent_dir = 0
    assert d != a


def test_pickle_and_deepcopy():
    a = Level.from_text(ROOM)
    assert pickle.loads(pickle.dumps(a)) == a
    b = copy.deepcopy(a)
    assert b == a and b.walls is not a.walls


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("#####\n#A..#\n#...#\n#####\n", "no goal"),
        ("#####\n#AG.#\n#..G#\n#####\n", "several goals"),
        ("#####\n#A..#\n#..G\n#####\n", "rectangular"),
        ("#####\n#Ax.#\n#..G#\n#####\n", "unknown character 'x' at (x=2, y=1)"),
        ("#####\n.A..#\n#..G#\n#####\n", "missing border"),
        ("###\n#A#\n#G#\n###\n", "size 3x4 out of range"),
        ("#####\n#...#\n#..G#\n#####\n", "no agent"),
        ("#####\n#A.L#\n#...#\n#####\n", "no goal"),
        ("", "no map rows"),
    ],
)
def test_parse_errors_are_one_line(text, fragment):
    with pytest.raises(LevelError) as info:
        Level.from_text(text)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg


def test_validate_names_the_cell():
    lv = Level.from_text(ROOM)
    lv.walls[3, 4] = True
    with pytest.raises(LevelError, match=r"goal on a wall at \(x=4, y=3\)"):
        lv.validate()
    lv = Level.from_text(ROOM)
    lv.lava[3, 4] = True
    with pytest.raises(LevelError, match=r"goal on lava at \(x=4, y=3\)"):
        lv.validate()
    lv = Level.from_text(ROOM)
    lv.walls[1, 1] = True
    with pytest.raises(LevelError, match=r"agent on a wall at \(x=1, y=1\)"):
        lv.validate()


def test_shortest_path_and_solvability():
    lv = Level.from_text(ROOM)
    assert lv.shortest_path() == 5
    blocked = Level.from_text("######\n#A#..#\n##...#\n#...G#\n######\n")
    assert blocked.shortest_path() is None and not blocked.solvable()
    lava_wall = Level.from_text("######\n#A.L.#\n#..L.#\n#..LG#\n######\n")
    assert not lava_wall.solvable()


def test_optimal_steps_counts_turns():
    # Agent facing east at (1,1), goal two cells east: two forwards.
    lv = Level.from_text("######\n#>.G.#\n#....#\n######\n")
    assert lv.optimal_steps() == 2
    assert optimal_return(lv, 10) == pytest.approx(1 - 0.9 * 2 / 10)
    # Facing west: two turns first (either way round), then two forwards.
    lv.agent_dir = 2
    assert lv.optimal_steps() == 4
    # ROOM: agent (1,1) facing south, goal (4,3): down 2, turn left (east), forward 3 = 6.
    assert Level.from_text(ROOM).optimal_steps() == 6
    assert optimal_return(Level.from_text("######\n#A#..#\n##...#\n#...G#\n######\n"), 100) == 0.0
    # Out of time: 6 steps needed, only 5 allowed.
    assert optimal_return(Level.from_text(ROOM), 5) == 0.0


def test_optimal_steps_matches_bruteforce_on_random_levels():
    rng = np.random.default_rng(0)
    for _ in range(30):
        walls = rng.random((7, 8)) < 0.3
        walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
        free = np.argwhere(~walls)
        if len(free) < 2:
            continue
        (gy, gx), (ay, ax) = free[rng.choice(len(free), 2, replace=False)]
        lv = Level(walls, (gx, gy), (ax, ay), int(rng.integers(4)))
        # Brute force: breadth-first over action sequences simulated with MiniGrid's rules.
        frontier = {(ax, ay, lv.agent_dir)}
        seen = set(frontier)
        best = None
        for t in range(1, 60):
            nxt = set()
            for x, y, d in frontier:
                dx, dy = [(1, 0), (0, 1), (-1, 0), (0, -1)][d]
                if (x + dx, y + dy) == (gx, gy):
                    best = t
                    break
                for s in ((x, y, (d + 1) % 4), (x, y, (d - 1) % 4)) + (
                    ((x + dx, y + dy, d),) if not walls[y + dy, x + dx] else ()):
                    if s not in seen:
                        seen.add(s)
                        nxt.add(s)
            if best is not None:
                break
            frontier = nxt
        assert lv.optimal_steps() == best
        assert (lv.shortest_path() is None) == (best is None)


@pytest.mark.parametrize("reward", ["minigrid", "lava_paper"])
def test_optimal_return_equals_the_best_action_sequence_in_the_env(reward):
    """The oracle against exhaustive play: every sequence of left/right/forward of length T run in
    BatchedMaze; the best undiscounted return over them is the level's optimal return."""
    from itertools import product

    from evo_ued.envs import BatchedMaze

    rng = np.random.default_rng(3)
    T = 6
    seqs = np.array(list(product((0, 1, 2), repeat=T)), dtype=np.int64)  # [3^T, T]
    late_death_seen = False
    for _ in range(12):
        walls = np.zeros((6, 6), dtype=bool)
        walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
        inner = np.argwhere(~walls)
        cells = inner[rng.choice(len(inner), 2 + 6, replace=False)]
        (gy, gx), (ay, ax) = cells[0], cells[1]
        lava = np.zeros_like(walls)
        for y, x in cells[2:5]:
            lava[y, x] = True
        for y, x in cells[5:7]:
            walls[y, x] = True
        lv = Level(walls, (gx, gy), (ax, ay), int(rng.integers(4)), lava=lava)
        env = BatchedMaze([lv] * len(seqs), max_steps=T, reward=reward)
        env.reset()
        total = np.zeros(len(seqs))
        alive = np.ones(len(seqs), dtype=bool)
        for t in range(T):
            _, r, term, trunc = env.step(seqs[:, t])
            total += np.where(alive, r, 0.0)
            alive &= ~(term | trunc)
        assert optimal_return(lv, T, reward) == pytest.approx(total.max(), abs=1e-6)
        late_death_seen |= reward == "lava_paper" and total.max() < 0 and lv.optimal_steps() is not None
    if reward == "lava_paper":
        # Some level had a goal too far for T steps where dying early was the best return.
        assert late_death_seen


def test_optimal_return_rejects_an_unknown_reward():
    with pytest.raises(ValueError, match="unknown reward 'sparse'; allowed: minigrid, lava_paper"):
        optimal_return(Level.from_text(ROOM), 10, "sparse")


def test_from_file_errors_name_the_file(tmp_path):
    with pytest.raises(LevelError, match="cannot read level file"):
        Level.from_file(str(tmp_path / "missing.txt"))
    bad = tmp_path / "bad.txt"
    bad.write_text("#####\n#A..#\n#...#\n#####\n")
    with pytest.raises(LevelError, match=r"bad.txt: no goal"):
        Level.from_file(str(bad))
