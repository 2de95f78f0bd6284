"""evo_ued.tracking against a real temporary MLflow SQLite store."""

import json
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from evo_ued.tracking.params import flatten_params
from evo_ued.tracking.tags import standard_tags
from evo_ued.tracking.tracker import Tracker, TrackingError
from evo_ued.tracking.uris import DEFAULT_TRACKING_URI, default_artifact_location, resolve_tracking_uri

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """One migrated SQLite store for the module (creating one takes seconds); tests use own experiments."""
    root = tmp_path_factory.mktemp("mlflow")
    uri = f"sqlite:///{root}/mlflow.db"
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    client.search_experiments()  # runs the migrations once
    return uri, client, root


# -- URI resolution (no mlflow needed) ---------------------------------------------------------


def test_resolve_order_flag_env_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    assert resolve_tracking_uri(None) == DEFAULT_TRACKING_URI == "sqlite:///runs/mlflow.db"
    assert not (tmp_path / "runs").exists()  # resolving makes nothing: the first write does
    assert resolve_tracking_uri(None, create=True) == DEFAULT_TRACKING_URI and (tmp_path / "runs").is_dir()

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/env/m.db")
    assert resolve_tracking_uri(None, create=True) == f"sqlite:///{tmp_path}/env/m.db"
    assert (tmp_path / "env").is_dir()

    flag = f"sqlite:///{tmp_path}/flag/deeper/m.db"
    assert resolve_tracking_uri(flag, create=True) == flag
    assert (tmp_path / "flag" / "deeper").is_dir()
    # http stores are passed through untouched
    assert resolve_tracking_uri("http://127.0.0.1:5000", create=True) == "http://127.0.0.1:5000"


def test_resolve_rejects_uncreatable_sqlite_dir_and_file_store(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_ALLOW_FILE_STORE", raising=False)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    with pytest.raises(ValueError, match="cannot create its folder") as e:
        resolve_tracking_uri(f"sqlite:///{blocker}/sub/mlflow.db", create=True)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="file store"):
        resolve_tracking_uri(f"file://{tmp_path}/mlruns")
    with pytest.raises(ValueError, match="file store"):
        resolve_tracking_uri("./mlruns")


def test_default_artifact_location_sits_beside_the_db(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    loc = default_artifact_location(DEFAULT_TRACKING_URI, "maze13/accel")
    assert loc == (tmp_path / "runs" / "artifacts" / "maze13_accel").as_uri()
    assert default_artifact_location("http://127.0.0.1:5000", "x") is None


def test_flatten_params_nested_and_stringified():
    flat = flatten_params(
        {"ppo": {"lr": 3e-4, "clip": {"eps": 0.2}}, "operators": ["add", "remove"], "seed": 1, "x": None}
    )
    assert flat == {"ppo.lr": "0.0003", "ppo.clip.eps": "0.2", "operators": "add,remove", "seed": "1", "x": "None"}
    with pytest.raises(ValueError, match="params must be a dict"):
        flatten_params([1, 2])


def test_import_disables_telemetry_unless_user_chose():
    code = "import os, evo_ued.tracking; print(os.environ['MLFLOW_DISABLE_TELEMETRY'])"
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_DISABLE_TELEMETRY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "true"
    env["MLFLOW_DISABLE_TELEMETRY"] = "false"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "false"


def test_standard_tags_git_commit_is_the_package_source(tmp_path, monkeypatch):
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    # The working directory is another repository: its commit must not be recorded.
    monkeypatch.chdir(tmp_path)
    subprocess.run(git + ["init", "-q"], check=True)
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "x"], check=True)
    tags = standard_tags("accel", ["add", "remove"], "pvl", "empty")
    assert tags["operators"] == "add,remove" and tags["algorithm"] == "accel"
    assert tags["evo_ued.version"] == __import__("evo_ued").__version__
    assert tags["torch.version"].startswith("2.")
    pkg = Path(__import__("evo_ued").__file__).parent
    head = subprocess.run(["git", "-C", str(pkg), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # an editable install from a checkout (this project's CI)
        assert tags["git.commit"] == head.stdout.strip() and tags["git.dirty"] in ("true", "false")
    else:
        assert tags["git.commit"] == "unknown"

    from evo_ued.tracking.provenance import source_revision

    # A package folder inside a repository that does not track it (a venv in a project): unknown.
    (tmp_path / "site" / "evo_ued").mkdir(parents=True)
    (tmp_path / "site" / "evo_ued" / "__init__.py").write_text("")
    assert source_revision(tmp_path / "site" / "evo_ued").commit == "unknown"
    # A tracked package folder: its commit, and dirty once a tracked file changes.
    subprocess.run(git + ["add", "site"], check=True)
    subprocess.run(git + ["commit", "-q", "-m", "pkg"], check=True)
    rev = source_revision(tmp_path / "site" / "evo_ued")
    own = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    assert (rev.commit, rev.dirty) == (own, "false")
    (tmp_path / "site" / "evo_ued" / "__init__.py").write_text("x = 1\n")
    assert source_revision(tmp_path / "site" / "evo_ued").dirty == "true"


# -- runs against the store ----------------------------------------------------------------------


def test_params_flattened_in_batches_and_truncated(store):
    uri, client, _ = store
    params = {"group": {f"p{i:03d}": i for i in range(250)}, "ppo": {"lr": 1e-4}, "long": "x" * 7000}
    with pytest.warns(UserWarning, match="truncated"):
        tr = Tracker.start(uri, "params", run_name="p", params=params, tags={"fitness": "pvl"})
    tr.finish()
    run = client.get_run(tr.run_id)
    assert len(run.data.params) == 252
    assert run.data.params["group.p007"] == "7"
    assert run.data.params["ppo.lr"] == "0.0001"
    assert run.data.params["long"] == "x" * 6000
    assert run.data.tags["fitness"] == "pvl"
    assert run.info.run_name == "p"
    assert run.info.status == "FINISHED"
    exp = client.get_experiment(tr.experiment_id)
    assert exp.name == "params"
    assert exp.artifact_location == default_artifact_location(uri, "params")
    assert run.info.artifact_uri.startswith(exp.artifact_location + "/")


def test_metrics_buffered_then_at_the_right_steps(store):
    uri, client, _ = store
    tr = Tracker.start(uri, "metrics", params={"a": 1}, flush_interval=60.0)
    for step in range(1200):  # 2400 values: more than one log_batch's 1000
        tr.log_metrics({"fitness/max": step * 0.5, "loss": 1.0 / (step + 1)}, step=step)
    tr.log_metrics({"fitness/max": 7}, step=5000)
    tr.flush()
    hist = sorted(client.get_metric_history(tr.run_id, "fitness/max"), key=lambda m: m.step)
    assert [m.step for m in hist] == list(range(1200)) + [5000]
    assert [m.value for m in hist[:3]] == [0.0, 0.5, 1.0] and hist[-1].value == 7.0
    loss = {m.step: m.value for m in client.get_metric_history(tr.run_id, "loss")}
    assert loss[3] == pytest.approx(0.25)

    # With a 60 s interval and < 1000 pending, nothing is written before flush: off the hot path.
    tr.log_metrics({"late": 1.0}, step=0)
    assert client.get_metric_history(tr.run_id, "late") == []
    tr.finish()
    assert [m.value for m in client.get_metric_history(tr.run_id, "late")] == [1.0]
    with pytest.raises(ValueError, match="must be a number"):
        Tracker.start(uri, "metrics").log_metrics({"x": "abc"}, step=0)


def test_background_interval_flush_without_explicit_flush(store):
    uri, client, _ = store
    tr = Tracker.start(uri, "interval", flush_interval=0.1)
    tr.log_metrics({"m": 2.0}, step=4)
    for _ in range(100):
        if client.get_metric_history(tr.run_id, "m"):
            break
        threading.Event().wait(0.05)
    assert [(m.step, m.value) for m in client.get_metric_history(tr.run_id, "m")] == [(4, 2.0)]
    tr.finish()


def test_image_series_stored_as_stepped_artifacts(store, tmp_path):
    uri, client, _ = store
    from PIL import Image

    tr = Tracker.start(uri, "images")
    imgs = {0: np.zeros((12, 10, 3), np.uint8), 5: np.full((12, 10, 3), 200, np.uint8)}
    imgs[5][3, 4] = (255, 0, 17)
    for step, img in imgs.items():
        tr.log_image(img, key="levels/best", step=step)
    with pytest.raises(ValueError, match="image must be"):
        tr.log_image(np.zeros((4, 4, 5), np.uint8), key="x", step=0)
    with pytest.raises(ValueError, match="invalid image key"):
        tr.log_image(imgs[0], key="bad#key", step=0)
    tr.finish()

    names = [Path(a.path).name for a in client.list_artifacts(tr.run_id, "images")]
    pat = re.compile(r"^levels~best\+step\+(\d+)\+timestamp\+\d+\+[0-9a-f-]{36}(\+compressed\.webp|\.png)$")
    parsed = [pat.match(n) for n in names]
    assert all(parsed) and len(names) == 4, names
    assert sorted((int(m.group(1)), m.group(2)) for m in parsed) == [
        (0, "+compressed.webp"), (0, ".png"), (5, "+compressed.webp"), (5, ".png")
    ]
    png5 = next(n for n, m in zip(names, parsed) if m.group(1) == "5" and m.group(2) == ".png")
    local = client.download_artifacts(tr.run_id, f"images/{png5}", str(tmp_path))
    np.testing.assert_array_equal(np.asarray(Image.open(local).convert("RGB")), imgs[5])
    assert client.get_run(tr.run_id).data.tags["mlflow.loggedImages"] == "True"


def test_text_dict_and_file_artifacts(store, tmp_path):
    uri, client, _ = store
    tr = Tracker.start(uri, "artifacts")
    tr.log_text("#####\n#A G#\n#####\n", "levels/best.txt")
    tr.log_dict({"gen": 3, "fitness": [1.5, 2.0]}, "hof.json")
    ckpt = tmp_path / "gen_0003.bin"
    ckpt.write_bytes(b"\x00\x01state")
    tr.log_artifact(ckpt, "checkpoints")
    with pytest.raises(ValueError, match="does not exist"):
        tr.log_artifact(tmp_path / "missing.bin")
    tr.finish("FAILED")

    out = tmp_path / "dl"
    out.mkdir()
    root = Path(client.download_artifacts(tr.run_id, "", str(out)))
    assert (root / "levels" / "best.txt").read_text() == "#####\n#A G#\n#####\n"
    assert json.loads((root / "hof.json").read_text()) == {"gen": 3, "fitness": [1.5, 2.0]}
    assert (root / "checkpoints" / "gen_0003.bin").read_bytes() == b"\x00\x01state"
    assert client.get_run(tr.run_id).info.status == "FAILED"


def test_finish_status_and_context_manager(store):
    uri, client, _ = store
    tr = Tracker.start(uri, "status")
    with pytest.raises(ValueError, match="allowed: FINISHED, KILLED, FAILED"):
        tr.finish("DONE")
    tr.finish("KILLED")
    assert client.get_run(tr.run_id).info.status == "KILLED"
    with pytest.raises(TrackingError, match="finished"):
        tr.log_metrics({"x": 1.0}, step=0)

    with pytest.raises(RuntimeError, match="boom"):
        with Tracker.start(uri, "status") as tr2:
            raise RuntimeError("boom")
    assert client.get_run(tr2.run_id).info.status == "FAILED"


def test_resume_continues_the_same_run(store):
    uri, client, _ = store
    params = {"ppo": {"lr": 3e-4}, "seed": 0}
    tr = Tracker.start(uri, "resume", run_name="r", params=params)
    for s in range(3):
        tr.log_metrics({"ret": float(s)}, step=s)
    tr.finish("KILLED")

    again = Tracker.start(uri, "resume", params={**params, "extra": 1}, resume_run_id=tr.run_id)
    assert again.run_id == tr.run_id
    assert client.get_run(tr.run_id).info.status == "RUNNING"
    for s in range(3, 5):
        again.log_metrics({"ret": float(s)}, step=s)
    again.finish()
    run = client.get_run(tr.run_id)
    assert run.info.status == "FINISHED"
    assert run.data.params["extra"] == "1" and run.data.params["ppo.lr"] == "0.0003"
    hist = sorted(client.get_metric_history(tr.run_id, "ret"), key=lambda m: m.step)
    assert [(m.step, m.value) for m in hist] == [(s, float(s)) for s in range(5)]
    assert len(client.search_runs([tr.experiment_id])) == 1

    with pytest.raises(ValueError, match=r"changed params.*ppo\.lr"):
        Tracker.start(uri, "resume", params={"ppo": {"lr": 1e-3}}, resume_run_id=tr.run_id)
    with pytest.raises(ValueError, match="no such run"):
        Tracker.start(uri, "resume", resume_run_id="0" * 32)
    with pytest.raises(ValueError, match="belongs to experiment"):
        Tracker.start(uri, "other-experiment", resume_run_id=tr.run_id)


def test_background_write_error_surfaces(store):
    uri, client, _ = store
    tr = Tracker.start(uri, "errors", flush_interval=60.0)
    client.delete_run(tr.run_id)  # a deleted run refuses writes: a real store-side failure
    tr.log_metrics({"x": 1.0}, step=0)  # queued: the hot path does not touch the store
    with pytest.raises(TrackingError, match="background metric write .* failed"):
        tr.flush()
    with pytest.raises(TrackingError):  # sticky: the writer is broken
        tr.log_metrics({"x": 2.0}, step=1)

    tr2 = Tracker.start(uri, "errors", flush_interval=60.0)
    client.delete_run(tr2.run_id)
    tr2.log_metrics({"x": 1.0}, step=0)
    with pytest.raises(TrackingError):  # never seen before finish: finish raises it
        tr2.finish()


def test_two_threads_write_concurrently(store):
    uri, client, _ = store
    trackers = [Tracker.start(uri, "threads", run_name=f"t{i}") for i in range(2)]
    errors = []

    def work(tr):
        try:
            for s in range(300):
                tr.log_metrics({"v": float(s)}, step=s)
                if s % 50 == 0:
                    tr.set_tags({"last": s})
            tr.finish()
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=work, args=(tr,)) for tr in trackers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    for tr in trackers:
        assert len(client.get_metric_history(tr.run_id, "v")) == 300
        assert client.get_run(tr.run_id).data.tags["last"] == "250"


CHILD = r"""
import sys, time
from pathlib import Path
from evo_ued.tracking.tracker import Tracker
uri, go, name = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
from mlflow.tracking import MlflowClient
MlflowClient(tracking_uri=uri).search_experiments()  # pay import + store setup first: writers overlap
(go.parent / f"ready-{name}").touch()
while not go.exists():
    time.sleep(0.01)
tr = Tracker.start(uri, "two-processes", run_name=name, params={"who": name, "cfg": {"n": 200}},
                   flush_interval=0.01)
for s in range(200):
    tr.log_metrics({"a": s, "b": -s}, step=s)
    if s % 20 == 0:
        tr.set_tags({"at": s})
        tr.flush()
tr.finish()
print(tr.run_id)
"""


def test_two_processes_write_one_store(store, tmp_path):
    uri, client, _ = store
    go = tmp_path / "go"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, uri, str(go), f"p{i}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        )
        for i in range(2)
    ]
    ready = [tmp_path / f"ready-p{i}" for i in range(2)]
    for _ in range(1200):  # both children set up, then release them together
        if all(r.exists() for r in ready) or any(p.poll() is not None for p in procs):
            break
        threading.Event().wait(0.05)
    go.touch()
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-2000:]
    run_ids = [out.strip().splitlines()[-1] for out, _ in outs]
    assert len(set(run_ids)) == 2
    exps = [e for e in client.search_experiments() if e.name == "two-processes"]
    assert len(exps) == 1  # both raced to create it; one experiment results
    for rid, name in zip(run_ids, ["p0", "p1"]):
        run = client.get_run(rid)
        assert run.info.status == "FINISHED" and run.data.params["who"] == name
        assert run.info.experiment_id == exps[0].experiment_id
        hist = sorted(client.get_metric_history(rid, "b"), key=lambda m: m.step)
        assert [(m.step, m.value) for m in hist] == [(s, -float(s)) for s in range(200)]
