"""Ray's overhead per run: `evo-ued sweep` (one run, local Ray) vs `evo-ued run`, same config, same machine.

Alternates the two commands ``--repeats`` times in one process and prints medians [range] of:
- start-up: seconds from launching the command to the MLflow run's start (imports and store for
  `run`; plus `ray.init`, worker spawn and task dispatch for `sweep`), and `ray.init` alone;
- s/update: the run's own ``perf/seconds_per_update`` at its end (start-up excluded);
- wall: the whole command.
The ratio sweep/run of the medians is printed last. Usage:
    python bench/sweep_overhead.py --updates 8 --repeats 3 [-- any evo-ued run flags]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time


def _env() -> dict:
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "RAY_USAGE_STATS_ENABLED": "0"}
    env.setdefault("RAY_AUTH_MODE", "disabled")
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def _one(kind: str, flags: list[str], tmp: str) -> dict[str, float]:
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp}/{kind}-{time.time_ns()}.db"
    # Create the store first: its one-off schema creation (~7 s) is not the overhead being measured.
    MlflowClient(uri).search_experiments()
    cmd = ["run", *flags] if kind == "run" else ["sweep", "--presets", "accel", "--seeds", "0", "--poll", "2", *flags]
    t0 = time.time()
    proc = subprocess.run([sys.executable, "-m", "evo_ued.cli", *cmd, "--tracking-uri", uri], cwd=tmp, env=_env(),
                          capture_output=True, text=True)
    wall = time.time() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{kind} failed:\n{proc.stderr[-3000:]}")
    client = MlflowClient(uri)
    runs = [r for e in client.search_experiments() for r in client.search_runs([e.experiment_id])
            if r.data.tags.get("evo_ued.sweep") != "true"]
    (run,) = runs
    out = {"startup_s": run.info.start_time / 1000 - t0, "s_per_update": run.data.metrics["perf/seconds_per_update"],
           "wall_s": wall}
    if kind == "sweep":
        parent = client.get_run(run.data.tags["mlflow.parentRunId"])
        out["ray_init_s"] = float(parent.data.tags["sweep.ray_start_s"])
    return out


def _summary(values: list[float]) -> str:
    return f"{statistics.median(values):.2f} [{min(values):.2f}-{max(values):.2f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ns, extra = ap.parse_known_args()
    extra = [a for a in extra if a != "--"]
    flags = ["--updates", str(ns.updates), "--threads", str(ns.threads), "--act-threads", str(ns.threads),
             "--eval-interval", "0", "--image-interval", "0", "--checkpoint-interval", "0", *extra]
    sweep_flags = [*flags, "--cpus-per-run", str(ns.threads)]
    res: dict[str, list[dict[str, float]]] = {"run": [], "sweep": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(ns.repeats):
            for kind in ("run", "sweep"):  # alternated, so a change in the machine's load hits both
                res[kind].append(_one(kind, flags if kind == "run" else sweep_flags, tmp))
                print(f"repeat {i + 1} {kind}: " + ", ".join(f"{k} {v:.2f}" for k, v in res[kind][-1].items()), flush=True)
    load = os.getloadavg()
    print(f"\nmachine: {os.cpu_count()} CPUs, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} at the end; "
          f"flags: {' '.join(flags)}")
    print(f"{'':>6} {'start-up s':>20} {'s/update':>20} {'wall s':>20} {'ray.init s':>20}")
    for kind, rows in res.items():
        cols = [_summary([r[k] for r in rows]) for k in ("startup_s", "s_per_update", "wall_s")]
        ray_init = _summary([r["ray_init_s"] for r in rows]) if kind == "sweep" else "-"
        print(f"{kind:>6} {cols[0]:>20} {cols[1]:>20} {cols[2]:>20} {ray_init:>20}")
    med = {k: {m: statistics.median(r[m] for r in rows) for m in ("startup_s", "s_per_update", "wall_s")}
           for k, rows in res.items()}
    print(f"\nsweep / run, medians: s/update {med['sweep']['s_per_update'] / med['run']['s_per_update']:.3f}x; "
          f"start-up +{med['sweep']['startup_s'] - med['run']['startup_s']:.2f} s; "
          f"wall +{med['sweep']['wall_s'] - med['run']['wall_s']:.2f} s")


if __name__ == "__main__":
    main()
