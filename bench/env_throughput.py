"""Environment throughput: BatchedMaze vs MiniGrid's own env in a Gymnasium SyncVectorEnv.

Same levels for both (15x15, about 60 random interior walls, random start pose and goal), random actions
drawn up front, view 5, both see-through settings. Prints the median steps/s of several runs and the ratio.

    python bench/env_throughput.py [--repeats 5] [--steps 2000] [--minigrid-transitions 6400] [--envs 32 256]
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

from evo_ued.envs import BatchedMaze, to_minigrid
from evo_ued.levels.level import Level


def random_levels(n: int, size: int, num_walls: int, rng: np.random.Generator) -> list[Level]:
    levels = []
    for _ in range(n):
        lv = Level.empty(size)
        inner = np.argwhere(~lv.walls)
        picks = inner[rng.choice(len(inner), num_walls + 2, replace=False)]
        for y, x in picks[2:]:
            lv.walls[y, x] = True
        (ay, ax), (gy, gx) = picks[0], picks[1]
        lv.agent, lv.goal, lv.agent_dir = (int(ax), int(ay)), (int(gx), int(gy)), int(rng.integers(4))
        levels.append(lv.validate())
    return levels


def time_batched(levels: list[Level], see: bool, steps: int, repeats: int, rng: np.random.Generator) -> float:
    env = BatchedMaze(levels, view_size=5, see_through_walls=see)
    actions = rng.integers(0, 7, size=(steps, len(levels)))
    env.reset()
    env.step(actions[0])  # compile / load the numba cache outside the timing
    rates = []
    for _ in range(repeats):
        env.reset()
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        rates.append(steps * len(levels) / (time.perf_counter() - t0))
    return float(np.median(rates))


def time_minigrid(levels: list[Level], see: bool, steps: int, repeats: int, rng: np.random.Generator) -> float:
    fns = [lambda lv=lv: to_minigrid(lv, view_size=5, see_through_walls=see) for lv in levels]
    env = gymnasium.vector.SyncVectorEnv(fns)
    actions = rng.integers(0, 7, size=(steps, len(levels)))
    rates = []
    for _ in range(repeats):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        rates.append(steps * len(levels) / (time.perf_counter() - t0))
    env.close()
    return float(np.median(rates))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per configuration (median reported)")
    ap.add_argument("--steps", type=int, default=2000, help="BatchedMaze steps per run")
    ap.add_argument("--minigrid-transitions", type=int, default=6400,
                    help="SyncVectorEnv env steps per run, summed over the batch (MiniGrid is slow)")
    ap.add_argument("--envs", type=int, nargs="+", default=[32, 256], help="batch sizes")
    ap.add_argument("--size", type=int, default=15, help="grid size (border included)")
    ap.add_argument("--walls", type=int, default=60, help="random interior walls per level")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    print(f"{'envs':>5} {'see_through':>11} {'BatchedMaze steps/s':>20} {'MiniGrid SyncVectorEnv':>23} {'ratio':>7}")
    for n in args.envs:
        rng = np.random.default_rng(args.seed)
        levels = random_levels(n, args.size, args.walls, rng)
        for see in (True, False):
            fast = time_batched(levels, see, args.steps, args.repeats, rng)
            ref = time_minigrid(levels, see, max(1, args.minigrid_transitions // n), args.repeats, rng)
            print(f"{n:>5} {str(see):>11} {fast:>20,.0f} {ref:>23,.0f} {fast / ref:>6.0f}x", flush=True)


if __name__ == "__main__":
    main()
