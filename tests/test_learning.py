"""Plain PPO learns: on a handful of small solvable rooms the success rate rises well above the
untrained agent's.

Measured (shared 2-core machine, 1 torch thread): success 0.05 before training, about 0.45-0.5 after
30 updates; roughly 2.5 s per update under load.
"""

import numpy as np
import pytest
import torch

from evo_ued.envs import BatchedMaze
from evo_ued.levels.level import Level
from evo_ued.student import PPOConfig, Student, collect_rollout, ppo_update
from evo_ued.student.ppo import make_optimizer

UPDATES = 30


def _rooms(n: int, size: int, seed: int) -> list[Level]:
    """``n`` empty ``size`` x ``size`` rooms, goal at least 3 moves from the start."""
    rng = np.random.default_rng(seed)
    base = Level.empty(size)
    free = [(x, y) for x in range(1, size - 1) for y in range(1, size - 1)]
    out = []
    while len(out) < n:
        i, j = rng.choice(len(free), 2, replace=False)
        lv = Level(base.walls, free[i], free[j], int(rng.integers(4)))
        if lv.shortest_path() >= 3:
            out.append(lv)
    return out


def _success(rollout) -> tuple[float, int]:
    rows = rollout.complete_episodes()
    return float((rollout.ep_return[rows] > 0).mean()), len(rows)


@pytest.mark.slow
def test_ppo_raises_success_rate_on_small_rooms():
    torch.manual_seed(0)
    env = BatchedMaze(_rooms(8, 6, seed=0) * 4, max_steps=30)     # 32 envs, 8 distinct rooms
    student = Student()
    # The paper's PPO except a larger learning rate (1e-3), so that 30 updates show it.
    cfg = PPOConfig(lr=1e-3, epochs=4)
    opt = make_optimizer(student, cfg)
    gen = torch.Generator().manual_seed(0)
    before, n_before = _success(collect_rollout(env, student, 128, generator=gen))
    history = []
    for _ in range(UPDATES):
        r = collect_rollout(env, student, 128, generator=gen)
        history.append(_success(r)[0])
        ppo_update(student, opt, r, cfg)
    after, n_after = _success(collect_rollout(env, student, 128, generator=gen))
    print(f"\nsuccess before {before:.3f} ({n_before} episodes), after {UPDATES} updates {after:.3f} "
          f"({n_after} episodes); per-update: {' '.join(f'{h:.2f}' for h in history)}")
    assert after >= max(0.3, before + 0.2)
