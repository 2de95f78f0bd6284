"""`evo-ued sweep` with a real Ray (a head started by the tests, and the default private local Ray),
real MLflow stores and real training runs."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import TINY_RUN, cli_env, evo_cli, free_port, stop_group
from evo_ued import sweep as S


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
