"""One evo-ued run of the parity bench: a preset for a budget of gradient updates, every cycle's
training metrics to a CSV, held-out evaluation along the way and at the end.

    python bench/parity/evo_run.py --preset jaxued-accel --seed 0 --updates 400 --out evo-accel-s0.csv \\
        [--set replay_refill=draw --set ppo.entropy_coef=0]

Rows have ``kind`` = ``new`` / ``replay`` (one per cycle: ``updates`` after it and the cycle's
metrics, e.g. ``student/replay_levels_solved``, ``levels/edited/walls``), ``eval`` (the mazes JaxUED
has too, every ``--eval-every`` updates, as JaxUED's examples evaluate) or ``final`` (every held-out
maze of the paper's Table 3, ``--final-episodes`` each, after the last update).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import tomllib

from evo_ued.levels import heldout
from evo_ued.config import apply_overrides, preset_config, validate
from evo_ued.student.evaluate import evaluate
from evo_ued.algorithms.loop import Loop

SHARED_MAZES = ["SixteenRooms", "Labyrinth", "Maze"]  # JaxUED's SixteenRooms, Labyrinth, StandardMaze


def overrides(pairs: list[str]) -> dict:
    """``key=value`` pairs (dotted keys for ppo.*) as a config dict; values parse as TOML values."""
    out: dict = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep:
            raise SystemExit(f"evo_run.py: --set {pair!r} is not key=value")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        if key.startswith("ppo."):
            out.setdefault("ppo", {})[key[4:]] = value
        else:
            out[key] = value
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--updates", type=int, default=400)
    ap.add_argument("--out", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override")
    ap.add_argument("--eval-every", type=int, default=100)
    ap.add_argument("--eval-episodes", type=int, default=100)
    ap.add_argument("--final-episodes", type=int, default=100)
    args = ap.parse_args()

    cfg = apply_overrides(preset_config(args.preset), {"seed": args.seed, "updates": args.updates, "threads": 1,
                                                       "act_threads": 1, **overrides(args.set)}, "--set")
    cfg = validate(cfg)
    loop = Loop(cfg)
    rows: list[dict] = []
    t0 = time.perf_counter()
    next_eval = args.eval_every

    def eval_rows(kind: str, mazes: list[str], episodes: int) -> None:
        for r in evaluate(loop.student, mazes, episodes, seed=cfg.seed + loop.updates):
            rows.append({"kind": kind, "updates": loop.updates, "maze": r.name, "solved_rate": r.solved_rate,
                         "return": r.mean_return, "episodes": r.episodes})

    while loop.updates < cfg.updates:
        st = loop.cycle()
        rows.append({"kind": st.kind, "updates": loop.updates, "cycle": loop.cycles,
                     "wall_s": time.perf_counter() - t0, **st.metrics})
        if args.eval_every and loop.updates >= next_eval:
            eval_rows("eval", SHARED_MAZES, args.eval_episodes)
            next_eval += args.eval_every
        if loop.cycles % 50 == 0:
            print(f"[evo_run] {args.preset} s{args.seed}: {loop.updates}/{cfg.updates} updates, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    eval_rows("final", heldout.names("maze"), args.final_episodes)

    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print(f"[evo_run] {args.preset} s{args.seed}: done, {loop.updates} updates in {time.perf_counter() - t0:.0f} s "
          f"-> {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
