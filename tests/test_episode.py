"""Episode recording and GIFs (evo_ued.experiments.episode), with an untrained student on tiny levels: cheap."""

import numpy as np
import pytest
from PIL import Image

from evo_ued.config import preset_config
from evo_ued.experiments.episode import _next_pose, episode_frames, record_episode, save_gif, write_episode_gif
from evo_ued.algorithms.learner import make_student
from evo_ued.levels.level import Level
from evo_ued.levels.render import render_level

# The goal one cell east of an agent that faces it: a sampling student gets there within the horizon.
CORRIDOR = Level.from_text("#####\n#>.G#\n#####\n#####\n")  # 4 rows: the minimum size


@pytest.fixture(scope="module")
def student():
    s = make_student(preset_config("accel"))
    s.eval()
    return s


def test_next_pose_turns_moves_and_stops_at_walls():
    lv = CORRIDOR
    assert _next_pose(lv, (1, 1, 0), 0) == (1, 1, 3) and _next_pose(lv, (1, 1, 3), 1) == (1, 1, 0)
    assert _next_pose(lv, (2, 1, 0), 2) == (3, 1, 0)   # onto the goal
    assert _next_pose(lv, (1, 1, 2), 2) == (1, 1, 2)   # into the outer wall: no move
    assert _next_pose(lv, (1, 1, 0), 6) == (1, 1, 0)   # done/pickup/toggle do not move the agent


def test_frames_are_steps_plus_one_and_the_last_shows_the_outcome(student, tmp_path):
    ep = record_episode(student, CORRIDOR, max_steps=200, seed=0, name="Corridor")
    assert ep.solved and ep.poses[-1][:2] == CORRIDOR.goal  # the env had reset the agent; the GIF must not
    assert len(ep.poses) == ep.steps + 1 == len(ep.rewards) + 1
    frames = episode_frames(ep, tile_size=8)
    assert len(frames) == ep.steps + 1
    first = frames[0][:CORRIDOR.height * 8, :CORRIDOR.width * 8]
    assert np.array_equal(first, render_level(CORRIDOR, 8))  # MiniGrid's own drawing of the start
    path = save_gif(frames, tmp_path / "ep.gif")
    with Image.open(path) as im:
        assert im.n_frames == ep.steps + 1 and im.info["loop"] == 0
        im.seek(im.n_frames - 1)
        assert np.array_equal(np.asarray(im.convert("RGB")), frames[-1])  # exact palette, no dithering


def test_an_unsolved_episode_runs_to_the_horizon(student, tmp_path):
    level = Level.from_text("max_steps: 9\n#######\n#>....#\n#.....#\n#....G#\n#######\n")
    ep = record_episode(student, level, max_steps=9, seed=1)
    assert ep.steps <= 9 and (ep.solved or ep.steps == 9)
    assert "steps of 9" in ep.summary()


def test_write_episode_gif_resolves_the_maze_and_refuses_bad_input(student, tmp_path):
    level_file = tmp_path / "tiny.txt"
    level_file.write_text("name: Tiny\nmax_steps: 15\n#####\n#A..#\n#..G#\n#####\n")
    ep = write_episode_gif(student, str(level_file), tmp_path / "tiny.gif", seed=2)
    with Image.open(tmp_path / "tiny.gif") as im:
        assert im.n_frames == ep.steps + 1 and ep.maze == "Tiny"
    with pytest.raises(ValueError, match="neither a held-out maze"):
        write_episode_gif(student, "NoSuchMaze", tmp_path / "x.gif")
    with pytest.raises(ValueError, match="does not exist"):
        save_gif([np.zeros((4, 4, 3), np.uint8)], tmp_path / "missing" / "x.gif")
