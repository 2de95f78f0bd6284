"""Acceptance test: BatchedMaze steps exactly like MiniGrid 3.2's own env on random levels.

Both are driven with the same random actions; image, direction, reward, terminated and truncated
must agree at every step, across auto-resets and set_levels. MiniGrid is reset by hand whenever its
episode ends (BatchedMaze resets itself). The one documented difference: MiniGrid also flags
``truncated`` when the goal is reached exactly at max_steps; BatchedMaze reports that step as
terminated only, so MiniGrid's flag is compared as ``truncated and not terminated``.
"""

from __future__ import annotations

import numpy as np
import pytest
from minigrid.wrappers import FullyObsWrapper

from evo_ued.envs import BatchedMaze, to_minigrid
from evo_ued.levels.level import Level

# forward-heavy random actions so agents travel and reach goals and lava; 3-6 are no-ops
ACTION_P = np.array([0.2, 0.2, 0.44, 0.04, 0.04, 0.04, 0.04])


def random_level(rng: np.random.Generator, width: int, height: int, lava: bool) -> Level:
    lv = Level.empty(width, height)
    inner = (height - 2, width - 2)
    walls = rng.random(inner) < rng.uniform(0.0, 0.45)
    lava_mask = (rng.random(inner) < rng.uniform(0.0, 0.15)) & ~walls if lava else np.zeros(inner, bool)
    lv.walls[1:-1, 1:-1] = walls
    lv.lava[1:-1, 1:-1] = lava_mask
    free = np.argwhere(~lv.walls & ~lv.lava)
    if len(free) < 2:  # keep two cells free for agent and goal
        lv.walls[1:-1, 1:-1] = False
        lv.lava[:] = False
        free = np.argwhere(~lv.walls)
    a, g = rng.choice(len(free), 2, replace=False)
    lv.agent = (int(free[a][1]), int(free[a][0]))
    lv.goal = (int(free[g][1]), int(free[g][0]))
    lv.agent_dir = int(rng.integers(4))
    return lv.validate()


def _make_mg(level: Level, view: int, see: bool, max_steps: int, full: bool):
    env = to_minigrid(level, view_size=view, see_through_walls=see, max_steps=max_steps)
    return FullyObsWrapper(env) if full else env


def run_parity(seed: int, width: int, height: int, view: int, see: bool, num_envs: int, num_steps: int,
               max_steps: int, full: bool = False, lava: bool = True) -> dict:
    """Step both side by side; returns counts of the events seen (goals, lava deaths, time-outs, unseen)."""
    rng = np.random.default_rng(seed)
    levels = [random_level(rng, width, height, lava) for _ in range(num_envs)]
    env = BatchedMaze(levels, view_size=view, see_through_walls=see, max_steps=max_steps,
                      observation="full" if full else "view")
    mgs = [_make_mg(lv, view, see, max_steps, full) for lv in levels]
    obs = env.reset()
    mg_obs = [m.reset()[0] for m in mgs]
    counts = {"goal": 0, "lava": 0, "timeout": 0, "unseen": 0, "set_levels": 0}

    def check(t: int, what: str) -> None:
        for i in range(num_envs):
            ctx = f"seed={seed} step={t} env={i} ({what}) level=\n{env.levels[i].to_text()}"
            np.testing.assert_array_equal(obs["image"][i], mg_obs[i]["image"], err_msg=ctx)
            assert obs["direction"][i] == mg_obs[i]["direction"], ctx
        counts["unseen"] += int((obs["image"][..., 0] == 0).sum())

    check(0, "reset")
    for t in range(1, num_steps + 1):
        if t == num_steps // 2:  # swap in fresh levels for half the envs mid-episode
            idx = np.arange(0, num_envs, 2)
            new = [random_level(rng, width, height, lava) for _ in idx]
            obs = env.set_levels(idx, new)
            for i, lv in zip(idx, new):
                mgs[i] = _make_mg(lv, view, see, max_steps, full)
                mg_obs[i] = mgs[i].reset()[0]
            counts["set_levels"] += len(idx)
            check(t, "set_levels")
        actions = rng.choice(7, size=num_envs, p=ACTION_P)
        obs, reward, term, trunc = env.step(actions)
        assert obs["image"].dtype == np.uint8 and obs["direction"].dtype == np.int64
        assert reward.dtype == np.float32 and term.dtype == bool and trunc.dtype == bool
        for i, m in enumerate(mgs):
            o, r, te, tr, _ = m.step(int(actions[i]))
            tr = tr and not te
            ctx = f"seed={seed} step={t} env={i} action={actions[i]}"
            assert reward[i] == np.float32(r), f"{ctx}: reward {reward[i]} != MiniGrid {r}"
            assert term[i] == te, f"{ctx}: terminated {term[i]} != MiniGrid {te}"
            assert trunc[i] == tr, f"{ctx}: truncated {trunc[i]} != MiniGrid {tr}"
            if te:
                counts["goal" if r > 0 else "lava"] += 1
            counts["timeout"] += tr
            if te or tr:
                o, _ = m.reset()
            mg_obs[i] = o
        check(t, "step")
        np.testing.assert_array_equal(env.step_count, [m.unwrapped.step_count for m in mgs])
    return counts


CASES = [
    # (width, height, view, see_through_walls)
    (w, h, v, s)
    for (w, h) in ((6, 6), (9, 9), (15, 15), (21, 21), (7, 11))
    for v in (5, 7)
    for s in (True, False)
]


def test_parity_with_minigrid_view():
    totals: dict[str, int] = {}
    levels = 0
    for k, (w, h, v, s) in enumerate(CASES):
        counts = run_parity(seed=1000 + k, width=w, height=h, view=v, see=s, num_envs=10, num_steps=100,
                            max_steps=30)
        levels += 10 + counts["set_levels"]
        for key, val in counts.items():
            totals[key] = totals.get(key, 0) + val
    # the run must actually exercise every ending and the occlusion, or it proves little
    assert levels >= 250
    assert totals["goal"] > 20 and totals["lava"] > 20 and totals["timeout"] > 20, totals
    assert totals["unseen"] > 0, totals


def test_parity_with_minigrid_full_observation():
    totals = {"goal": 0, "lava": 0, "timeout": 0}
    for k, (w, h) in enumerate(((6, 6), (9, 9), (7, 11))):
        counts = run_parity(seed=2000 + k, width=w, height=h, view=5, see=True, num_envs=8, num_steps=80,
                            max_steps=25, full=True)
        for key in totals:
            totals[key] += counts[key]
    assert totals["goal"] > 0 and totals["lava"] > 0 and totals["timeout"] > 0, totals


@pytest.mark.slow
@pytest.mark.parametrize("w,h,v,s", CASES)
def test_parity_with_minigrid_long(w, h, v, s):
    k = CASES.index((w, h, v, s))
    run_parity(seed=3000 + k, width=w, height=h, view=v, see=s, num_envs=24,
               num_steps=600, max_steps=60)
    run_parity(seed=4000 + k, width=w, height=h, view=v, see=s, num_envs=16,
               num_steps=300, max_steps=250, lava=False)
