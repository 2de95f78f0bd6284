"""What a store holds, as plain data: its runs (``evo-ued runs``, the API's ``list_runs``) and a
sweep's children. Reads only: nothing is created, migrated or marked."""

from __future__ import annotations

import datetime as _dt
from typing import Any

from evo_ued.tracking.retry import with_retry

STATES = ("RUNNING", "FINISHED", "FAILED", "KILLED", "SCHEDULED")
SWEEP_TAG = "evo_ued.sweep"      # "true" on a sweep's parent run (evo_ued.experiments.sweep sets it and reads it here)
PARENT_TAG = "mlflow.parentRunId"
# The held-out solved rate a run reports: its final evaluation (evo-ued eval, report) if it has one,
# else the last training-time evaluation.
HELD_OUT = ("eval/final/mean/solved_rate", "eval/mean/solved_rate")
COLUMNS = ("run_id", "name", "variant", "state", "updates", "held_out_solved", "started", "experiment",
           "sweep", "is_sweep")


def check_state(state: str | None) -> str | None:
    """``state`` upper-cased if it is an MLflow run state, else a one-line ValueError naming them."""
    if state is None:
        return None
    if not isinstance(state, str) or state.strip().upper() not in STATES:
        raise ValueError(f"state {state!r} is not a run state; allowed: {', '.join(s.lower() for s in STATES)}")
    return state.strip().upper()


def list_runs(client: Any, experiment: str | None = None, sweep: str | None = None,
              state: str | None = None) -> list[dict[str, Any]]:
    """The runs of ``client``'s store, newest first, one dict each (:data:`COLUMNS`): of the
    experiment named ``experiment`` (default: every active one), the children of the sweep whose
    parent run id is ``sweep``, in ``state``. Unknown experiments and sweeps are one-line ValueErrors."""
    state = check_state(state)
    if experiment is not None:
        exp = with_retry(client.get_experiment_by_name, experiment)
        if exp is None:
            known = [e.name for e in with_retry(client.search_experiments)]
            raise ValueError(f"no experiment {experiment!r} in {client.tracking_uri}; it holds: "
                             f"{', '.join(known[:20]) or 'none'}")
        experiments = {exp.experiment_id: exp.name}
    else:
        experiments = {e.experiment_id: e.name for e in with_retry(client.search_experiments)}
    if sweep is not None:
        parent = sweep_run(client, sweep)
        experiments = {k: v for k, v in experiments.items() if k == parent.info.experiment_id}
    if not experiments:
        return []
    filters = []
    if sweep is not None:
        filters.append(f"tags.`{PARENT_TAG}` = '{sweep}'")
    if state is not None:
        filters.append(f"attributes.status = '{state}'")
    runs = _search(client, list(experiments), " and ".join(filters))
    return [_row(run, experiments) for run in runs]


def sweep_run(client: Any, sweep: str) -> Any:
    """The parent run of the sweep ``sweep`` (its run id), or a one-line ValueError."""
    import re

    from mlflow.exceptions import MlflowException

    if not isinstance(sweep, str) or not re.fullmatch(r"[0-9a-f]{32}", sweep):
        raise ValueError(f"sweep {sweep!r} is not a sweep id (its parent run's id: 32 hex digits)")
    try:
        run = with_retry(client.get_run, sweep)
    except MlflowException:
        raise ValueError(f"no sweep {sweep!r} in {client.tracking_uri}: no such run") from None
    if run.data.tags.get(SWEEP_TAG) != "true":
        raise ValueError(f"run {sweep} in {client.tracking_uri} is not a sweep (no {SWEEP_TAG} tag); "
                         "give a sweep's id (evo-ued runs lists them with is_sweep)")
    return run


def sweep_children(client: Any, sweep: str) -> list[str]:
    """The run ids of the sweep ``sweep``'s children, oldest first."""
    parent = sweep_run(client, sweep)
    runs = _search(client, [parent.info.experiment_id], f"tags.`{PARENT_TAG}` = '{sweep}'")
    return [r.info.run_id for r in reversed(runs)]


def _search(client: Any, experiment_ids: list[str], filter_string: str) -> list[Any]:
    out: list[Any] = []
    token = None
    while True:
        page = with_retry(client.search_runs, experiment_ids, filter_string=filter_string, max_results=1000,
                          order_by=["attributes.start_time DESC"], page_token=token)
        out.extend(page)
        token = getattr(page, "token", None)
        if not token:
            return out


def _row(run: Any, experiments: dict[str, str]) -> dict[str, Any]:
    metrics, tags = run.data.metrics, run.data.tags
    held = next((metrics[k] for k in HELD_OUT if k in metrics), None)
    updates = metrics.get("perf/updates")
    started = run.info.start_time
    return {
        "run_id": run.info.run_id,
        "name": run.info.run_name or "",
        "variant": tags.get("variant", ""),
        "state": run.info.status,
        "updates": int(updates) if updates is not None else None,
        "held_out_solved": float(held) if held is not None else None,
        "started": _dt.datetime.fromtimestamp(started / 1000).isoformat(timespec="seconds") if started else "",
        "experiment": experiments.get(run.info.experiment_id, run.info.experiment_id),
        "sweep": tags.get(PARENT_TAG, ""),
        "is_sweep": tags.get(SWEEP_TAG) == "true",
    }


def table(rows: list[dict[str, Any]]) -> str:
    """``rows`` as a fixed-width text table (the CLI's output)."""
    head = ("run id", "name", "variant", "state", "updates", "held-out", "started")
    body = [(r["run_id"], r["name"] + (" (sweep)" if r["is_sweep"] else ""), r["variant"] or "-", r["state"],
             "-" if r["updates"] is None else str(r["updates"]),
             "-" if r["held_out_solved"] is None else f"{r['held_out_solved']:.2f}", r["started"].replace("T", " "))
            for r in rows]
    widths = [max(len(str(c)) for c in col) for col in zip(head, *body)]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(line, widths)).rstrip() for line in (head, *body)]
    return "\n".join(lines)
