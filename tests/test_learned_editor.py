"""The learned editor (``--editor learned``): the paper's editing rules on the cells and actions its
policy picks, learning from a reward, and a loop that checkpoints and resumes it exactly."""

import numpy as np
import pytest
import torch

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.algorithms.loop import Loop
from evo_ued.config import ConfigError, apply_overrides, preset_config, validate
from evo_ued.config.ppo import PPOConfig
from evo_ued.operators.editor_env import EditorEnv
from evo_ued.levels.level import Level
from evo_ued.student.learned_editor import LearnedEditor

WALL, FLOOR, GOAL = 0, 1, 2   # the maze's kinds, in the order of the action index


def _action(env: EditorEnv, kind: int, x: int, y: int) -> int:
    return kind * env.cells + (y - 1) * env.inner + (x - 1)


def _edit(level: Level, steps: list[tuple[int, int, int]], block: str = "wall", seed: int = 0) -> Level:
    env = EditorEnv(level.walls.shape[0], num_edits=len(steps), block=block, rng=np.random.default_rng(seed))
    env.load([level])
    env.reset()
    for kind, x, y in steps:
        env.step(np.array([_action(env, kind, x, y)]))
    return env.levels()[0]


def _room() -> Level:
    return Level(Level.empty(7).walls, goal=(5, 5), agent=(1, 1), agent_dir=2)


def test_a_block_on_the_goal_replaces_it_and_the_last_steps_relocate_it():
    lv = _edit(_room(), [(WALL, 5, 5), (WALL, 2, 2), (FLOOR, 2, 2), (WALL, 3, 3), (WALL, 4, 4)])
    assert lv.walls[5, 5]                     # the wall took the goal's cell
    assert lv.goal == (3, 3)                  # step 4 is final: it puts the lost goal on its own cell
    assert not lv.walls[3, 3] and lv.walls[4, 4] and not lv.walls[2, 2]
    assert lv.agent == (1, 1) and lv.agent_dir == 2
    lv.validate()


def test_removing_the_goal_or_agent_in_the_last_two_steps_is_void():
    lv = _edit(_room(), [(WALL, 2, 3), (WALL, 3, 2), (WALL, 4, 2), (FLOOR, 5, 5), (FLOOR, 1, 1)])
    assert lv.goal == (5, 5) and lv.agent == (1, 1)
    assert lv.walls[3, 2] and lv.walls[2, 3] and lv.walls[2, 4]


def test_the_goal_action_moves_the_goal_and_the_lost_agent_is_placed_again():
    lv = _edit(_room(), [(GOAL, 3, 4), (GOAL, 1, 1), (WALL, 2, 2), (WALL, 2, 5), (WALL, 2, 3)])
    assert lv.goal == (1, 1)                  # the goal moved onto the agent, which was lost
    assert lv.agent == (2, 5)                 # step 4 relocates it to its cell instead of walling it
    assert lv.walls[2, 2] and lv.walls[3, 2] and not lv.walls[5, 2]


def test_on_lava_the_block_is_lava_and_there_is_no_goal_action():
    env = EditorEnv(7, num_edits=2, block="lava")
    assert env.num_actions == 2 * 25
    lv = _edit(_room(), [(WALL, 3, 3), (FLOOR, 3, 3)], block="lava")
    assert not lv.lava[3, 3]
    lv = _edit(_room(), [(WALL, 3, 3), (WALL, 4, 3)], block="lava")
    assert lv.lava[3, 3] and lv.lava[3, 4] and not lv.walls[3, 3]
    with pytest.raises(ValueError, match=r"actions must be in \[0, 50\)"):
        env.load([_room()])
        env.reset()
        env.step(np.array([50]))


def test_the_observation_shows_lost_objects_as_gone():
    env = EditorEnv(7, num_edits=3, rng=np.random.default_rng(0))
    env.load([_room()])
    obs = env.reset()
    assert obs["image"].shape == (1, 7, 7, 3) and obs["image"][0, 5, 5, 0] == 8   # the goal, [x, y]
    obs, _, done = env.step(np.array([_action(env, WALL, 5, 5)]))
    assert obs["image"][0, 5, 5, 0] == 2 and not (obs["image"][..., 0] == 8).any() and not done
    assert obs["time_step"][0] == 1 and obs["random_z"].shape == (1, 50)


def test_the_policy_learns_a_placement_a_fixed_fitness_rewards():
    """The reward is the number of walls on the room's top interior row (4 cells): a random editor
    puts ~0.4 walls there by chance (5 edits x 1/3 walls x 4/16 cells); the trained one ~3 in 40
    updates (seeds 0-2: 2.9-3.3)."""
    torch.manual_seed(0)
    size, n = 6, 32
    editor = LearnedEditor(size, 5, "wall", PPOConfig(lr=3e-3), np.random.default_rng(0))
    gen = torch.Generator().manual_seed(0)
    parents = [Level(Level.empty(size).walls, goal=(4, 4), agent=(1, 4)) for _ in range(n)]
    history = []
    for _ in range(40):
        children = [p.copy() for p in parents]
        editor.edit(children, gen)
        reward = np.array([c.walls[1, 1:-1].sum() for c in children], dtype=np.float64)
        editor.learn(reward)
        history.append(reward.mean())
    before, after = np.mean(history[:3]), np.mean(history[-3:])
    assert before < 1.5
    assert after > 2.5, history
    assert editor.stats["reward"] == pytest.approx(history[-1])


def _small(**extra) -> Loop:
    values = dict(editor="learned", num_envs=4, num_steps=32, capacity=8, min_fill=0.1, max_steps=12, threads=1,
                  act_threads=1, eval_interval=0, seed=5)
    cfg = apply_overrides(preset_config("accel"), {**values, **extra}, "test")
    return Loop(validate(cfg))


def _trace(loop: Loop, n: int) -> list[str]:
    return [repr({k: v for k, v in loop.cycle().metrics.items() if not k.startswith("perf/")}) for _ in range(n)]


def test_a_loop_with_the_learned_editor_logs_it_and_resumes_it_bit_for_bit(tmp_path):
    ref = _small()
    head = _trace(ref, 6)
    assert any("'editor/reward'" in m and "'editor/entropy'" in m for m in head), head
    path = ckpt.save({"loop": ref.state_dict()}, tmp_path / "ckpt-x.pt")
    tail_ref = _trace(ref, 6)
    resumed = _small(seed=999)   # everything must come from the checkpoint
    resumed.load_state_dict(ckpt.load(path)["loop"])
    assert _trace(resumed, 6) == tail_ref
    for p, q in zip(ref.editor.net.parameters(), resumed.editor.net.parameters()):
        assert torch.equal(p, q)
    # The editor learned in those cycles: its weights moved from a fresh editor's.
    fresh = _small()
    assert any(not torch.equal(p, q) for p, q in zip(ref.editor.net.parameters(), fresh.editor.net.parameters()))


def test_the_learned_editor_is_a_config_choice():
    with pytest.raises(ConfigError, match=r"^unknown editor 'learnt'; allowed: .*, learned$"):
        validate(apply_overrides(preset_config("accel"), {"editor": "learnt"}, "test"))
    with pytest.raises(ConfigError, match=r"^'num_edits' must be >= 1 with --editor learned"):
        validate(apply_overrides(preset_config("accel"), {"editor": "learned", "num_edits": 0}, "test"))
    lava = Loop(validate(apply_overrides(preset_config("lava-accel"), dict(
        editor="learned", num_envs=2, num_steps=8, capacity=4, threads=1, act_threads=1, eval_interval=0), "test")))
    assert lava.editor.env.block == "lava" and lava.editor.env.num_actions == 2 * 49
