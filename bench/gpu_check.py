"""The device check: what a GPU buys, measured in one short run on a borrowed GPU machine.

    python bench/gpu_check.py [--updates 4] [--concurrent 1,4,15] [--learn-updates 60] [--json out.json]
    python bench/gpu_check.py --small --concurrent 1,2 --learn-updates 10   # a rehearsal on any machine

Prints, each on the GPU (``cuda``) and on the CPU in the same run:

1. seconds per student update for ACCEL, DR and PAIRED at the paper's settings (32 envs x 256 steps,
   5 epochs; the population pre-filled with generated levels at random scores so replay starts at
   once), the ratio, and the GPU memory each run held at its peak; on the GPU in fp32 and in bf16
   (``--precision bf16``: torch.autocast on the device) side by side, with their ratio;
2. the aggregate updates per second of N concurrent ACCEL runs on the one GPU (separate processes,
   1 CPU thread each), for each N of ``--concurrent``;
3. a learning check: DR for ``--learn-updates`` updates from the same seed on cuda and on the CPU,
   the training solved rate per block of 10 updates side by side (they agree within noise, not bit
   for bit);
4. where one ACCEL replay cycle's time goes on the GPU (``torch.profiler``): the phases (acting, the
   PPO update, the whole cycle) and the ten operators with the most device time.

It needs torch with CUDA, numba, numpy, scipy and evo-ued's pure-Python dependencies (deap, gymnasium,
minigrid); MLflow is not used. ``bench/gpu_check.sh`` installs what is missing from a wheels folder and
runs this, then the ``gpu``-marked tests.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_throughput import fill_fast  # noqa: E402  (a sibling script, not a package)

from evo_ued.algorithms.registry import make_algorithm  # noqa: E402
from evo_ued.config import apply_overrides, preset_config, validate  # noqa: E402

PAPER = dict(eval_interval=0, image_interval=0)
# --small: a rehearsal of the whole script in a minute (the GPU time is precious; run this first).
SMALL = dict(PAPER, num_envs=4, num_steps=32, capacity=64, grid_size=9, max_steps=30, adversary_blocks=10)
SETTINGS = dict(PAPER)
GPU = "cuda"


def make(preset: str, device: str, threads: int, seed: int = 0, precision: str = "fp32"):
    cfg = validate(apply_overrides(preset_config(preset), {**SETTINGS, "device": device, "threads": threads,
                                                           "act_threads": threads, "seed": seed,
                                                           "precision": precision}, "gpu_check"))
    algo = make_algorithm(cfg)
    if algo.population is not None and cfg.replay_prob > 0:
        fill_fast(algo, seed)
    return algo


def s_per_update(preset: str, device: str, threads: int, updates: int, precision: str = "fp32") -> dict:
    """Median seconds per update over ``updates`` timed updates after one untimed one."""
    device = GPU if device == "cuda" else device
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    loop = make(preset, device, threads, precision=precision)
    times = []
    start = loop.updates
    while loop.updates < start + 1 + updates:
        u0, t0 = loop.updates, time.perf_counter()
        loop.cycle()
        if loop.updates > u0 and loop.updates > start + 1:
            times.append((time.perf_counter() - t0) / (loop.updates - u0))
    out = {"preset": preset, "device": device, "precision": precision, "s_per_update": statistics.median(times),
           "n": len(times)}
    out["peak_gpu_mib"] = torch.cuda.max_memory_allocated() / 2**20 if device.startswith("cuda") else float("nan")
    return out


def worker(args: argparse.Namespace) -> None:
    """One of N concurrent ACCEL runs: prints its s/update as JSON."""
    r = s_per_update("accel", "cuda", 1, args.updates)
    print(json.dumps(r), flush=True)


def concurrent(n: int, updates: int) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    cmd = [sys.executable, __file__, "--worker", "--updates", str(updates), *(["--small"] if GPU == "cpu" else [])]
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env) for _ in range(n)]
    results = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    rates = [1.0 / r["s_per_update"] for r in results]
    return {"runs": n, "aggregate_updates_per_s": sum(rates), "median_s_per_update": statistics.median(
        r["s_per_update"] for r in results), "wall_s": time.perf_counter() - t0}


def learning(updates: int) -> dict:
    """DR from seed 0 on cuda and on the CPU: the training solved rate per 10 updates."""
    curves = {}
    for device, backend_threads in (("cuda", 1), ("cpu", min(4, os.cpu_count() or 1))):
        loop = make("dr", GPU if device == "cuda" else device, backend_threads)
        solved: list[float] = []
        while loop.updates < updates:
            solved.append(loop.cycle().metrics["student/new_solved"])
        curves[device] = [round(statistics.fmean(solved[i:i + 10]), 3) for i in range(0, len(solved), 10)]
    return curves


def profile(top: int = 10) -> dict:
    """One ACCEL replay cycle (rollout, PPO update, editing) under torch.profiler, after a warm one:
    wall time per phase and the operators with the most self device time (CPU time in a rehearsal)."""
    from torch.profiler import ProfilerActivity, profile as torch_profile, record_function

    loop = make("accel", GPU, 1)
    learner = loop.learner
    rollout_fn, train_fn = learner.rollout, learner.train

    def timed(name, fn):
        def wrapped(*a, **kw):
            with record_function(name):
                return fn(*a, **kw)
        return wrapped

    learner.rollout, learner.train = timed("phase: rollouts (replay and children)", rollout_fn), timed("phase: ppo update", train_fn)
    u0 = loop.updates
    while loop.updates == u0:  # warm: the first replay cycle compiles and allocates
        loop.cycle()
    cuda = GPU.startswith("cuda")
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    u0 = loop.updates
    with torch_profile(activities=activities) as prof:
        while loop.updates == u0:
            with record_function("phase: cycle"):
                loop.cycle()
        if cuda:
            torch.cuda.synchronize()
    events = prof.key_averages()
    attr = "self_device_time_total" if cuda else "self_cpu_time_total"
    phases = {e.key: e.cpu_time_total / 1e6 for e in events if e.key.startswith("phase: ")}
    ops = sorted((e for e in events if not e.key.startswith("phase: ")), key=lambda e: -getattr(e, attr, 0))[:top]
    return {"phases_s": phases, "top_ops": [(e.key, getattr(e, attr, 0) / 1e6, e.count) for e in ops],
            "time": "device" if cuda else "cpu"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=4, help="timed updates per speed measurement")
    ap.add_argument("--presets", default="accel,dr,paired")
    ap.add_argument("--cpu-threads", type=int, default=min(4, os.cpu_count() or 1))
    ap.add_argument("--concurrent", default="1,4,15", help="numbers of concurrent ACCEL runs on the GPU")
    ap.add_argument("--learn-updates", type=int, default=60)
    ap.add_argument("--json", default=None)
    ap.add_argument("--small", action="store_true",
                    help="rehearse on tiny settings, the 'cuda' side on the CPU (checks the script, measures nothing)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    global GPU
    if args.small:
        SETTINGS.update(SMALL)
        GPU = "cpu"
    if args.worker:
        return worker(args)
    if args.small:
        print("# rehearsal (--small): tiny settings, both sides on the CPU", flush=True)
    elif not torch.cuda.is_available():
        sys.exit(f"gpu_check.py: torch {torch.__version__} sees no CUDA device; run it on a GPU machine")
    name = torch.cuda.get_device_name(0) if GPU == "cuda" else "cpu (rehearsal)"
    print(f"# {name}, torch {torch.__version__}, {os.cpu_count()} CPUs", flush=True)
    out: dict = {"device": name, "speed": [], "concurrent": []}
    print("| preset | cuda fp32 s/update | cuda bf16 s/update | bf16 / fp32 | cpu fp32 s/update | cpu / cuda fp32 "
          "| peak GPU MiB (fp32, bf16) |\n|---|---|---|---|---|---|---|", flush=True)
    for preset in args.presets.split(","):
        g = s_per_update(preset, "cuda", 1, args.updates)
        b = s_per_update(preset, "cuda", 1, args.updates, precision="bf16") if GPU == "cuda" else None
        c = s_per_update(preset, "cpu", args.cpu_threads, max(2, args.updates // 2))
        out["speed"] += [r for r in (g, b, c) if r is not None]
        bf = (f"{b['s_per_update']:.3f} | {b['s_per_update'] / g['s_per_update']:.2f}x" if b else "- | -")
        print(f"| {preset} | {g['s_per_update']:.3f} | {bf} | {c['s_per_update']:.3f} ({args.cpu_threads} threads) | "
              f"{c['s_per_update'] / g['s_per_update']:.2f}x | {g['peak_gpu_mib']:.0f}, "
              f"{b['peak_gpu_mib'] if b else float('nan'):.0f} |", flush=True)
    print("\n| concurrent ACCEL runs | aggregate updates/s | median s/update | wall s |\n|---|---|---|---|", flush=True)
    for n in (int(v) for v in args.concurrent.split(",") if v):
        r = concurrent(n, args.updates)
        out["concurrent"].append(r)
        print(f"| {n} | {r['aggregate_updates_per_s']:.2f} | {r['median_s_per_update']:.3f} | {r['wall_s']:.0f} |",
              flush=True)
    if args.learn_updates:
        out["learning"] = learning(args.learn_updates)
        print(f"\nDR training solved rate per 10 updates, seed 0: {out['learning']}", flush=True)
    out["profile"] = p = profile()
    print("\n| phase of one ACCEL replay cycle | wall s |\n|---|---|", flush=True)
    for k, v in sorted(p["phases_s"].items()):
        print(f"| {k.removeprefix('phase: ')} | {v:.3f} |")
    print(f"\n| operator | self {p['time']} s | calls |\n|---|---|---|")
    for k, v, n in p["top_ops"]:
        print(f"| {k} | {v:.4f} | {n} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
