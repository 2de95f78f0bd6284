"""Concurrent first use of a fresh sqlite MLflow store: N processes open it at the same instant.

Each child imports everything first, reports ready, then waits for one shared "go" file, so that all
of them reach the store's creation and migration together (where creation and migration can race). The parent counts
children that crashed and checks that the store is usable afterwards.

    python bench/concurrent_store.py --procs 10 --rounds 2
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(uri: str, folder: str, index: int) -> None:
    from evo_ued.tracking.tracker import Tracker

    Path(folder, f"ready-{index}").touch()
    go = Path(folder, "go")
    while not go.exists():
        time.sleep(0.005)
    Tracker.start(uri, "concurrent", run_name=f"p{index}", params={"index": index}).finish()


def one_round(procs: int, timeout: float = 300.0) -> tuple[list[int], list[str], bool, int]:
    """(exit codes, last stderr line of each crash, store usable afterwards, runs in the store)."""
    with tempfile.TemporaryDirectory() as tmp:
        uri = f"sqlite:///{tmp}/store.db"
        env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
        kids = [subprocess.Popen([sys.executable, __file__, "--child", uri, tmp, str(i)], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                for i in range(procs)]
        deadline = time.monotonic() + timeout
        while len(list(Path(tmp).glob("ready-*"))) < procs and time.monotonic() < deadline:
            if any(k.poll() is not None for k in kids):
                break
            time.sleep(0.05)
        Path(tmp, "go").touch()
        codes, crashes = [], []
        for k in kids:
            _, err = k.communicate(timeout=timeout)
            codes.append(k.returncode)
            if k.returncode:
                lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("(Background")]
                crashes.append(lines[-1][:200] if lines else "")
        try:
            from mlflow.tracking import MlflowClient

            exp = MlflowClient(uri).get_experiment_by_name("concurrent")
            runs = len(MlflowClient(uri).search_runs([exp.experiment_id])) if exp else 0
            usable = True
        except Exception as exc:  # noqa: BLE001 - a broken store is the finding being measured
            crashes.append(f"store unusable afterwards: {str(exc).splitlines()[0][:200]}")
            usable, runs = False, 0
    return codes, crashes, usable, runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--procs", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", nargs=3, metavar=("URI", "FOLDER", "INDEX"), help=argparse.SUPPRESS)
    ns = ap.parse_args()
    if ns.child:
        child(ns.child[0], ns.child[1], int(ns.child[2]))
        return
    total = crashed = broken = 0
    for r in range(ns.rounds):
        codes, crashes, usable, runs = one_round(ns.procs)
        total += len(codes)
        crashed += sum(c != 0 for c in codes)
        broken += not usable
        print(f"round {r + 1}: {sum(c != 0 for c in codes)}/{len(codes)} crashed, store usable: {usable}, "
              f"runs recorded: {runs}")
        for line in crashes:
            print(f"  {line}")
    print(f"total: {crashed}/{total} processes crashed; {broken}/{ns.rounds} stores left unusable")


if __name__ == "__main__":
    main()
