"""Training throughput of the evo-ued loop: seconds per student gradient update, and where they go.

For each preset (paper settings unless shrunk by flags) a ``Loop`` is built, its population is filled
(``--fill-fast``: generated levels curated with *random* scores, no rollouts; ``--no-fill-fast``: real
cycles until full), ``--warmup`` updates are run untimed, then ``--repeats`` windows of ``--updates``
student updates each are timed. Per window: wall seconds per update (everything included: rollouts,
PPO, curation, editing, scoring, the loop's metrics), CPU seconds per update, env steps per second,
and the exclusive time share of

  env        ``loop.env.step`` / ``set_levels`` / ``reset``
  act        the no-grad acting forward (``LeanActor.act`` and its ``refresh`` after each update)
  ppo        ``evo_ued.algorithms.learner.ppo_update`` (5 epochs of forward + backward + Adam)
  curate     population curation, replay sampling, score updates
  edit/gen   mutation (ACCEL edits), level generation and per-level metrics (shortest path)
  score      the fitness function
  metrics    the loop's rollout / population metrics and hall of fame
  glue       the rest (rollout buffers, GAE, bookkeeping inside ``collect_rollout`` and the cycle)

timed by wrapping the loop's callables *in this process only* (the library is not changed). Shares
are medians over windows. ``--tracked`` logs every cycle's metrics to a temporary sqlite MLflow store
through ``evo_ued.tracking.tracker.Tracker`` inside the timed window (background writer included) and
times one checkpoint, amortised over ``checkpoint_interval``.

The floor, measured in the same process and thread setting: one PPO update's epochs of forward +
backward + Adam step of the same network on a synthetic rollout with the *same episode structure*
(the ``starts`` of the last real trained rollout), the first epoch's recurrent forward taken from an
acting record as the loop does, plus the acting forward passes (one 32-env ``LeanActor.act`` step
times num_steps times the measured rollouts per update). The report prints seconds/update divided
by the floor.

The machine's compute floor, also measured in the run: the float32 matmul peak (median GFLOP/s of a
2048^3 product in torch and in numpy, same thread setting) and the FLOP count of one update from the
network's shapes (a trained sample costs one acting forward, which is also the first epoch's, plus
``epochs - 1`` forwards and ``epochs`` backwards, backward = 2 x forward; an untrained rollout sample
one forward). GFLOP per update / peak is the
time no implementation can beat on this machine; the report prints it and the share of the peak
the loop achieves.

    python bench/train_throughput.py [--presets accel plr-robust dr] [--threads 1 2] [--updates 10]
        [--warmup 2] [--repeats 3] [--num-envs 32] [--num-steps 256] [--capacity 4000]
        [--precision fp32 bf16]

``--precision`` runs each preset in each precision in the same process and, given both, prints the
bf16 / fp32 ratio of the median seconds per update (on a CPU without native bf16 the bf16 run is
emulated: it measures the emulation's cost, not what a bf16 CPU gains).
        [--fill-fast | --no-fill-fast] [--tracked] [--json out.json]

The machine is shared: quote medians, and compare CPU seconds when wall time is disturbed.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

import evo_ued.algorithms.learner as learner_mod
import evo_ued.algorithms.loop as loop_mod
from evo_ued.algorithms.learner import make_student
from evo_ued.config import apply_overrides, preset_config
from evo_ued.student.fast.lstm import LSTMRecord
from evo_ued.student.fast.actor import LeanActor
from evo_ued.student.network import Student
from evo_ued.student.ppo import ppo_losses

CATEGORIES = ("env", "act", "ppo", "curate", "edit/gen", "score", "metrics", "glue")


# --------------------------------------------------------------------------- exclusive timers
class Timers:
    """Exclusive time per category: a call nested in another timed call is subtracted from it."""

    def __init__(self) -> None:
        self.total: dict[str, float] = dict.fromkeys(CATEGORIES, 0.0)
        self.calls: dict[str, int] = dict.fromkeys(CATEGORIES, 0)
        self._stack: list[float] = []  # child time accumulated per open frame

    def reset(self) -> None:
        for k in self.total:
            self.total[k] = 0.0
            self.calls[k] = 0

    def wrap(self, category: str, fn):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            self._stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                child = self._stack.pop()
                self.total[category] += dt - child
                self.calls[category] += 1
                if self._stack:
                    self._stack[-1] += dt
        return timed


def instrument(loop: loop_mod.Loop, timers: Timers) -> dict:
    """Wrap the loop's callables with timers (this process only). Returns a dict that collects the
    last trained rollout's ``starts`` and the number of rollouts."""
    seen: dict = {"starts": None, "rollouts": 0}
    env = loop.env
    for name in ("step", "set_levels", "reset"):
        setattr(env, name, timers.wrap("env", getattr(env, name)))

    # LeanActor is shared by every Student in the process; patch the class once.
    if not getattr(LeanActor, "_bench_patched", False):
        LeanActor._orig_act, LeanActor._orig_refresh = LeanActor.act, LeanActor.refresh
        LeanActor._bench_patched = True
    LeanActor.act = timers.wrap("act", LeanActor._orig_act)
    LeanActor.refresh = timers.wrap("act", LeanActor._orig_refresh)

    if not hasattr(loop_mod, "_bench_orig"):
        # The student's rollouts and PPO updates go through the shared Learner's module globals.
        loop_mod._bench_orig = {"ppo_update": learner_mod.ppo_update, "collect_rollout": learner_mod.collect_rollout,
                                "level_metrics": loop_mod.level_metrics, "level_record": loop_mod.level_record,
                                "population_record": loop_mod.population_record}
    orig = loop_mod._bench_orig
    ppo = timers.wrap("ppo", orig["ppo_update"])

    def ppo_update(student, optimizer, rollout, cfg, *a, **kw):
        seen["starts"] = rollout.starts.copy()
        return ppo(student, optimizer, rollout, cfg, *a, **kw)

    learner_mod.ppo_update = ppo_update
    collect = timers.wrap("glue", orig["collect_rollout"])

    def collect_rollout(*a, **kw):
        seen["rollouts"] += 1
        return collect(*a, **kw)

    learner_mod.collect_rollout = collect_rollout
    loop_mod.level_metrics = timers.wrap("edit/gen", orig["level_metrics"])
    loop_mod.level_record = timers.wrap("metrics", orig["level_record"])
    loop_mod.population_record = timers.wrap("metrics", orig["population_record"])

    pop = loop.population
    for name in ("curate", "update_scores", "sample_replay", "replay_decision"):
        setattr(pop, name, timers.wrap("curate", getattr(pop, name)))
    tb = loop.toolbox
    tb.edit_level = timers.wrap("edit/gen", tb.edit_level)
    tb.generate = timers.wrap("edit/gen", tb.generate)
    tb.fitness = timers.wrap("score", tb.fitness)
    loop.halloffame.update = timers.wrap("metrics", loop.halloffame.update)
    loop.logbook.record = timers.wrap("metrics", loop.logbook.record)
    return seen


# --------------------------------------------------------------------------- population fill
def fill_fast(loop: loop_mod.Loop, seed: int) -> float:
    """Fill the population with generated levels scored at random (no rollouts). For editing presets
    each level also gets 0..10 rounds of the configured edits, so the walls resemble an evolved
    population. Returns the seconds taken."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed + 12345)
    pop = loop.population
    edit = loop.cfg.edit_levels
    while not pop.full:
        need = pop.capacity - len(pop)
        inds = []
        for _ in range(need):
            ind = loop.individual()
            if edit:
                for _ in range(int(rng.integers(0, 11))):
                    ind = loop.mutate(loop.clone(ind))
            inds.append(ind)
        pop.curate(inds, rng.uniform(0.0, 0.05, need), rng.uniform(0.0, 1.0, need), now=loop.updates)
    return time.perf_counter() - t0


def fill_natural(loop: loop_mod.Loop, max_cycles: int) -> float:
    t0 = time.perf_counter()
    n = 0
    while not loop.population.full and n < max_cycles:
        loop.cycle()
        n += 1
    return time.perf_counter() - t0


# --------------------------------------------------------------------------- the floor
def floor_update(student: Student, starts: np.ndarray, epochs: int, image_shape, repeats: int) -> tuple[float, float]:
    """(wall, cpu) seconds for ``epochs`` of forward + backward + Adam on a synthetic rollout with
    ``starts``, the first epoch's recurrent forward read from an acting record (made untimed; after
    the first repeat's steps it no longer matches the weights, which changes values, not cost)."""
    T, N = starts.shape
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 11, (T, N, *image_shape), dtype=torch.uint8, generator=g)
    directions = torch.randint(0, 4, (T, N), generator=g)
    record = LSTMRecord.empty(T, N, student.hidden)
    actor = LeanActor(student)
    state = student.initial_state(N)
    for t in range(T):
        if t and starts[t].any():
            keep = torch.from_numpy(~starts[t]).float().unsqueeze(1)
            state = (state[0] * keep, state[1] * keep)
        _, _, state = actor.forward(images[t], directions[t], state, record.step(t))
    actions = torch.randint(0, 7, (T, N), generator=g)
    old_logp = torch.full((T, N), -np.log(7.0))
    old_v = torch.randn(T, N, generator=g) * 0.1
    ret = torch.randn(T, N, generator=g) * 0.1
    adv = torch.randn(T, N, generator=g)
    opt = torch.optim.Adam(student.parameters(), lr=1e-4, eps=1e-5)
    from evo_ued.student.ppo import PPOConfig
    cfg = PPOConfig()
    times, cpus = [], []
    for _ in range(repeats + 1):  # the first is a warm-up
        t0, p0 = time.perf_counter(), time.process_time()
        for epoch in range(epochs):
            logits, values = student.evaluate(images, directions, starts, None if epoch else record)
            loss = ppo_losses(logits, values, actions, old_logp, old_v, ret, adv, cfg)["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(student.parameters(), cfg.max_grad_norm)
            opt.step()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - p0)
    return float(np.median(times[1:])), float(np.median(cpus[1:]))


def floor_act(student: Student, num_envs: int, image_shape, steps: int = 256, repeats: int = 3) -> tuple[float, float]:
    """(wall, cpu) seconds per 32-env acting step (LeanActor.act) on random observations."""
    actor = LeanActor(student)
    g = torch.Generator().manual_seed(1)
    img = torch.randint(0, 11, (steps, num_envs, *image_shape), dtype=torch.uint8, generator=g)
    d = torch.randint(0, 4, (steps, num_envs), generator=g)
    times, cpus = [], []
    for _ in range(repeats + 1):
        h, c = student.initial_state(num_envs)
        t0, p0 = time.perf_counter(), time.process_time()
        with torch.no_grad():
            for t in range(steps):
                _, _, _, (h, c) = LeanActor._orig_act(actor, img[t], d[t], (h, c), g) \
                    if hasattr(LeanActor, "_orig_act") else actor.act(img[t], d[t], (h, c), g)
        times.append((time.perf_counter() - t0) / steps)
        cpus.append((time.process_time() - p0) / steps)
    return float(np.median(times[1:])), float(np.median(cpus[1:]))


def matmul_peak(n: int = 2048, repeats: int = 7) -> dict[str, float]:
    """Median float32 GFLOP/s of an n x n x n product in torch and in numpy (the current threads)."""
    a = torch.randn(n, n)
    b = torch.randn(n, n)
    an, bn = a.numpy(), b.numpy()
    try:  # numpy's BLAS at torch's thread count (threadpoolctl comes with mlflow's scikit-learn)
        from threadpoolctl import threadpool_limits
        limit = threadpool_limits(torch.get_num_threads(), user_api="blas")
    except ImportError:
        limit = contextlib.nullcontext()
    out = {}
    with limit:
        for name, f in (("torch", lambda: a @ b), ("numpy", lambda: an @ bn)):
            f()
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                f()
                ts.append(time.perf_counter() - t0)
            out[name] = 2 * n ** 3 / statistics.median(ts) / 1e9
    return out


def forward_flops(student: Student) -> float:
    """FLOPs of one forward step for one env (multiply-add = 2): conv, LSTM, both heads."""
    A, B, _ = student.image_shape
    conv = 2 * 27 * student.conv_out
    lstm = 2 * 4 * student.hidden * (student.conv_out + 5 + student.hidden)
    heads = 2 * 2 * (student.hidden * 32) + 2 * 32 * 8
    return float(conv + lstm + heads)


def gflop_per_update(fwd_flops: float, num_envs: int, num_steps: int, epochs: int,
                     rollouts_per_update: float) -> float:
    """The issue's accounting less the forward the first epoch reuses: a trained sample costs
    3 x epochs forwards (the acting one, epochs - 1 more, epochs backwards of 2), other rollouts' one."""
    samples = num_envs * num_steps
    return (samples * 3 * epochs + (rollouts_per_update - 1) * samples) * fwd_flops / 1e9


# --------------------------------------------------------------------------- one preset
@dataclass
class Window:
    wall: float
    cpu: float
    updates: int
    cycles: int
    env_steps: int
    rollouts: int
    shares: dict[str, float]
    tracking_s: float = 0.0


@dataclass
class Result:
    preset: str
    threads: int
    fill: str
    fill_seconds: float
    precision: str = "fp32"
    windows: list[Window] = field(default_factory=list)
    floor_update_s: float = float("nan")
    floor_act_step_s: float = float("nan")
    floor_update_cpu: float = float("nan")
    floor_act_step_cpu: float = float("nan")
    episodes_per_update: float = float("nan")
    checkpoint_s: float = float("nan")
    checkpoint_interval: int = 0
    peak: dict[str, float] = field(default_factory=dict)
    fwd_flops: float = float("nan")
    epochs: int = 5
    num_envs: int = 32


def run_preset(name: str, args: argparse.Namespace, threads: int, precision: str = "fp32") -> Result:
    over = {"num_envs": args.num_envs, "num_steps": args.num_steps, "capacity": args.capacity,
            "threads": threads, "act_threads": threads, "seed": args.seed, "precision": precision}
    cfg = apply_overrides(preset_config(name), over, "bench")
    loop = loop_mod.Loop(cfg)
    timers = Timers()
    seen = instrument(loop, timers)
    if args.fill_fast:
        fill, fill_s = "fast (generated levels, random scores)", fill_fast(loop, args.seed)
    else:
        fill, fill_s = "natural (real cycles)", fill_natural(loop, args.max_fill_cycles)
    if not loop.population.full and cfg.replay_prob > 0:
        print(f"  warning: population {len(loop.population)}/{cfg.capacity} not full after filling", file=sys.stderr)
    res = Result(name, threads, fill, fill_s, precision=precision, checkpoint_interval=cfg.checkpoint_interval,
                 epochs=cfg.ppo.epochs, num_envs=cfg.num_envs)

    tracker = None
    tmp = None
    if args.tracked:
        from evo_ued.tracking.tracker import Tracker
        tmp = tempfile.TemporaryDirectory(prefix="evo-ued-bench-")
        uri = f"sqlite:///{tmp.name}/mlflow.db"
        tracker = Tracker.start(uri, f"bench-{name}", run_name="bench", params={"preset": name})

    def run_updates(n: int, track: bool) -> float:
        target = loop.updates + n
        spent = 0.0
        while loop.updates < target:
            stats = loop.cycle()
            if track and tracker is not None:
                t0 = time.perf_counter()
                tracker.log_metrics(stats.metrics, step=loop.updates)
                spent += time.perf_counter() - t0
        return spent

    run_updates(args.warmup, track=False)
    for _ in range(args.repeats):
        timers.reset()
        seen["rollouts"] = 0
        u0, c0, s0 = loop.updates, loop.cycles, loop.env_steps
        t0, p0 = time.perf_counter(), time.process_time()
        track_s = run_updates(args.updates, track=True)
        if tracker is not None:
            t1 = time.perf_counter()
            tracker.flush()
            track_s += time.perf_counter() - t1
        wall, cpu = time.perf_counter() - t0, time.process_time() - p0
        named = sum(timers.total[k] for k in CATEGORIES if k != "glue")
        excl = dict(timers.total)
        # glue = collect_rollout's own time + everything in the cycle that no timer covers
        excl["glue"] = max(0.0, wall - track_s - named)
        shares = {k: excl[k] / wall for k in CATEGORIES}
        shares["tracking"] = track_s / wall
        res.windows.append(Window(wall, cpu, loop.updates - u0, loop.cycles - c0, loop.env_steps - s0,
                                  seen["rollouts"], shares, track_s))
    if tracker is not None:
        from evo_ued.algorithms import checkpoint as ckpt
        t0 = time.perf_counter()
        ckpt.save({"config": {}, "run_id": tracker.run_id, "loop": loop.state_dict()}, Path(tmp.name) / "ckpt.pt")
        res.checkpoint_s = time.perf_counter() - t0
        tracker.finish("FINISHED")
        tmp.cleanup()

    # The floor, same process and threads.
    starts = seen["starts"]
    if starts is not None:
        res.episodes_per_update = float(starts.sum())
        fresh = make_student(cfg)
        res.floor_update_s, res.floor_update_cpu = floor_update(fresh, starts, cfg.ppo.epochs, fresh.image_shape,
                                                                args.floor_repeats)
        res.floor_act_step_s, res.floor_act_step_cpu = floor_act(fresh, cfg.num_envs, fresh.image_shape, cfg.num_steps)
        res.fwd_flops = forward_flops(fresh)
        res.peak = matmul_peak()
    learner_mod.ppo_update = loop_mod._bench_orig["ppo_update"]
    learner_mod.collect_rollout = loop_mod._bench_orig["collect_rollout"]
    for name in ("level_metrics", "level_record", "population_record"):
        setattr(loop_mod, name, loop_mod._bench_orig[name])
    return res


# --------------------------------------------------------------------------- report
def med_range(xs: list[float], fmt: str = "{:.3f}") -> str:
    return f"{fmt.format(statistics.median(xs))} [{fmt.format(min(xs))}-{fmt.format(max(xs))}]"


def report(res: Result, num_steps: int) -> dict:
    w = res.windows
    spu = [x.wall / x.updates for x in w]
    cpu = [x.cpu / x.updates for x in w]
    sps = [x.env_steps / x.wall for x in w]
    rpu = statistics.median([x.rollouts / x.updates for x in w])
    cpu_per_update = statistics.median([x.cycles / x.updates for x in w])
    floor = res.floor_update_s + res.floor_act_step_s * num_steps * rpu
    floor_cpu = res.floor_update_cpu + res.floor_act_step_cpu * num_steps * rpu
    med = statistics.median(spu)
    shares = {k: statistics.median([x.shares[k] for x in w]) for k in (*CATEGORIES, "tracking")}
    print(f"\n== {res.preset}  threads={res.threads}  precision={res.precision}  fill={res.fill} "
          f"({res.fill_seconds:.1f} s)")
    print(f"   windows: {len(w)} x {w[0].updates} updates; cycles/update {cpu_per_update:.2f}, "
          f"rollouts/update {rpu:.2f}, episodes in last trained rollout {res.episodes_per_update:.0f}")
    print(f"   s/update (wall) {med_range(spu)}   s/update (cpu, all threads) {med_range(cpu)}   "
          f"env steps/s {med_range(sps, '{:.0f}')}")
    print("   time share: " + "  ".join(f"{k} {100 * v:.1f}%" for k, v in shares.items()))
    print("   s/update by part: " + "  ".join(f"{k} {v * med:.3f}" for k, v in shares.items()))
    print(f"   floor: update fwd+bwd {res.floor_update_s:.3f} s + act {1e3 * res.floor_act_step_s:.3f} ms/step x "
          f"{num_steps} x {rpu:.2f} = {floor:.3f} s;  ratio {med / floor:.2f}x"
          f"  (cpu: floor {floor_cpu:.3f} s, ratio {statistics.median(cpu) / floor_cpu:.2f}x)")
    gflop = peak_floor = float("nan")
    if res.peak:
        gflop = gflop_per_update(res.fwd_flops, res.num_envs, num_steps, res.epochs, rpu)
        best = max(res.peak.values())
        peak_floor = gflop / best
        print(f"   machine: matmul peak torch {res.peak['torch']:.1f} / numpy {res.peak['numpy']:.1f} GFLOP/s; "
              f"{gflop:.1f} GFLOP per update ({res.fwd_flops / 1e6:.3f} MFLOP per forward) -> compute floor "
              f"{peak_floor:.3f} s at peak; the loop runs at {100 * peak_floor / med:.0f}% of peak")
    if np.isfinite(res.checkpoint_s):
        print(f"   tracking: log_metrics+flush {1e3 * statistics.median([x.tracking_s / x.cycles for x in w]):.2f} ms/cycle;"
              f" one checkpoint {res.checkpoint_s:.3f} s = {res.checkpoint_s / res.checkpoint_interval:.4f} s/update "
              f"amortised over {res.checkpoint_interval}")
    return {"preset": res.preset, "threads": res.threads, "precision": res.precision, "fill": res.fill,
            "s_per_update": spu,
            "cpu_s_per_update": cpu, "env_steps_per_s": sps, "shares": shares, "floor_s": floor,
            "floor_update_s": res.floor_update_s, "floor_act_step_s": res.floor_act_step_s,
            "rollouts_per_update": rpu, "cycles_per_update": cpu_per_update,
            "ratio_to_floor": med / floor, "floor_cpu_s": floor_cpu,
            "ratio_to_floor_cpu": statistics.median(cpu) / floor_cpu, "checkpoint_s": res.checkpoint_s,
            "matmul_peak_gflops": res.peak, "gflop_per_update": gflop, "peak_floor_s": peak_floor}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["accel", "plr-robust", "dr"])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], choices=[1, 2])
    ap.add_argument("--updates", type=int, default=10, help="measured student updates per window")
    ap.add_argument("--warmup", type=int, default=2, help="untimed updates after filling")
    ap.add_argument("--repeats", type=int, default=3, help="timed windows (median and range reported)")
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--num-steps", type=int, default=256)
    ap.add_argument("--capacity", type=int, default=4000)
    ap.add_argument("--fill-fast", action=argparse.BooleanOptionalAction, default=True,
                    help="pre-fill the population with generated levels and random scores (default); "
                         "--no-fill-fast runs real cycles until full")
    ap.add_argument("--max-fill-cycles", type=int, default=1000)
    ap.add_argument("--tracked", action="store_true", help="log metrics to a temp sqlite MLflow store; time a checkpoint")
    ap.add_argument("--floor-repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=str, default=None, help="also write the results here")
    ap.add_argument("--precision", nargs="+", default=["fp32"], choices=["fp32", "bf16"])
    args = ap.parse_args()
    for k in ("updates", "repeats", "num_envs", "num_steps", "capacity"):
        if getattr(args, k) < 1:
            ap.error(f"--{k.replace('_', '-')} must be >= 1")
    if args.warmup < 0:
        ap.error("--warmup must be >= 0")

    print(f"evo-ued train throughput: envs {args.num_envs} x steps {args.num_steps}, capacity {args.capacity}, "
          f"{args.updates} updates x {args.repeats} windows after {args.warmup} warm-up; torch {torch.__version__}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    out = []
    for threads in args.threads:
        for name in args.presets:
            medians = {}
            for precision in args.precision:
                res = run_preset(name, args, threads, precision)
                out.append(report(res, args.num_steps))
                medians[precision] = statistics.median(out[-1]["s_per_update"])
                sys.stdout.flush()
            if len(medians) == 2:
                print(f"   {name} threads={threads}: bf16 / fp32 s/update {medians['bf16'] / medians['fp32']:.3f}")
    print(f"\nload average at the end {os.getloadavg()[0]:.2f} (a shared machine: medians; compare cpu s/update)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
