"""evo-ued's metric writer against MLflow's own asynchronous logging, on one sqlite store.

Could ``evo_ued.tracking.tracker.Tracker``'s background writer be replaced by
``MlflowClient.log_batch(..., synchronous=False)``? Both are driven the way a run drives them:
``--cycles`` cycles of ``--metrics`` values each, one call per cycle, optionally ``--gap`` seconds
of simulated training between calls, then everything drained. Printed per side (median of
``--repeats``): the training thread's cost per cycle (the call itself) and the time to drain at the
end, and the ratio of MLflow's to ours. Each repeat uses a fresh store; the two sides alternate.

    python bench/tracking_async.py [--cycles 200] [--metrics 120] [--gap 0.0] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

from mlflow.entities import Metric  # noqa: E402
from mlflow.tracking import MlflowClient  # noqa: E402

from evo_ued.tracking.tracker import Tracker  # noqa: E402


def keys(n: int) -> list[str]:
    return [f"part{i % 7}/metric_{i}" for i in range(n)]


def ours(uri: str, names: list[str], cycles: int, gap: float) -> tuple[float, float]:
    tracker = Tracker.start(uri, "bench", run_name="ours", params={})
    calls = 0.0
    for step in range(cycles):
        t0 = time.perf_counter()
        tracker.log_metrics({k: float(step) for k in names}, step=step)
        calls += time.perf_counter() - t0
        time.sleep(gap)
    t0 = time.perf_counter()
    tracker.finish("FINISHED")
    return calls / cycles, time.perf_counter() - t0


def mlflow_async(uri: str, names: list[str], cycles: int, gap: float) -> tuple[float, float]:
    client = MlflowClient(uri)
    exp = client.create_experiment("bench") if client.get_experiment_by_name("bench") is None \
        else client.get_experiment_by_name("bench").experiment_id
    run = client.create_run(exp, run_name="mlflow-async")
    ops, calls = [], 0.0
    for step in range(cycles):
        t0 = time.perf_counter()
        ts = int(time.time() * 1000)
        ops.append(client.log_batch(run.info.run_id, metrics=[Metric(k, float(step), ts, step) for k in names],
                                    synchronous=False))
        calls += time.perf_counter() - t0
        time.sleep(gap)
    t0 = time.perf_counter()
    for op in ops:
        op.wait()
    client.set_terminated(run.info.run_id, "FINISHED")
    return calls / cycles, time.perf_counter() - t0


def check(uri: str, names: list[str], cycles: int) -> None:
    """Both sides must have written every value: a writer that drops metrics is not faster."""
    client = MlflowClient(uri)
    for run in client.search_runs([client.get_experiment_by_name("bench").experiment_id]):
        got = len(client.get_metric_history(run.info.run_id, names[-1]))
        if got != cycles:
            raise SystemExit(f"{run.info.run_name} wrote {got} of {cycles} values of {names[-1]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=200)
    ap.add_argument("--metrics", type=int, default=120)
    ap.add_argument("--gap", type=float, default=0.0, help="seconds of simulated training between cycles")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    names = keys(args.metrics)
    res: dict[str, list[tuple[float, float]]] = {"ours": [], "mlflow": []}
    for _ in range(args.repeats):
        for side, fn in (("ours", ours), ("mlflow", mlflow_async)):
            with tempfile.TemporaryDirectory() as d:
                uri = f"sqlite:///{d}/mlflow.db"
                res[side].append(fn(uri, names, args.cycles, args.gap))
                check(uri, names, args.cycles)
    print(f"{args.cycles} cycles x {args.metrics} metrics, gap {args.gap} s, {args.repeats} repeats (medians)")
    med = {s: (statistics.median(c for c, _ in v), statistics.median(d for _, d in v)) for s, v in res.items()}
    for s, (c, d) in med.items():
        print(f"  {s:7s} call {1e3 * c:.3f} ms/cycle   drain {d:.3f} s")
    print(f"  mlflow / ours: call {med['mlflow'][0] / med['ours'][0]:.2f}x   drain {med['mlflow'][1] / med['ours'][1]:.2f}x")


if __name__ == "__main__":
    main()
