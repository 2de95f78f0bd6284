"""Reliability: concurrent first use of a store, livelock detection, checkpoint I/O
fallbacks, idempotent logging after kill -9, stale RUNNING runs, artifact rotation."""

import os
import sqlite3
import subprocess
import sys

import numpy as np
import pytest
from conftest import bench_module

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.tracking.locate import FALLBACK_ROOT, load_checkpoint
from evo_ued.config import apply_overrides, preset_config

TINY = ["--num-envs", "4", "--num-steps", "16", "--capacity", "8", "--grid-size", "7", "--max-steps", "12",
        "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0", "--seed", "3"]


def _bench():
    return bench_module("concurrent_store.py")


# -- 1. concurrent first use ------------------------------------------------------------------------

def test_processes_opening_a_fresh_store_at_once_all_succeed():
    # Real processes released at one instant onto a fresh sqlite store. Without the lock ~5 of 6
    # crashed in every round, so one round catches the regression.
    codes, crashes, usable, runs = _bench().one_round(6)
    assert codes == [0] * 6, crashes
    assert usable and runs == 6


def test_half_migrated_store_is_refused_with_the_way_out(tmp_path):
    from evo_ued.tracking.store import StoreError, open_store

    db = tmp_path / "half.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE experiments (id INTEGER)")
    con.execute("CREATE TABLE _alembic_tmp_tags (id INTEGER)")  # what an interrupted migration leaves
    con.commit()
    con.close()
    before = db.read_bytes()
    with pytest.raises(StoreError) as info:
        open_store(f"sqlite:///{db}")
    msg = str(info.value)
    assert "half-migrated" in msg and "_alembic_tmp_tags" in msg and "mlflow db upgrade" in msg and "\n" not in msg
    assert db.read_bytes() == before  # not touched further


# -- 2. livelock --------------------------------------------------------------------------------------

LIVELOCK = '''
import numpy as np
from evo_ued import Level

def never(rollout, ctx):
    return np.full(len(rollout.levels), -np.inf)

def same(rng, size=15, **kw):
    return Level.empty(size, goal=(1, 1), agent=(2, 2))
'''


@pytest.mark.parametrize("override, fragment", [
    ({"fitness": "rel14live:never"}, "fitness 'rel14live:never' scored no level"),
    ({"generator": "rel14live:same"}, "generator 'rel14live:same' makes no new levels on a 7x7 grid"),
])
def test_a_population_that_cannot_fill_stops_the_loop(tmp_path, monkeypatch, override, fragment):
    from evo_ued.algorithms.loop import STALL_CYCLES, LivelockError, Loop

    (tmp_path / "rel14live.py").write_text(LIVELOCK)
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = apply_overrides(preset_config("accel"), dict(num_envs=4, num_steps=16, capacity=8, grid_size=7,
                                                       max_steps=12, threads=1, act_threads=1, **override), "test")
    loop = Loop(cfg)
    with pytest.raises(LivelockError, match=fragment) as info:
        for _ in range(STALL_CYCLES + 5):
            loop.cycle()
    assert loop.updates == 0 and loop.cycles >= STALL_CYCLES and "\n" not in str(info.value)
    assert "--" in str(info.value)  # names the flags that fix it


# -- 5. checkpoint I/O ------------------------------------------------------------------------------

def test_a_bad_newest_checkpoint_falls_back_to_the_newest_readable(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    folder = FALLBACK_ROOT / ("a" * 32)
    ckpt.save({"n": 1}, folder / "ckpt-1.pt")
    good = ckpt.save({"n": 2, "a": np.arange(1000)}, folder / "ckpt-2.pt")
    (folder / "ckpt-3.pt").write_bytes(good.read_bytes()[:300])  # torn
    (folder / "ckpt-4.pt").write_bytes(os.urandom(2000))  # garbage
    (folder / "ckpt-5.pt").write_bytes(b"")  # zero bytes (torch's EOFError has no message)
    path, state = load_checkpoint("a" * 32)
    assert path == good.resolve() and state["n"] == 2
    warnings = capsys.readouterr().err.splitlines()
    assert [w.split("ckpt-")[1][:4] for w in warnings] == ["5.pt", "4.pt", "3.pt"]
    assert all(w.startswith("warning: skipping") and w.endswith(f"using {good.resolve()}") for w in warnings)
    assert not any("weights_only" in w for w in warnings)


def test_temp_files_of_dead_writers_are_removed_at_start(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = tmp_path / "run"
    folder.mkdir()
    stale = folder / f".ckpt-7.pt{ckpt.TMP_MARK}{dead.pid}"
    live = folder / f".ckpt-7.pt{ckpt.TMP_MARK}{os.getppid()}"
    stale.write_bytes(b"partial")
    live.write_bytes(b"being written")
    assert ckpt.remove_stale_temps(tmp_path) == [stale]
    assert not stale.exists() and live.exists()


def test_a_checkpoint_folder_that_cannot_be_written_is_one_line():
    with pytest.raises(ckpt.CheckpointError, match=r"^cannot write checkpoint /proc/evo-ued/ckpt-1\.pt: .*; "
                                                   r"the previous checkpoint is kept$"):
        ckpt.save({"n": 1}, "/proc/evo-ued/ckpt-1.pt")


# -- 6. kill -9: idempotent logging, stale RUNNING runs, rotated artifact copies ---------------------

KILLER = '''
import os, signal, time
from evo_ued.fitness import pvl

calls = 0

def pvl_kill(rollout, ctx):
    """pvl; at call EVO_KILL_AT the process SIGKILLs itself, after the tracker's 2 s background flush."""
    global calls
    calls += 1
    if calls == int(os.environ.get("EVO_KILL_AT", "0")):
        time.sleep(3)
        os.kill(os.getpid(), signal.SIGKILL)
    return pvl(rollout, ctx)
'''


def _evo(args, cwd, kill_at=0):
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": str(cwd), "EVO_KILL_AT": str(kill_at)}
    env.pop("MLFLOW_TRACKING_URI", None)
    return subprocess.run([sys.executable, "-m", "evo_ued.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=400)


def _runs(uri):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    return client, {r.info.run_name: r for r in client.search_runs([e.experiment_id for e in client.search_experiments()])}


def test_kill_9_then_resume_logs_each_metric_step_once_and_stale_runs_are_marked(tmp_path, monkeypatch, capsys):
    (tmp_path / "killer.py").write_text(KILLER)
    uri = f"sqlite:///{tmp_path}/s.db"
    # DR trains every cycle; the dry run is the fitness's first call, cycle k its call k + 1.
    common = ["--preset", "dr", "--fitness", "killer:pvl_kill", "--tracking-uri", uri, *TINY]
    early = _evo(["run", "--updates", "6", "--checkpoint-interval", "100", "--run-name", "early", *common],
                 tmp_path, kill_at=3)
    assert early.returncode == -9, early.stderr[-2000:]
    client, runs = _runs(uri)
    assert runs["early"].info.status == "RUNNING"  # killed before its first checkpoint

    from evo_ued.tracking.tracker import Tracker

    alive = Tracker.start(uri, "alive")  # RUNNING, its process (this one) alive: never marked
    # Killed in cycle 6: checkpoint at 3, metrics of step 4 already in the store (a step is written
    # when the next one starts).
    late = _evo(["run", "--updates", "6", "--checkpoint-interval", "3", "--keep-checkpoints", "1",
                 "--run-name", "late", *common], tmp_path, kill_at=7)
    assert late.returncode == -9, late.stderr[-2000:]
    client, runs = _runs(uri)
    early_run = client.get_run(runs["early"].info.run_id)
    assert early_run.info.status == "KILLED" and "evo_ued.stale" in early_run.data.tags  # marked by the next start
    assert client.get_run(alive.run_id).info.status == "RUNNING"
    alive.finish()
    run_id = runs["late"].info.run_id
    logged = {m.step for m in client.get_metric_history(run_id, "student/policy_loss")}
    assert max(logged) > 3  # cycles after the checkpoint were logged before the kill

    resumed = _evo(["run", "--resume", run_id, "--fitness", "killer:pvl_kill", "--tracking-uri", uri], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"run {run_id}: finished at 6 updates" in resumed.stdout
    assert client.get_run(run_id).info.status == "FINISHED"
    with sqlite3.connect(tmp_path / "s.db") as con:
        dupes = con.execute("SELECT key, step, COUNT(*) FROM metrics WHERE run_uuid = ? GROUP BY key, step "
                            "HAVING COUNT(*) > 1", (run_id,)).fetchall()
        keys = con.execute("SELECT COUNT(DISTINCT key) FROM metrics WHERE run_uuid = ?", (run_id,)).fetchone()[0]
    assert dupes == [] and keys > 10
    hist = client.get_metric_history(run_id, "student/policy_loss")
    assert sorted(m.step for m in hist) == [1, 2, 3, 4, 5, 6]
    # Artifact copies follow --keep-checkpoints like the local files.
    arts = [a.path for a in client.list_artifacts(run_id, "checkpoints")]
    assert arts == ["checkpoints/ckpt-6.pt"]
    # The run lock's guard file (.run.lock.guard) stays: deleting a file lock others may wait on races.
    assert [p.name for p in (tmp_path / "checkpoints" / run_id).iterdir() if not p.name.startswith(".")] == ["ckpt-6.pt"]

    # A well-formed checkpoint of this run that lacks the training state: one line, no run touched.
    from conftest import cli_error

    from evo_ued.config import from_dict, to_dict

    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    state = ckpt.load(tmp_path / "checkpoints" / run_id / "ckpt-6.pt")
    ckpt.save({"config": to_dict(from_dict(state["config"])), "run_id": run_id, "loop": {"student": {}}},
              tmp_path / "hollow.pt")
    code, lines, err = cli_error(["run", "--resume", "hollow.pt", "--fitness", "killer:pvl_kill", "--tracking-uri", uri,
                                  "--checkpoint-dir", str(tmp_path / "checkpoints")], capsys)
    assert code == 2 and len(lines) == 1 and "does not hold a complete evo-ued state" in lines[0], err
    assert client.get_run(run_id).info.status == "FINISHED"
