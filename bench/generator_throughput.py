"""Seconds per student update of the learned generators (PAIRED, Minimax) next to ACCEL's, same process.

Paper settings unless shrunk by flags: 32 envs x 256 steps, 5 PPO epochs, 1 minibatch; the adversary
builds 15 x 15 levels with up to 50 blocks (52 steps) with the original code's network (PAIRED:
recurrent, 22.5 M parameters; Minimax: feed-forward, 1.4 M). ACCEL's population is pre-filled as in
``train_throughput.py --fill-fast``. Each preset runs ``--warmup`` untimed updates, then ``--repeats``
windows of ``--updates`` student updates; medians and [min-max] are printed.

For PAIRED / Minimax an update is split by wrapping, in this process only, the functions
``evo_ued.algorithms.paired`` calls:

  student play   ``collect_rollout`` (the protagonist's, and PAIRED's antagonist's)
  student ppo    ``ppo_update`` of those students
  adversary play ``collect_adversary_rollout`` (building the 32 levels)
  adversary ppo  ``adversary_ppo_update``
  rest           everything else in the cycle (regret, level metrics, bookkeeping)

The issue's expectation reads: one update costs the networks' own rollouts and PPO updates and
nothing more, so ``rest`` should be small; the report prints its share.

    python bench/generator_throughput.py [--presets accel paired minimax] [--threads 2] [--updates 3]
        [--warmup 1] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import time
from pathlib import Path

import torch

import evo_ued.algorithms.paired as paired_mod
from evo_ued.config import apply_overrides, preset_config
from evo_ued.algorithms.registry import make_algorithm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_throughput import fill_fast  # noqa: E402  (a sibling script, not a package)

PARTS = ("student play", "student ppo", "adversary play", "adversary ppo")
WRAPPED = {"collect_rollout": "student play", "ppo_update": "student ppo",
           "collect_adversary_rollout": "adversary play", "adversary_ppo_update": "adversary ppo"}


def instrument(spent: dict[str, float]) -> None:
    """Route the calls ``evo_ued.algorithms.paired`` makes through timers adding into ``spent``."""
    for name, part in WRAPPED.items():
        orig = getattr(paired_mod, f"_bench_{name}", None) or getattr(paired_mod, name)
        setattr(paired_mod, f"_bench_{name}", orig)

        @functools.wraps(orig)
        def timed(*a, _orig=orig, _part=part, **kw):
            t0 = time.perf_counter()
            try:
                return _orig(*a, **kw)
            finally:
                spent[_part] += time.perf_counter() - t0

        setattr(paired_mod, name, timed)


def run_preset(name: str, args: argparse.Namespace) -> dict:
    over = {"num_envs": args.num_envs, "num_steps": args.num_steps, "threads": args.threads,
            "act_threads": args.threads, "seed": args.seed, "eval_interval": 0, "image_interval": 0}
    cfg = apply_overrides(preset_config(name), over, "bench")
    loop = make_algorithm(cfg)
    if cfg.adversary == "none" and cfg.replay_prob > 0:
        fill_fast(loop, args.seed)
    spent = dict.fromkeys(PARTS, 0.0)
    instrument(spent)

    def updates(n: int) -> None:
        target = loop.updates + n
        while loop.updates < target:
            loop.cycle()

    updates(args.warmup)
    windows = []
    for _ in range(args.repeats):
        for k in spent:
            spent[k] = 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        updates(args.updates)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        parts = {k: v / args.updates for k, v in spent.items()}
        parts["rest"] = wall / args.updates - sum(parts.values())
        windows.append({"s_per_update": wall / args.updates, "cpu_s_per_update": cpu / args.updates, "parts": parts})
    return {"preset": name, "threads": args.threads, "windows": windows}


def med_range(xs: list[float]) -> str:
    return f"{statistics.median(xs):.3f} [{min(xs):.3f}-{max(xs):.3f}]"


def report(results: list[dict]) -> None:
    base = {r["threads"]: statistics.median(w["s_per_update"] for w in r["windows"])
            for r in results if r["preset"] == "accel"}
    for r in results:
        w = r["windows"]
        spu = [x["s_per_update"] for x in w]
        line = f"\n== {r['preset']}  threads={r['threads']}  s/update {med_range(spu)}  " \
               f"cpu s/update {med_range([x['cpu_s_per_update'] for x in w])}"
        if r["threads"] in base and r["preset"] != "accel":
            line += f"  = {statistics.median(spu) / base[r['threads']]:.2f}x ACCEL"
        print(line)
        if r["preset"] in ("paired", "minimax"):
            parts = {k: statistics.median(x["parts"][k] for x in w) for k in (*PARTS, "rest")}
            total = statistics.median(spu)
            print("   s/update by part: " + "  ".join(f"{k} {v:.3f} ({100 * v / total:.1f}%)" for k, v in parts.items()))
            students = 2 if r["preset"] == "paired" else 1
            one = (parts["student play"] + parts["student ppo"]) / students
            print(f"   one student's rollout + PPO update {one:.3f} s; the adversary's rollout + update "
                  f"{parts['adversary play'] + parts['adversary ppo']:.3f} s = {(parts['adversary play'] + parts['adversary ppo']) / one:.2f} "
                  f"student updates; outside the networks' rollouts and updates {100 * parts['rest'] / total:.1f}%")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["accel", "paired", "minimax"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--updates", type=int, default=3, help="timed student updates per window")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--num-steps", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    for k in ("updates", "repeats", "num_envs", "num_steps", "threads"):
        if getattr(args, k) < 1:
            ap.error(f"--{k.replace('_', '-')} must be >= 1")
    print(f"evo-ued generator throughput: envs {args.num_envs} x steps {args.num_steps}, {args.updates} updates x "
          f"{args.repeats} windows after {args.warmup} warm-up, {args.threads} threads; torch {torch.__version__}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    results = []
    for name in args.presets:
        t0 = time.perf_counter()
        results.append(run_preset(name, args))
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", flush=True)
    report(results)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
