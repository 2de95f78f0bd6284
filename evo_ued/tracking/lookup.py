"""Finding what a store already holds: the run to resume, its logged steps, an experiment by name."""

from __future__ import annotations

from typing import Any

from evo_ued.tracking.retry import with_retry
from evo_ued.tracking.uris import default_artifact_location


def resumable_run(client: Any, tracking_uri: str, run_id: str, experiment: str) -> Any:
    """The run ``run_id`` of ``experiment``, or a one-line ValueError saying why it cannot be resumed."""
    from mlflow.exceptions import MlflowException

    try:
        run = with_retry(client.get_run, run_id)
    except MlflowException:
        raise ValueError(f"cannot resume run {run_id!r}: no such run in {tracking_uri}; give the store it was "
                         "recorded in with --tracking-uri") from None
    if run.info.lifecycle_stage != "active":
        raise ValueError(f"cannot resume run {run_id!r}: it is deleted")
    name = with_retry(client.get_experiment, run.info.experiment_id).name
    if name != experiment:
        raise ValueError(f"cannot resume run {run_id!r} in experiment {experiment!r}: it belongs to experiment {name!r}, and "
                         "MLflow runs cannot move between experiments")
    return run


def latest_steps(client: Any, run: Any) -> dict[str, int]:
    """The highest logged step of each metric of ``run``. MLflow's run data holds each key's latest
    metric (highest step) with its step; the per-key history is the slow fallback."""
    latest = getattr(run.data, "_metric_objs", None)
    if latest is not None:
        return {m.key: int(m.step) for m in latest}
    return {key: max(m.step for m in with_retry(client.get_metric_history, run.info.run_id, key))
            for key in run.data.metrics}


def get_or_create_experiment(client: Any, tracking_uri: str, name: str) -> str:
    from mlflow.exceptions import MlflowException

    exp = with_retry(client.get_experiment_by_name, name)
    if exp is None:
        try:
            return with_retry(
                client.create_experiment, name, artifact_location=default_artifact_location(tracking_uri, name)
            )
        except MlflowException as e:
            # Another process created it between our lookup and create.
            exp = with_retry(client.get_experiment_by_name, name)
            if exp is None:
                raise ValueError(f"cannot create experiment {name!r} in {tracking_uri}: {e.message}") from None
    if exp.lifecycle_stage != "active":
        raise ValueError(
            f"experiment {name!r} is deleted in {tracking_uri}; restore it (mlflow experiments restore) "
            "or choose another name"
        )
    return exp.experiment_id
