"""Held-out suite: transcription checksums, corridor goals, PerfectMaze structure, MiniGrid parity."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import gymnasium
import minigrid  # noqa: F401  (registers MiniGrid-* ids)
import numpy as np
import pytest

import evo_ued
from evo_ued import Level, LevelError
from evo_ued.levels import heldout
from evo_ued.levels.heldout import get, goal_candidates, level_from_minigrid, load_level, names, perfect_maze

# Checksums of the data README and the original-implementation table: interior walls, BFS moves,
# start and goal (x, y).
FIXED = {
    "SixteenRooms": (46, 20, (2, 2), (12, 12)),
    "SixteenRooms2": (53, 22, (2, 2), (12, 12)),
    "Labyrinth": (72, 96, (1, 13), (7, 7)),
    "Labyrinth2": (72, 96, (1, 1), (7, 7)),
    "Maze": (73, 40, (7, 1), (7, 13)),
    "Maze2": (72, 56, (1, 7), (13, 5)),
    "Maze3": (71, 39, (4, 1), (13, 7)),
}
CORRIDORS = {
    # name: (size, interior walls, start, candidate xs, candidate ys, shortest-path range)
    "SmallCorridor": (15, 71, (1, 7), range(3, 12, 2), (6, 8), (13, 21)),
    "LargeCorridor": (21, 161, (1, 10), range(3, 18, 2), (9, 11), (19, 33)),
}
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "heldout-mazes.txt"


def bfs_component(open_mask: np.ndarray, start: tuple[int, int]) -> int:
    """Number of open cells 4-connected to start (x, y)."""
    seen = {start}
    q = deque([start])
    while q:
        x, y = q.popleft()
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if open_mask[ny, nx] and (nx, ny) not in seen:
                seen.add((nx, ny))
                q.append((nx, ny))
    return len(seen)


# ----------------------------------------------------------------------------- registry
def test_names_and_order():
    assert names() == ["SixteenRooms", "SixteenRooms2", "Labyrinth", "Labyrinth2", "Maze", "Maze2", "Maze3",
                       "SmallCorridor", "LargeCorridor", "SimpleCrossingS11N5", "FourRooms",
                       "PerfectMazeMedium", "PerfectMazeLarge", "PerfectMazeXL"]
    assert set(heldout.TRAINING_EVAL) <= set(names())


@pytest.mark.parametrize("alias,canon", [
    ("16Rooms", "SixteenRooms"), ("16rooms2", "SixteenRooms2"), ("SIXTEENROOMS", "SixteenRooms"),
    ("SimpleCrossing", "SimpleCrossingS11N5"), ("PerfectMaze", "PerfectMazeMedium"),
    ("perfectmaze51", "PerfectMazeLarge"), ("PerfectMaze101", "PerfectMazeXL"),
    ("MultiGrid-SixteenRoomsFewerDoors-v0", "SixteenRooms2"), ("MiniGrid-FourRooms-v0", "FourRooms"),
    (" maze3 ", "Maze3"),
])
def test_aliases(alias, canon):
    assert get(alias).name == canon


def test_unknown_name_lists_known():
    with pytest.raises(ValueError, match="unknown held-out maze 'Mazee'.*SixteenRooms.*PerfectMazeXL") as info:
        get("Mazee")
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError):
        get(3)  # type: ignore[arg-type]


def test_settings_follow_the_original_evaluation():
    for name in names():
        m = get(name)
        assert m.view_size == 5
        if name in ("SimpleCrossingS11N5", "FourRooms"):
            assert m.see_through_walls is False and m.procedural
        else:
            assert m.see_through_walls is True
            assert m.max_steps == 2 * m.size ** 2  # MultiGrid test envs: 2 * size^2
    assert get("SimpleCrossingS11N5").max_steps == 484
    assert get("FourRooms").max_steps == 100
    assert [get(n).max_steps for n in ("PerfectMazeMedium", "PerfectMazeLarge", "PerfectMazeXL")] == [882, 5202, 20402]
    with pytest.raises(Exception):
        get("Maze").max_steps = 3  # frozen


# ----------------------------------------------------------------------------- fixed mazes
@pytest.mark.parametrize("name", list(FIXED))
def test_fixed_checksums(name):
    walls, path, start, goal = FIXED[name]
    m = get(name)
    assert not m.procedural
    lv = m.levels(1, 0)[0]
    assert lv.size == (15, 15)
    assert lv.num_walls() == walls == int(lv.meta["interior_walls"])
    assert lv.shortest_path() == path
    assert lv.agent == start and lv.goal == goal and lv.agent_dir == 0
    assert lv.num_lava() == 0
    assert int(lv.meta["max_steps"]) == m.max_steps
    assert lv.meta["name"] == name


def test_fixed_repeat_and_are_independent_copies():
    levels = get("Maze").levels(4, seed=7)
    assert len(levels) == 4 and all(lv == levels[0] for lv in levels)
    levels[0].walls[1, 1] = True
    assert not levels[1].walls[1, 1]
    assert not get("Maze").levels(1, 0)[0].walls[1, 1]
    assert get("Maze").levels(0, 0) == []


def test_level_files_parse_with_level_from_file():
    data = Path(evo_ued.__file__).parent / "data"
    stems = sorted(p.stem for p in data.glob("*.txt"))
    assert stems == sorted([*FIXED, *CORRIDORS])
    for p in data.glob("*.txt"):
        lv = Level.from_file(str(p))
        assert Level.from_text(lv.to_text()) == lv and lv.to_text() == p.read_text()


@pytest.mark.skipif(not SHARED.exists(), reason="reference data not checked out next to the project")
def test_transcription_matches_reference_maps():
    blocks = SHARED.read_text().strip().split("\n\n")
    assert len(blocks) == len(FIXED) + len(CORRIDORS)
    for block in blocks:
        lines = block.splitlines()
        meta = dict(line.split(": ", 1) for line in lines if ": " in line)
        rows = [line for line in lines if ": " not in line]
        grid = np.array([list(r) for r in rows])
        base = get(meta["name"]).levels(1, 0)[0]
        assert np.array_equal(base.walls, grid == "#"), meta["name"]
        (ay, ax), = np.argwhere(grid == "A")
        assert base.agent == (ax, ay)
        assert int(meta["max_steps"]) == get(meta["name"]).max_steps
        ref_goals = sorted((int(x), int(y)) for y, x in np.argwhere(np.isin(grid, ["G", "g"])))
        assert sorted(goal_candidates(base)) == ref_goals


# ----------------------------------------------------------------------------- corridors
@pytest.mark.parametrize("name", list(CORRIDORS))
def test_corridor_candidates_and_paths(name):
    size, walls, start, xs, ys, (lo, hi) = CORRIDORS[name]
    m = get(name)
    base = m.levels(1, 0)[0]
    cands = goal_candidates(base)
    assert sorted(cands) == sorted((x, y) for x in xs for y in ys)
    assert base.size == (size, size) and base.num_walls() == walls and base.agent == start
    lengths = set()
    for c in cands:
        lv = base.copy()
        lv.goal = c
        lv.validate()
        lengths.add(lv.shortest_path())
    # Each column further from the start adds 2 moves; both sides of the spine are equally far.
    assert lengths == set(range(lo, hi + 1, 2))


def test_corridor_goal_is_drawn_per_level_and_seeded():
    m = get("SmallCorridor")
    a = m.levels(300, seed=3)
    assert {lv.goal for lv in a} == set(goal_candidates(a[0]))  # every candidate drawn
    assert all(lv.agent == (1, 7) and lv.num_walls() == 71 for lv in a)
    assert [lv.goal for lv in m.levels(300, seed=3)] == [lv.goal for lv in a]
    assert [lv.goal for lv in m.levels(10, seed=3)] == [lv.goal for lv in a[:10]]
    assert [lv.goal for lv in m.levels(50, seed=4)] != [lv.goal for lv in a[:50]]


def test_goal_candidates_header_errors():
    lv = Level.empty(6)
    assert goal_candidates(lv) == [lv.goal]
    lv.meta["goal_candidates"] = "1,2 x,3"
    with pytest.raises(LevelError, match="'x,3' is not an x,y pair"):
        goal_candidates(lv)


# ----------------------------------------------------------------------------- PerfectMaze
@pytest.mark.parametrize("name,size", [("PerfectMazeMedium", 21), ("PerfectMazeLarge", 51), ("PerfectMazeXL", 101)])
def test_perfect_maze_is_a_spanning_tree(name, size):
    m = get(name)
    assert m.procedural and m.size == size
    corners = {(1, 1), (size - 2, 1), (1, size - 2), (size - 2, size - 2)}
    for lv in m.levels(3, seed=11):
        lv.validate()
        assert lv.size == (size, size) and lv.num_lava() == 0 and lv.agent_dir == 0
        open_ = ~lv.walls
        k = (size - 1) // 2
        # Cells at odd coordinates are open; cells at even-even coordinates are always wall.
        assert open_[1::2, 1::2].all() and not open_[0::2, 0::2].any()
        nodes = int(open_.sum())
        assert nodes == 2 * k * k - 1  # k^2 cells + (k^2 - 1) carved walls
        edges = int((open_[:, 1:] & open_[:, :-1]).sum() + (open_[1:, :] & open_[:-1, :]).sum())
        assert edges == nodes - 1  # a tree: no cycles ...
        assert bfs_component(open_, lv.agent) == nodes  # ... and connected
        assert lv.agent in corners and lv.goal in corners and lv.agent != lv.goal
        assert lv.meta["max_steps"] == str(m.max_steps) and lv.meta["name"] == name


def test_perfect_maze_seeded_and_varied():
    m = get("PerfectMazeMedium")
    a, b = m.levels(20, seed=0), m.levels(20, seed=0)
    assert a == b
    assert m.levels(5, seed=0) == a[:5]
    assert len(set(a)) == 20
    assert m.levels(20, seed=1) != a
    assert len({lv.agent for lv in a}) == 4 and len({(lv.agent, lv.goal) for lv in a}) > 4


def test_perfect_maze_rejects_bad_size():
    rng = np.random.default_rng(0)
    for bad in (20, 3, 2.5):
        with pytest.raises(ValueError, match="odd int >= 5"):
            perfect_maze(bad, rng)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n must be"):
        get("Maze").levels(-1, 0)
    with pytest.raises(ValueError, match="seed must be"):
        get("Maze").levels(1, -2)


# ----------------------------------------------------------------------------- MiniGrid generators
@pytest.mark.parametrize("name,env_id", [("SimpleCrossingS11N5", "MiniGrid-SimpleCrossingS11N5-v0"),
                                         ("FourRooms", "MiniGrid-FourRooms-v0")])
def test_minigrid_levels_match_the_env(name, env_id):
    m = get(name)
    levels = m.levels(4, seed=5)
    env = gymnasium.make(env_id, agent_view_size=5)
    u = env.unwrapped
    assert u.max_steps == m.max_steps and u.see_through_walls is m.see_through_walls and u.agent_view_size == 5
    for i, lv in enumerate(levels):
        env.reset(seed=5 if i == 0 else None)
        lv.validate()
        assert lv.size == (u.width, u.height)
        for y in range(u.height):
            for x in range(u.width):
                obj = u.grid.get(x, y)
                kind = None if obj is None else obj.type
                assert lv.walls[y, x] == (kind == "wall"), (x, y)
                assert (lv.goal == (x, y)) == (kind == "goal"), (x, y)
        assert lv.agent == tuple(int(v) for v in u.agent_pos) and lv.agent_dir == u.agent_dir
        assert lv.num_lava() == 0 and lv.solvable()
    env.close()
    assert m.levels(4, seed=5) == levels
    assert m.levels(4, seed=6) != levels


def test_simple_crossing_shape():
    for lv in get("SimpleCrossing").levels(5, seed=0):
        assert lv.size == (11, 11) and lv.agent == (1, 1) and lv.agent_dir == 0 and lv.goal == (9, 9)
        # 5 full rivers minus one gap each, within the 9x9 interior; crossing rivers share cells.
        rows = [y for y in range(2, 9, 2) if lv.walls[y, 1:-1].sum() >= 8]
        cols = [x for x in range(2, 9, 2) if lv.walls[1:-1, x].sum() >= 8]
        assert len(rows) + len(cols) == 5


def test_level_from_minigrid_rejects_other_objects():
    env = gymnasium.make("MiniGrid-DoorKey-5x5-v0")
    env.reset(seed=0)
    with pytest.raises(LevelError, match="has no Level equivalent"):
        level_from_minigrid(env.unwrapped)
    env.close()


# ----------------------------------------------------------------------------- load_level
def test_load_level_names_and_files(tmp_path, monkeypatch):
    assert load_level("labyrinth2").shortest_path() == 96
    assert load_level("FourRooms") == get("FourRooms").levels(1, 0)[0]
    f = tmp_path / "mine.txt"
    f.write_text("#####\n#>.G#\n#...#\n#####\n")
    assert load_level(str(f)).goal == (3, 1)
    # A file named like a held-out maze is read when given as a path.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "Maze").write_text("#####\n#>..#\n#..G#\n#####\n")
    assert load_level("Maze").shortest_path() == 40
    assert load_level("./Maze").goal == (3, 2)


def test_load_level_errors(tmp_path):
    with pytest.raises(LevelError, match="neither a held-out maze .*SixteenRooms.* nor an existing level file"):
        load_level("NoSuchMaze")
    with pytest.raises(LevelError, match="neither"):
        load_level(str(tmp_path / "missing.txt"))
    with pytest.raises(LevelError, match="is a directory"):
        load_level(str(tmp_path))
    bad = tmp_path / "bad.txt"
    bad.write_text("#####\n#>.x#\n#..G#\n#####\n")
    with pytest.raises(LevelError, match=r"bad\.txt: unknown character 'x'"):
        load_level(str(bad))
