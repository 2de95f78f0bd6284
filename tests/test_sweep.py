"""`evo-ued sweep` with a real Ray (a head started by the tests, and the default private local Ray),
real MLflow stores and real training runs."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import TINY_RUN, cli_env, evo_cli, free_port, stop_group
from evo_ued.experiments import sweep as S


def test_parse_seeds_and_presets():
    assert S.parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert S.parse_seeds("0,3, 7") == [0, 3, 7]
    assert S.parse_seeds("0-1,9") == [0, 1, 9]
    for bad in ("", " ", "a", "1-", "-1", "3-1", "0,,1", "1.5", "0-2,2"):
        with pytest.raises(S.SweepError):
            S.parse_seeds(bad)
    assert S.parse_presets("accel, dr") == ["accel", "dr"]
    for bad in ("", "accel,nope", "dr,dr"):
        with pytest.raises(S.SweepError):
            S.parse_presets(bad)


def test_gpus_per_run_is_rays_gpu_request():
    spec = S.SweepSpec(["accel"], [0, 1, 2, 3, 4], cpus_per_run=2, gpus_per_run=0.2)
    opts = S.task_options(spec)
    assert opts["num_gpus"] == 0.2 and opts["num_cpus"] == 2 and int(1 / opts["num_gpus"] + 1e-9) == 5
    assert S.task_options(S.SweepSpec(["dr"], [0]))["num_gpus"] == 0.0   # CPU runs by default
    for bad in (-0.5, 1.5, float("nan")):
        with pytest.raises(S.SweepError, match="--gpus-per-run"):
            S.check_fits(S.SweepSpec(["dr"], [0], gpus_per_run=bad), None, "auto")


def test_gpus_per_run_without_a_gpu_is_one_line(capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    err = _one_line_error(capsys, ["--presets", "dr", "--seeds", "0", "--gpus-per-run", "0.2",
                                   "--tracking-uri", f"sqlite:///{tmp_path}/never.db"])
    assert "--gpus-per-run 0.2 needs a GPU; this machine has 0" in err
    assert not (tmp_path / "never.db").exists()


def _one_line_error(capsys, argv):
    rc = S.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("evo-ued sweep: error:"), err
    return err


def test_bad_input_is_one_line_before_any_work(cluster_sweep, capsys, tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    monkeypatch.chdir(tmp_path)
    tmp, uri, sweep_id, _ = cluster_sweep
    fresh = f"sqlite:///{tmp_path}/never.db"
    assert "unknown preset 'nope'" in _one_line_error(capsys, ["--presets", "accel,nope", "--seeds", "0", "--tracking-uri", fresh])
    assert "--seeds" in _one_line_error(capsys, ["--presets", "accel", "--seeds", "", "--tracking-uri", fresh])
    assert "--seeds" in _one_line_error(capsys, ["--presets", "accel", "--seeds", "2-x", "--tracking-uri", fresh])
    t0 = time.monotonic()
    err = _one_line_error(capsys, ["--presets", "accel", "--seeds", "0", "--address", f"127.0.0.1:{free_port()}",
                                   "--tracking-uri", fresh])
    assert "cannot reach a Ray cluster" in err and time.monotonic() - t0 < 15
    assert "--cpus-per-run" in _one_line_error(capsys, ["--presets", "accel", "--seeds", "0", "--cpus-per-run", "64",
                                                        "--tracking-uri", fresh])
    assert "set by the sweep" in _one_line_error(capsys, ["--presets", "accel", "--seeds", "0", "--seed", "3",
                                                          "--tracking-uri", fresh])
    assert not (tmp_path / "never.db").exists()  # nothing was created by bad input
    child = MlflowClient(uri).search_runs([MlflowClient(uri).get_run(sweep_id).info.experiment_id],
                                          f"tags.mlflow.parentRunId = '{sweep_id}'")[0]
    assert "is not a sweep" in _one_line_error(capsys, ["--resume", child.info.run_id, "--tracking-uri", uri])
    assert "not a run" in _one_line_error(capsys, ["--resume", "0" * 32, "--tracking-uri", uri])


def test_cluster_sweep_has_parent_and_tagged_child_runs(cluster_sweep):
    from mlflow.tracking import MlflowClient

    tmp, uri, sweep_id, stderr = cluster_sweep
    client = MlflowClient(uri)
    parent = client.get_run(sweep_id)
    assert parent.info.status == "FINISHED" and parent.data.tags[S.SWEEP_TAG] == "true"
    assert "--address" in parent.data.tags["sweep.command"] and parent.data.params["presets"] == "accel,dr"
    exp = client.get_experiment(parent.info.experiment_id)
    assert exp.name == "tiny-sweep"
    runs = client.search_runs([exp.experiment_id])
    kids = [r for r in runs if r.info.run_id != sweep_id]
    assert len(runs) == 5 and len(kids) == 4  # one experiment per sweep: the parent and its 4 children
    cells = set()
    for r in kids:
        t = r.data.tags
        assert t["mlflow.parentRunId"] == sweep_id and t["sweep.id"] == sweep_id
        assert t["algorithm"] == {"accel": "ACCEL", "dr": "DR"}[t["preset"]]
        assert r.data.params["seed"] == t["seed"] and r.data.params["preset"] == t["preset"]
        assert r.info.status == "FINISHED" and r.data.metrics["perf/updates"] == 3
        assert r.data.params["threads"] == "1" and r.data.params["act_threads"] == "1"  # --cpus-per-run 1
        assert r.data.params["updates"] == "3" and r.data.params["num_envs"] == "4"  # the run flags reached every run
        cells.add((t["preset"], t["seed"]))
        ckpts = Path(parent.data.tags["sweep.checkpoint_root"], r.info.run_id)
        assert (ckpts / "ckpt-3.pt").is_file()
    assert cells == {("accel", "0"), ("accel", "1"), ("dr", "0"), ("dr", "1")}


def test_progress_is_plain_lines_without_a_tty(cluster_sweep):
    _, _, _, stderr = cluster_sweep
    assert "\x1b[" not in stderr
    run_lines = [l for l in stderr.splitlines() if re.match(r"^\s*(accel|dr) s[01]\s+\d+/3\s+upd", l)]
    assert any(re.search(r"3/3\s+upd\s+\d+\.\d\d s/upd\s+held-out solved \d\.\d\d\s+finished", l) for l in run_lines)
    assert {l.split()[0] + l.split()[1] for l in run_lines} == {"accels0", "accels1", "drs0", "drs1"}
    assert re.search(r"\[#{30}\] 4/4 runs finished, 12/12 updates \(100%\)", stderr)


def test_resume_of_a_finished_sweep_trains_nothing(cluster_sweep, capsys):
    from mlflow.tracking import MlflowClient

    tmp, uri, sweep_id, _ = cluster_sweep
    client = MlflowClient(uri)
    exp_id = client.get_run(sweep_id).info.experiment_id

    def state():
        return sorted((r.info.run_id, r.info.end_time, len(client.get_metric_history(r.info.run_id, "student/policy_loss")))
                      for r in client.search_runs([exp_id], f"tags.mlflow.parentRunId = '{sweep_id}'"))

    before = state()
    assert S.main(["--resume", sweep_id, "--tracking-uri", uri, "--poll", "1"]) == 0
    assert "nothing to train" in capsys.readouterr().err
    assert state() == before and client.get_run(sweep_id).info.status == "FINISHED"


def test_default_sweep_starts_a_private_local_ray(tmp_path):
    uri = f"sqlite:///{tmp_path}/local.db"
    args = [a if a != "3" else "1" for a in TINY_RUN]  # 1 update
    proc = evo_cli(["sweep", "--presets", "dr", "--seeds", "5", "--tracking-uri", uri, "--poll", "1", *args], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    from mlflow.tracking import MlflowClient

    sweep_id = re.search(r"sweep ([0-9a-f]{32}):", proc.stderr).group(1)
    client = MlflowClient(uri)
    kids = client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'")
    assert [(r.data.tags["preset"], r.data.tags["seed"], r.info.status) for r in kids] == [("dr", "5", "FINISHED")]
    assert float(client.get_run(sweep_id).data.tags["sweep.ray_start_s"]) > 0
    assert (tmp_path / "checkpoints" / kids[0].info.run_id / "ckpt-1.pt").is_file()  # next to the store


def _wait(what, predicate, timeout=400, every=0.5):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(every)


RESUME_FLAGS = ["--presets", "accel,dr", "--seeds", "0", "--cpus", "1", "--cpus-per-run", "1", "--poll", "1",
                "--updates", "12", "--grid-size", "7", "--num-envs", "4", "--num-steps", "16", "--capacity", "16",
                "--max-steps", "20", "--eval-interval", "2", "--eval-episodes", "2", "--eval-mazes", "SixteenRooms",
                "--checkpoint-interval", "2", "--image-interval", "0"]
COMPARED = ("eval/mean/solved_rate", "student/policy_loss", "student/value_loss", "population/walls_mean",
            "levels/new/walls")


@pytest.mark.slow
def test_sigkill_of_worker_and_driver_then_resume_equals_an_uninterrupted_sweep(tmp_path):
    """A worker SIGKILLed mid-run (Ray retries it, from its checkpoint), then, with that run mid-run
    again, the driver SIGKILLed (and the worker it orphaned, as a machine restart would), then
    `--resume`: every result equals an uninterrupted sweep's at 1 thread, bit for bit; finished runs
    are not touched, and no update is trained twice beyond those since the checkpoint resumed from."""
    import torch
    from mlflow.entities import ViewType
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms import checkpoint as ckpt

    (tmp_path / "ref").mkdir()
    (tmp_path / "cut").mkdir()
    ref_uri, uri = f"sqlite:///{tmp_path}/ref/store.db", f"sqlite:///{tmp_path}/cut/store.db"
    ref = evo_cli(["sweep", *RESUME_FLAGS, "--tracking-uri", ref_uri, "--experiment", "ref"], cwd=tmp_path / "ref")
    assert ref.returncode == 0, ref.stderr[-4000:]

    log = open(tmp_path / "driver.log", "w")
    driver = subprocess.Popen([sys.executable, "-m", "evo_ued.cli", "sweep", *RESUME_FLAGS, "--tracking-uri", uri,
                               "--experiment", "cut"], cwd=tmp_path / "cut", env=cli_env(), stdout=log,
                              stderr=subprocess.STDOUT, start_new_session=True)
    try:
        sid = _wait("the sweep id", lambda: (m := re.search(r"sweep ([0-9a-f]{32}):", (tmp_path / "driver.log").read_text()))
                    and m.group(1))
        root = tmp_path / "cut" / "checkpoints"
        locks = root / "sweeps" / sid
        client = MlflowClient(uri)
        exp_id = client.get_run(sid).info.experiment_id

        def child(preset):
            runs = client.search_runs([exp_id], f"tags.mlflow.parentRunId = '{sid}' and tags.preset = '{preset}'",
                                      run_view_type=ViewType.ALL)
            assert len(runs) <= 1, "a cell got a second run"
            return runs[0] if runs else None

        def newest(preset):
            r = child(preset)
            found = ckpt.latest(root / r.info.run_id) if r is not None and (root / r.info.run_id).is_dir() else None
            return int(found.stem.split("-")[1]) if found is not None else 0

        def worker(preset):
            f = locks / f"{preset}-s0.worker"
            return int(f.read_text().split()[0]) if f.is_file() else None

        # 1. SIGKILL the worker of whichever run went first, once it has a checkpoint.
        cell = _wait("a run with a checkpoint", lambda: next((p for p in ("accel", "dr") if 2 <= newest(p) <= 6), None))
        run_id, pid, k = child(cell).info.run_id, worker(cell), newest(cell)
        os.kill(pid, signal.SIGKILL)
        # Ray re-runs the task in a new worker (behind queued work), which continues the same run.
        _wait("Ray's retry", lambda: worker(cell) not in (None, pid), timeout=600)
        _wait("a checkpoint of the retried run", lambda: newest(cell) >= k + 2)
        assert 2 <= k + 2 <= newest(cell) < 12, "the retried run finished before the driver could be killed"
        assert child(cell).info.run_id == run_id
        # 2. SIGKILL the driver while that run is mid-run again, and the worker it orphaned.
        orphan = worker(cell)
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=30)
        try:
            os.kill(orphan, signal.SIGKILL)
        except ProcessLookupError:
            pass
        assert child(cell).info.status == "RUNNING"  # nobody ended it
        finished = {p: child(p).info.end_time for p in ("accel", "dr") if child(p) and child(p).info.status == "FINISHED"}
        # 3. Resume.
        res = evo_cli(["sweep", "--resume", sid, "--tracking-uri", uri, "--poll", "1", "--cpus", "1"], cwd=tmp_path / "cut")
        assert res.returncode == 0, res.stderr[-4000:]
        assert f"({len(finished)} finished already)" in res.stderr
    finally:
        stop_group(driver)  # the killed driver's local Ray, if any of it is left
        log.close()

    assert client.get_run(sid).info.status == "FINISHED"
    for p, end in finished.items():
        assert child(p).info.end_time == end  # a finished run was not touched
    assert child(cell).info.run_id == run_id and child(cell).info.status == "FINISHED"
    rclient = MlflowClient(ref_uri)
    ref_exp = rclient.get_experiment_by_name("ref").experiment_id
    for preset in ("accel", "dr"):
        mine = child(preset)
        (theirs,) = rclient.search_runs([ref_exp], f"tags.preset = '{preset}'")
        a = ckpt.load(root / mine.info.run_id / "ckpt-12.pt")["loop"]
        b = ckpt.load(tmp_path / "ref" / "checkpoints" / theirs.info.run_id / "ckpt-12.pt")["loop"]
        assert a["counters"] == b["counters"]
        for key, v in b["student"].items():
            assert torch.equal(a["student"][key], v), (preset, key)
        for key in COMPARED:
            ref_hist, hist = _by_step(rclient, theirs.info.run_id, key), _by_step(client, mine.info.run_id, key)
            # Same steps, and at each step the same values (a step logs one value per cycle; the
            # cycles after the checkpoint a killed run resumed from logged theirs twice, equal).
            assert hist == ref_hist, (preset, key)
        policy = client.get_metric_history(mine.info.run_id, "student/policy_loss")
        ref_policy = rclient.get_metric_history(theirs.info.run_id, "student/policy_loss")
        # One value per update: at most the 2 updates after a checkpoint are redone per kill.
        assert len(policy) <= len(ref_policy) + (4 if preset == cell else 0), (preset, len(policy), len(ref_policy))


def _by_step(client, run_id, key):
    out = {}
    for m in client.get_metric_history(run_id, key):
        out.setdefault(m.step, set()).add("nan" if m.value != m.value else m.value)
    return out


def test_progress_redraws_in_place_on_a_terminal(cluster_sweep):
    import io

    from mlflow.tracking import MlflowClient

    from evo_ued.experiments.sweep_progress import SweepProgress

    _, uri, sweep_id, _ = cluster_sweep
    client = MlflowClient(uri)
    runs = S.children(client, client.get_run(sweep_id).info.experiment_id, sweep_id)
    cells = [S.Cell(p, s) for p in ("accel", "dr") for s in (0, 1)] + [S.Cell("dr", 7)]
    out = io.StringIO()
    bar = SweepProgress(cells, {c: 3 for c in cells}, out, tty=True)
    bar.update(runs, {S.Cell("dr", 7): "worker crashed"})
    bar.update(runs, {S.Cell("dr", 7): "worker crashed"})
    text = out.getvalue()
    first, second = text.split("\x1b[6F")  # cursor up over 5 run lines + the bar, then redrawn
    assert first.count("\x1b[2K") == 6 and second == first
    assert "0/3" in first and "failed: worker crashed" in first
    assert "4/5 runs finished, 12/15 updates (80%)" in first


def test_a_busy_store_skips_a_progress_poll_instead_of_ending_the_sweep(tmp_path):
    # A run can hold sqlite's write lock past the timeout (a run paused while writing); the driver's
    # poll must skip, not end the whole sweep. Locked for real here.
    import sqlite3

    from evo_ued.tracking.store import client_for

    uri = f"sqlite:///{tmp_path}/m.db"
    client = client_for(uri)
    exp = client.create_experiment("busy")
    parent = client.create_run(exp).info.run_id
    client.create_run(exp, tags={"mlflow.parentRunId": parent})
    assert len(S.poll_children(client, exp, parent)) == 1
    lock = sqlite3.connect(tmp_path / "m.db", timeout=0.1)
    lock.execute("BEGIN EXCLUSIVE")
    try:
        assert S.poll_children(client, exp, parent) is None
    finally:
        lock.rollback()
        lock.close()
    assert len(S.poll_children(client, exp, parent)) == 1


def test_overall_progress_has_an_eta_from_the_rate_since_the_first_poll(monkeypatch):
    import io
    from types import SimpleNamespace

    from evo_ued.experiments import sweep_progress as P

    cells = [S.Cell("dr", 0), S.Cell("dr", 1)]
    clock = iter([0.0, 0.0, 100.0])   # the constructor, then one poll each
    monkeypatch.setattr(P.time, "monotonic", lambda: next(clock))

    def runs(u0, u1):   # what the progress reads of an MLflow run: its tags, latest metrics and status
        return [SimpleNamespace(data=SimpleNamespace(tags={"preset": "dr", "seed": str(c.seed)},
                                                     metrics={"perf/updates": float(u)}),
                                info=SimpleNamespace(status="RUNNING")) for c, u in zip(cells, (u0, u1))]

    bar = P.SweepProgress(cells, {c: 100 for c in cells}, io.StringIO(), tty=False)
    assert bar.lines(runs(10, 10), {})[-1].endswith("ETA -")          # a resumed sweep's 20 updates: no rate yet
    # 40 more updates in 100 s: the 140 left take 350 s.
    assert bar.lines(runs(30, 30), {})[-1].endswith("60/200 updates (30%), 0:01:40, ETA 0:05:50")
