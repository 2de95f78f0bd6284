"""Student timings: PPO update (32 x 256, 5 epochs), 256-step stop-gradient rollout, and their parts.

    /work/venv/bin/python bench/student_timing.py [--repeats 5] [--threads 1 2]

Medians of ``--repeats`` runs, wall-clock and process CPU time (on a shared machine the CPU time is
the steadier figure). Levels: 15x15 mazes with about 30 random interior walls, max_steps 250.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from evo_ued.envs import BatchedMaze
from evo_ued.levels.level import Level
from evo_ued.student import LSTMRecord, PPOConfig, Student, collect_rollout, lstm_masked, lstm_reference, ppo_update
from evo_ued.student.collect import lean_actor
from evo_ued.student.network import parameter_key
from evo_ued.student.ppo import make_optimizer


def random_levels(n: int, rng: np.random.Generator, size: int = 15, walls: int = 30) -> list[Level]:
    out = []
    for _ in range(n):
        lv = Level.empty(size)
        cells = rng.choice((size - 2) ** 2, walls + 2, replace=False)
        xy = [(int(c % (size - 2)) + 1, int(c // (size - 2)) + 1) for c in cells]
        for x, y in xy[2:]:
            lv.walls[y, x] = True
        out.append(Level(lv.walls, xy[0], xy[1], int(rng.integers(4))))
    return out


def timed(fn, repeats: int) -> tuple[float, float]:
    """(median wall s, median CPU s) of ``fn()``."""
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--steps", type=int, default=256)
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    student = Student()
    env = BatchedMaze(random_levels(args.envs, rng), max_steps=250)
    gen = torch.Generator().manual_seed(0)
    collect_rollout(env, student, 8, generator=gen)      # warm up numba and torch
    lstm_record = LSTMRecord.empty(args.steps, args.envs, student.hidden)
    rollout = collect_rollout(env, student, args.steps, generator=gen, record=lstm_record)
    print(f"rollout: {args.envs} envs x {args.steps} steps, {len(rollout.ep_len)} episodes "
          f"({int(rollout.ep_complete.sum())} complete); repeats {args.repeats}; figures are medians "
          "(wall / CPU seconds), taken on a shared machine")
    cfg = PPOConfig()

    for threads in args.threads:
        torch.set_num_threads(threads)
        print(f"\n== torch threads {threads}")
        # Whole PPO update on a copy of the student, so every repeat starts from the same weights;
        # with the record, the copy is declared the acting parameters (the same values).
        def update(record: bool):
            s = Student()
            s.load_state_dict(student.state_dict())
            lstm_record.key = parameter_key(s) if record else ()
            ppo_update(s, make_optimizer(s, cfg), rollout, cfg, record=lstm_record)
        for record in (False, True):
            w, c = timed(lambda: update(record), args.repeats)
            print(f"PPO update ({cfg.epochs} epochs, {cfg.minibatches} minibatch), first epoch's forward "
                  f"{'from the acting record' if record else 'recomputed'}: {w:.3f} s wall, {c:.3f} s CPU")

        w, c = timed(lambda: collect_rollout(env, student, args.steps, generator=gen), args.repeats)
        print(f"rollout {args.steps} steps (no grad): {w:.3f} s wall, {c:.3f} s CPU "
              f"= {1e3 * w / args.steps:.3f} ms/step")

        # Parts of a rollout step: the lean act step and the env step alone.
        actor = lean_actor(student)
        obs = env.reset()
        img, d = torch.from_numpy(obs["image"]), torch.from_numpy(obs["direction"])
        state = student.initial_state(args.envs)

        def acts():
            st = state
            for _ in range(args.steps):
                _, _, _, st = actor.act(img, d, st, gen)
        wa, ca = timed(acts, args.repeats)
        actions = rng.integers(0, 3, (args.steps, args.envs))

        def env_steps():
            for t in range(args.steps):
                env.step(actions[t])
        we, ce = timed(env_steps, args.repeats)
        print(f"  act step {1e3 * wa / args.steps:.3f} ms, env step {1e3 * we / args.steps:.3f} ms, "
              f"collector overhead {1e3 * (w - wa - we) / args.steps:.3f} ms/step (wall)")

        # The recurrent pass alone: one epoch of forward + backward.
        x = torch.randn(args.steps, args.envs, student.lstm.input_size, requires_grad=True)
        starts = torch.from_numpy(rollout.starts)
        lstm = student.lstm
        p = (lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0)
        for name, fn in (("masked (the training path)", lambda: lstm_masked(lstm, x, rollout.starts)),
                         ("reference loop", lambda: lstm_reference(x, starts, *p)),
                         ("fused nn.LSTM, resets ignored (bound)", lambda: lstm(x)[0])):
            w, c = timed(lambda: fn().sum().backward(), args.repeats)
            print(f"  LSTM epoch fwd+bwd {name}: {w:.3f} s wall, {c:.3f} s CPU")
        print(f"  episodes in the rollout: {int(rollout.starts.sum())}")


if __name__ == "__main__":
    main()
