"""Finding runs and stores named precisely: `evo-ued runs`, the
API's `list_runs` and `load_metrics` of a sweep, the default store found above the current folder,
a busy store named with its holder. The one-line refusals are rows of bench/bad_input_cases.py."""

import fcntl
import json
import os
from pathlib import Path

import pytest
from mlflow.entities import Metric
from mlflow.tracking import MlflowClient

from evo_ued.tracking.uris import DEFAULT_TRACKING_URI, given_uri


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A real store holding a sweep (parent + two children) and a lone run in another experiment, as
    evo-ued tags them (see experiments/sweep.py and experiments/run.py)."""
    root = tmp_path_factory.mktemp("finding")
    uri = f"sqlite:///{root}/runs/mlflow.db"
    (root / "runs").mkdir()
    client = MlflowClient(uri)
    sweep_exp = client.create_experiment("study")
    parent = client.create_run(sweep_exp, run_name="sweep-1", tags={"evo_ued.sweep": "true"}).info.run_id
    children = []
    for i, (variant, status) in enumerate([("accel", "FINISHED"), ("dr", "FAILED")]):
        rid = client.create_run(sweep_exp, run_name=f"{variant}-s0", start_time=1_700_000_000_000 + i * 1000,
                                tags={"mlflow.parentRunId": parent, "sweep.id": parent, "variant": variant}).info.run_id
        client.log_batch(rid, metrics=[Metric("perf/updates", float(u), 0, u) for u in (1, 2)] +
                         [Metric("eval/mean/solved_rate", 0.25 * (i + 1), 0, 2)])
        client.set_terminated(rid, status)
        children.append(rid)
    client.set_terminated(parent, "FINISHED")
    lone_exp = client.create_experiment("evo-ued")
    lone = client.create_run(lone_exp, run_name="accel+fitness=maxmc-s0", tags={"variant": "accel+fitness=maxmc"})
    client.log_batch(lone.info.run_id, metrics=[Metric("eval/final/mean/solved_rate", 0.5, 0, 5),
                                                Metric("eval/mean/solved_rate", 0.1, 0, 5)])
    return root, uri, parent, children, lone.info.run_id


def test_list_runs_filters_by_experiment_sweep_and_state(store):
    from evo_ued.api import list_runs

    root, uri, parent, children, lone = store
    everything = list_runs(uri)
    assert {r["run_id"] for r in everything} == {parent, *children, lone}
    by_id = {r["run_id"]: r for r in everything}
    assert by_id[lone]["held_out_solved"] == 0.5            # the final evaluation wins over training-time
    assert by_id[lone]["state"] == "RUNNING" and by_id[lone]["updates"] is None
    assert by_id[children[1]] | {"started": ""} == {
        "run_id": children[1], "name": "dr-s0", "variant": "dr", "state": "FAILED", "updates": 2,
        "held_out_solved": 0.5, "started": "", "experiment": "study", "sweep": parent, "is_sweep": False}
    assert by_id[parent]["is_sweep"]
    assert [r["run_id"] for r in list_runs(uri, sweep=parent)] == [children[1], children[0]]   # newest first
    assert [r["run_id"] for r in list_runs(uri, sweep=parent, state="failed")] == [children[1]]
    assert [r["run_id"] for r in list_runs(uri, experiment="evo-ued")] == [lone]
    json.dumps(everything)                                     # plain data
    with pytest.raises(ValueError, match="state 'done' is not a run state; allowed: running, finished"):
        list_runs(uri, state="done")
    with pytest.raises(ValueError, match=f"run {lone} in .* is not a sweep"):
        list_runs(uri, sweep=lone)


def test_runs_prints_a_table_or_json(store, capsys):
    from evo_ued.cli import main

    root, uri, parent, children, lone = store
    assert main(["runs", "--tracking-uri", uri, "--sweep", parent]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["run", "id", "name", "variant", "state", "updates", "held-out", "started"]
    assert out[1].split()[:6] == [children[1], "dr-s0", "dr", "FAILED", "2", "0.50"]
    assert out[-1] == f"2 runs in {uri}"
    assert main(["runs", "--tracking-uri", uri, "--state", "FINISHED", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["run_id"] for r in rows} == {parent, children[0]}


def test_load_metrics_of_a_sweep_is_its_childrens(store):
    from evo_ued.api import load_metrics

    root, uri, parent, children, lone = store
    df = load_metrics(parent, uri, keys="perf/updates")
    assert sorted(df.run_id.unique()) == sorted(children) and len(df) == 4
    assert set(load_metrics([parent, children[0]], uri, keys="perf/updates").run_id) == set(children)


def test_the_default_store_is_found_above_the_current_folder(store, monkeypatch, capsys):
    root, uri, parent, children, lone = store
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    (root / "runs" / "mlflow.db").touch()
    deeper = root / "analysis" / "notebooks"
    deeper.mkdir(parents=True)
    monkeypatch.chdir(deeper)
    assert given_uri(None) == (f"sqlite:///{root}/runs/mlflow.db", "found above the current folder")
    from evo_ued.cli import main

    assert main(["runs"]) == 0 and capsys.readouterr().out.endswith(f"4 runs in sqlite:///{root}/runs/mlflow.db\n")
    monkeypatch.chdir(root)
    assert given_uri(None) == (DEFAULT_TRACKING_URI, "in the current folder")
    monkeypatch.chdir(root.parent)   # no runs/mlflow.db here or above (the temp root)
    assert given_uri(None) == (DEFAULT_TRACKING_URI, "made in the current folder")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "sqlite:///x.db")
    assert given_uri(None) == ("sqlite:///x.db", "from $MLFLOW_TRACKING_URI")
    assert given_uri("sqlite:///y.db") == ("sqlite:///y.db", "given")


def test_the_banner_says_where_the_default_store_was_found():
    from evo_ued.config import preset_config
    from evo_ued.experiments.status import banner
    from evo_ued.tracking.locate import resolve_locations

    cfg = resolve_locations(preset_config("dr"))
    text = banner(cfg, "r" * 32, "1", "/c", store_origin="found above the current folder")
    assert f"  store        {cfg.tracking_uri} (found above the current folder)" in text.splitlines()
    assert f"  store        {cfg.tracking_uri}" in banner(cfg, "r" * 32, "1", "/c").splitlines()


def test_a_busy_store_names_the_process_holding_it(tmp_path):
    from evo_ued.tracking.retry import busy, describe_process, lock_holders

    path = tmp_path / "m.db.lock"
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        assert lock_holders(path) == [os.getpid()]
        assert describe_process(os.getpid()).startswith(f"pid {os.getpid()} (")
    assert lock_holders(path) == [] and lock_holders(tmp_path / "missing") == []
    msg = str(busy(str(tmp_path / "m.db"), str(path), 1.0))
    assert msg == (f"tracking store {tmp_path / 'm.db'} is busy (locked by another process); waited 1 s for it. "
                   "Wait for that process to finish, or set EVO_UED_STORE_WAIT to wait longer")


def test_read_only_commands_and_a_refused_sweep_create_no_store(tmp_path, monkeypatch, capsys):
    from conftest import cli_error

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    new = tmp_path / "typo" / "mlflow.db"
    for args in (["runs"], ["report", "b" * 32], ["eval", "b" * 32, "--no-log"],
                 ["sweep", "--presets", "nosuch", "--seeds", "0"]):
        code, lines, err = cli_error([*args, "--tracking-uri", f"sqlite:///{new}"], capsys)
        assert code == 2 and len(lines) == 1, err
    assert list(Path(tmp_path).iterdir()) == []


def test_a_store_still_locked_after_the_retries_is_busy_not_a_raw_sqlite_error(tmp_path, monkeypatch):
    import sqlite3

    from evo_ued.tracking import retry

    monkeypatch.setattr(retry.time, "sleep", lambda s: None)

    class Client:   # an injected fault: every call finds the file locked, as MLflow reports it
        tracking_uri = f"sqlite:///{tmp_path}/m.db"

        def search_experiments(self):
            raise sqlite3.OperationalError("database is locked")

    with pytest.raises(retry.StoreBusyError, match=rf"^tracking store {tmp_path}/m.db is busy \(locked by another "):
        retry.with_retry(Client().search_experiments, attempts=3)
    with pytest.raises(sqlite3.OperationalError):   # no sqlite store to name: the error as it came
        retry.with_retry(lambda: Client().search_experiments(), attempts=2)


def test_the_store_and_a_resume_target_are_looked_up_once(tmp_path, monkeypatch):
    import pickle

    from evo_ued import config as C
    from evo_ued.common.errors import CheckpointError
    from evo_ued.experiments import preflight
    from evo_ued.tracking import locate, uris

    calls = []  # the lookups of the default store (a given URI is only read back)

    def counted(cli_value=None):
        calls.extend([] if cli_value else [cli_value])
        return uris.given_uri(cli_value)

    monkeypatch.setattr(locate, "given_uri", counted)
    monkeypatch.setattr(preflight, "given_uri", counted)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.chdir(tmp_path)
    # A run id with no store: the default store is decided once, for its checkpoint folder and the store asked.
    with pytest.raises(CheckpointError, match="the store sqlite:///runs/mlflow.db does not exist"):
        locate.load_checkpoint("0" * 32)
    assert calls == [None]

    # What `run --resume`'s parser found is handed on: the run's checks neither read the checkpoint again
    # nor look the store up again.
    cfg = C.preset_config("dr")
    state = {"run_id": "a" * 32, "config": C.to_dict(cfg)}
    (tmp_path / "c" / state["run_id"]).mkdir(parents=True)
    found = locate.LoadedCheckpoint(tmp_path / "c" / state["run_id"] / "ckpt-1.pt", state)
    assert found == str(tmp_path / "c" / state["run_id"] / "ckpt-1.pt") and found.state is state
    assert type(pickle.loads(pickle.dumps(found))) is str

    class Checked(Exception):
        pass

    def validated(checked):
        raise Checked

    monkeypatch.setattr(preflight, "load_checkpoint", lambda *a, **k: pytest.fail("the checkpoint was read again"))
    monkeypatch.setattr(preflight, "validate", validated)
    calls.clear()
    with pytest.raises(Checked):
        preflight.prepare(cfg, found)
    assert calls == [None]
