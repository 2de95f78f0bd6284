"""One cell as a Ray task, idempotent under the cell's file lock: skip a FINISHED child run, continue
an unfinished one from its newest checkpoint, restart one that died before its first checkpoint.

The lock is held by the training process, so the OS releases it when that process dies however it
dies; a task orphaned by a killed driver still holds it, and a resumed sweep waits for it instead of
training the same cell twice.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any

from evo_ued import config as C
from evo_ued.experiments.sweep.spec import Cell
from evo_ued.experiments.sweep.store import cell_tags, find_child, newest_checkpoint
from evo_ued.tracking.store import client_for


def lock_dir(root: str | Path, sweep_id: str) -> Path:
    """The sweep's locks and worker notes, ``<checkpoint root>/sweeps/<sweep id>``."""
    return Path(root) / "sweeps" / sweep_id


def task_job(cell: Cell, cfg: C.RunConfig, sweep_id: str, exp_id: str, uri: str) -> dict[str, Any]:
    """What a task is sent: plain values, so any Ray worker rebuilds the cell and its config."""
    return {"preset": cell.preset, "seed": cell.seed, "settings": [list(s) for s in cell.settings],
            "sweep_id": sweep_id, "experiment_id": exp_id, "tracking_uri": uri,
            "checkpoint_root": cfg.checkpoint_dir, "threads": cfg.threads, "config": C.to_dict(cfg)}


def train_cell(job: dict[str, Any]) -> dict[str, Any]:
    """One cell, in a Ray worker: skip if finished, else train (resuming its newest checkpoint)."""
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    import torch
    from filelock import FileLock

    from evo_ued.experiments.run import run

    # Ray reuses workers and an imported torch ignores OMP_NUM_THREADS set later: set it here.
    torch.set_num_threads(int(job["threads"]))
    cell = Cell(job["preset"], int(job["seed"]), tuple((k, v) for k, v in job.get("settings", ())))
    sweep_id, root = job["sweep_id"], Path(job["checkpoint_root"])
    locks = lock_dir(root, sweep_id)
    locks.mkdir(parents=True, exist_ok=True)
    with FileLock(str(locks / f"{cell.key}.lock")):
        (locks / f"{cell.key}.worker").write_text(f"{os.getpid()} {socket.gethostname()}\n")
        client = client_for(job["tracking_uri"])
        child = find_child(client, job["experiment_id"], sweep_id, cell)
        resume = None
        if child is not None and child.info.status == "FINISHED":
            return {"run_id": child.info.run_id, "status": "FINISHED", "skipped": True}
        if child is not None:
            resume = newest_checkpoint(job["tracking_uri"], child.info.run_id, job["config"].get("checkpoint_dir"))
            if resume is None:  # died before its first checkpoint: nothing to continue
                client.set_tag(child.info.run_id, "sweep.discarded", "no checkpoint; the cell restarted")
                client.delete_run(child.info.run_id)
        result = run(C.from_dict(job["config"]), resume=None if resume is None else str(resume), progress=False,
                     extra_tags=cell_tags(sweep_id, cell))
        return {"run_id": result.run_id, "status": result.status, "skipped": False, "updates": result.updates}
