"""The learned generator's level-building env places exactly what the actions say (goal, agent, walls)."""

import numpy as np
import pytest

from evo_ued.envs.adversary import AdversaryEnv


def _interior_walls(level):
    return {(int(x), int(y)) for y, x in np.argwhere(level.walls[1:-1, 1:-1]) + 1}


def test_scripted_actions_build_that_level():
    env = AdversaryEnv(1, size=6, n_blocks=3, rng=np.random.default_rng(0))   # interior 4 x 4
    assert env.num_actions == 16 and env.max_steps == 5
    # goal at cell 5 = (2, 2); agent at 0 = (1, 1); walls at 15 = (4, 4), then on the goal and on
    # the same wall again: both wasted.
    for t, a in enumerate([5, 0, 15, 5, 15]):
        obs, reward, done = env.step(np.array([a]))
        assert obs["time_step"][0] == t + 1 and reward[0] == 0.0 and done == (t == 4)
    (lv,) = env.levels()
    assert lv.goal == (2, 2) and lv.agent == (1, 1) and _interior_walls(lv) == {(4, 4)}
    assert lv.agent_dir == env.agent_dir[0] and lv.validate() is lv
    with pytest.raises(ValueError, match="complete after 5 steps"):
        env.step(np.array([1]))
    with pytest.raises(ValueError, match=r"actions must be in \[0, 16\)"):
        env.reset()
        env.step(np.array([16]))


def test_agent_put_on_the_goal_goes_to_a_random_free_cell():
    env = AdversaryEnv(200, size=5, n_blocks=0, rng=np.random.default_rng(1))  # interior 3 x 3
    env.step(np.full(200, 4))                       # goal in the centre (2, 2)
    env.step(np.full(200, 4))                       # agent onto the goal
    agents = {lv.agent for lv in env.levels()}
    assert (2, 2) not in agents and agents == {(x, y) for x in (1, 2, 3) for y in (1, 2, 3)} - {(2, 2)}


def test_random_actions_always_give_valid_levels_with_at_most_n_blocks():
    env = AdversaryEnv(256, size=15, n_blocks=50, rng=np.random.default_rng(2))
    rng = np.random.default_rng(3)
    while not env.done:
        env.step(rng.integers(0, env.num_actions, 256))
    counts = []
    for lv in env.levels():
        lv.validate()
        assert lv.goal != lv.agent
        assert not lv.walls[lv.goal[1], lv.goal[0]] and not lv.walls[lv.agent[1], lv.agent[0]]
        counts.append(lv.num_walls())
    # 50 draws on 169 cells: collisions waste some, never more than 50 walls.
    assert max(counts) <= 50 and 35 < np.mean(counts) < 50


def test_observation_shows_the_grid_being_built_time_and_fresh_noise():
    env = AdversaryEnv(2, size=6, n_blocks=2, z_dim=7, rng=np.random.default_rng(4))
    obs0 = env._observe()
    assert obs0["image"].shape == (2, 6, 6, 3) and (obs0["image"][:, 1:-1, 1:-1] == [1, 0, 0]).all()
    z = [obs0["random_z"]]
    for a in ([3, 12], [0, 15], [6, 6]):
        obs, _, _ = env.step(np.array(a))
        z.append(obs["random_z"])
    img = obs["image"]
    # env 0: goal (4, 1), agent (1, 1), wall (3, 2); indexed [x, y].
    assert (img[0, 4, 1] == [8, 1, 0]).all() and (img[0, 3, 2] == [2, 5, 0]).all()
    assert (img[0, 1, 1] == [10, 0, env.agent_dir[0]]).all()
    assert (img[:, 0] == [2, 5, 0]).all()            # the border
    assert obs["time_step"].tolist() == [3, 3]
    z = np.stack(z)
    assert z.shape == (4, 2, 7) and (0 <= z).all() and (z < 1).all() and len({zz.tobytes() for zz in z}) == 4


def test_the_lava_adversary_places_lava_tiles():
    env = AdversaryEnv(1, size=6, n_blocks=3, rng=np.random.default_rng(0), block="lava")
    obs = None
    for a in [5, 0, 15, 5, 10]:          # goal (2, 2), agent (1, 1), lava (4, 4), wasted on the goal, lava (3, 3)
        obs, _, _ = env.step(np.array([a]))
    (lv,) = env.levels()
    assert lv.goal == (2, 2) and lv.agent == (1, 1) and not _interior_walls(lv)
    assert {(int(x), int(y)) for y, x in np.argwhere(lv.lava)} == {(4, 4), (3, 3)}
    assert obs["image"][0, 4, 4, 0] == 9 and obs["image"][0, 3, 3, 0] == 9   # lava's MiniGrid type, [x, y]
    with pytest.raises(ValueError, match="block 'sand' is not one of wall, lava"):
        AdversaryEnv(1, block="sand")
