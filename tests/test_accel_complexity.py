"""ACCEL compounds complexity: over a short run the population's levels get more walls and deeper
lineages while the student keeps solving its replayed levels; the mean shortest path first falls (the
student masters near goals first, and those carry the regret) and then climbs. Slow (10-20 minutes)."""

from dataclasses import replace

import numpy as np
import pytest

from evo_ued.config import apply_overrides, preset_config
from evo_ued.algorithms.loop import Loop


@pytest.mark.slow
def test_accel_population_complexity_rises_while_return_stays_high():
    cfg = apply_overrides(preset_config("accel"), dict(num_envs=16, num_steps=128, capacity=200, grid_size=9,
                                                       max_steps=60, threads=1, act_threads=1, seed=0), "test")
    # A higher learning rate than the paper's 1e-4 so the student masters empty rooms within the test.
    cfg = replace(cfg, ppo=replace(cfg.ppo, lr=5e-4))
    loop = Loop(cfg)
    trace = []
    while loop.updates < 250:
        m = loop.cycle().metrics
        trace.append((loop.updates, m.get("population/walls_mean", np.nan), m.get("population/generation_mean", np.nan),
                      m.get("population/shortest_path_mean", np.nan), m.get("student/replay_solved", np.nan)))
    t = np.array(trace)
    full = t[t[:, 0] >= 1]  # once replay (and so editing) has started
    windows = np.array([np.nanmean(w, axis=0) for w in np.array_split(full, 10)])
    print("updates, walls, generation, shortest path, replay solved rate per tenth of the run:")
    print(windows.round(3))
    early, late = windows[0], windows[-1]
    assert late[1] > early[1] + 0.5                  # walls accumulate
    assert late[2] > early[2] + 0.5                  # lineages deepen
    assert late[3] > windows[:, 3].min() + 0.3       # paths lengthen again once the student is good
    assert late[4] >= 0.8                            # the student still solves its replayed levels
