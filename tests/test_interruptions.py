"""Reliability: kill and resume, clean Ctrl-C, safe and atomic checkpoints, bad text never crashes the
parser, non-finite values stop the run keeping the last good checkpoint."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from evo_ued import Level, LevelError
from evo_ued.algorithms import checkpoint as ckpt

SMALL = ["--num-envs", "4", "--num-steps", "48", "--capacity", "8", "--grid-size", "7", "--max-steps", "20",
         "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0", "--checkpoint-interval", "1", "--seed", "2"]


def evo_cmd(*args):
    return [sys.executable, "-m", "evo_ued.cli", *args]


def _env():
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def _wait_for(pattern_dir: Path, name: str, proc: subprocess.Popen, timeout: float = 240) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pattern_dir.exists() and any(pattern_dir.glob(f"*/{name}")):
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.stderr.read()[-2000:]}")
        time.sleep(0.2)
    raise AssertionError(f"no {name} after {timeout} s")


def _final_state(folder: Path) -> dict:
    (run_dir,) = list((folder / "checkpoints").iterdir())
    return ckpt.load(ckpt.latest(run_dir))


def _assert_same_training_state(a: dict, b: dict) -> None:
    la, lb = a["loop"], b["loop"]
    assert la["counters"]["updates"] == lb["counters"]["updates"]
    for k in la["student"]:
        assert torch.equal(la["student"][k], lb["student"][k]), k
    pa, pb = la["population"], lb["population"]
    assert pa["levels"] == pb["levels"]
    assert np.array_equal(pa["scores"], pb["scores"]) and np.array_equal(pa["staleness"], pb["staleness"])


def test_sigkill_then_resume_equals_uninterrupted_run(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    # The uninterrupted run trains beside the killed one (one thread each): the suite waits for one, not two.
    full = subprocess.Popen(evo_cmd("run", "--updates", "4", "--tracking-uri", f"sqlite:///{a}/s.db", *SMALL),
                            cwd=a, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc = subprocess.Popen(evo_cmd("run", "--updates", "4", "--tracking-uri", f"sqlite:///{b}/s.db", *SMALL),
                            cwd=b, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(b / "checkpoints", "ckpt-1.pt", proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    (run_dir,) = list((b / "checkpoints").iterdir())
    run_id = run_dir.name
    assert ckpt.latest(run_dir) is not None
    resumed = subprocess.run(evo_cmd("run", "--resume", run_id, "--tracking-uri", f"sqlite:///{b}/s.db"),
                             cwd=b, env=_env(), capture_output=True, text=True, timeout=400)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"run {run_id}: finished at 4 updates" in resumed.stdout
    _, err = full.communicate(timeout=400)
    assert full.returncode == 0, err[-2000:]
    _assert_same_training_state(_final_state(a), _final_state(b))

    from mlflow.tracking import MlflowClient

    client = MlflowClient(f"sqlite:///{b}/s.db")
    assert client.get_run(run_id).info.status == "FINISHED"
    steps = {m.step for m in client.get_metric_history(run_id, "student/policy_loss")}
    assert steps == {1, 2, 3, 4}  # the same MLflow run continued

    # A changed config on resume names the keys; the budget may change.
    from evo_ued.cli import parse_run_args
    from evo_ued.experiments.run import run

    os.chdir(b)
    cfg, resume, _ = parse_run_args(["--resume", run_id, "--seed", "7", "--ppo.lr", "0.01",
                                     "--tracking-uri", f"sqlite:///{b}/s.db"])
    with pytest.raises(ckpt.CheckpointError, match=r"config differs from the checkpoint's in ppo\.lr, seed"):
        run(cfg, resume=resume, progress=False)
    cfg, _, _ = parse_run_args(["--resume", run_id, "--updates", "5", "--tracking-uri", f"sqlite:///{b}/s.db"])
    assert cfg.updates == 5 and cfg.seed == 2


def test_ctrl_c_stops_cleanly_and_marks_the_run_killed(tmp_path, monkeypatch, capsys):
    uri = f"sqlite:///{tmp_path}/s.db"
    proc = subprocess.Popen(evo_cmd("run", "--updates", "200", "--tracking-uri", uri, *SMALL), cwd=tmp_path,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(tmp_path / "checkpoints", "ckpt-1.pt", proc)
    # One writer per run: a resume of the run while it trains (this test's own process, a second real
    # process) is refused in one line naming the writer, and writes nothing.
    (run_dir,) = list((tmp_path / "checkpoints").iterdir())
    monkeypatch.chdir(tmp_path)
    from conftest import cli_error

    code, lines, err = cli_error(["run", "--resume", run_dir.name, "--tracking-uri", uri, "--no-progress"], capsys)
    assert proc.poll() is None, "the run ended before the second writer tried"
    assert code == 2 and len(lines) == 1, err
    assert f"run {run_dir.name} is being written by pid {proc.pid} " in lines[0] and "on this host" in lines[0]
    assert (run_dir / "run.lock").is_file()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "resume with: evo-ued run --resume" in err
    assert not (run_dir / "run.lock").exists()  # released on the way out
    from mlflow.tracking import MlflowClient

    run = MlflowClient(uri).get_run(run_dir.name)
    assert run.info.status == "KILLED"
    # MLflow draws KILLED as a failure: the tag and the run's note say it stopped on request.
    assert run.data.tags["evo_ued.stopped"] == "resumable"
    assert run.data.tags["mlflow.note.content"].startswith("Stopped at update ")
    assert f"evo-ued run --resume {run_dir.name}" in run.data.tags["mlflow.note.content"]
    state = ckpt.load(ckpt.latest(run_dir))
    assert 1 <= state["loop"]["counters"]["updates"] < 200


def test_checkpoint_from_elsewhere_cannot_execute_code(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    bad = tmp_path / "evil.pt"
    torch.save({"format": ckpt.FORMAT_VERSION, "x": Evil()}, bad)
    with pytest.raises(ckpt.CheckpointError, match="not a readable evo-ued checkpoint"):
        ckpt.load(bad)
    assert not marker.exists()


def test_torn_or_foreign_files_are_clear_errors(tmp_path):
    torn = tmp_path / "torn.pt"
    good = ckpt.save({"a": np.arange(5)}, tmp_path / "good.pt")
    torn.write_bytes(good.read_bytes()[:100])
    with pytest.raises(ckpt.CheckpointError):
        ckpt.load(torn)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ckpt.CheckpointError, match="not an evo-ued checkpoint"):
        ckpt.load(other)
    with pytest.raises(ckpt.CheckpointError, match="does not exist"):
        ckpt.load(tmp_path / "missing.pt")
    assert np.array_equal(ckpt.load(good)["a"], np.arange(5))


def test_a_bit_flipped_checkpoint_is_refused_and_the_previous_good_one_used(tmp_path, capsys):
    from evo_ued.student import Student

    folder = tmp_path / "run"
    payload = {"loop": {"student": Student().state_dict(), "scores": np.linspace(0, 1, 4000)}}
    ckpt.save(payload, folder / "ckpt-1.pt")
    newest = ckpt.save(payload, folder / "ckpt-2.pt")
    raw = bytearray(newest.read_bytes())
    for frac in (0.35, 0.6, 0.85):           # bits flipped in stored weights: the file still unpickles
        raw[int(len(raw) * frac)] ^= 0x04
    newest.write_bytes(raw)
    with pytest.raises(ckpt.CheckpointError, match="ckpt-2.pt is corrupted: its contents do not match the checksum"):
        ckpt.load(newest)
    path, state = ckpt.load_newest(folder)
    assert path.name == "ckpt-1.pt" and np.array_equal(state["loop"]["scores"], payload["loop"]["scores"])
    assert "warning: skipping" in capsys.readouterr().err
    # A checkpoint written before checksums existed (none stored) still loads.
    legacy = tmp_path / "legacy.pt"
    torch.save({"format": ckpt.FORMAT_VERSION, **ckpt.pack({"a": np.arange(3)})}, legacy)
    assert np.array_equal(ckpt.load(legacy)["a"], np.arange(3))


def test_full_disk_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "ckpt-1.pt"
    ckpt.save({"n": 1}, path)
    # A real ENOSPC: this process's temp file name points at /dev/full, which refuses every write
    # (torch reports it as a RuntimeError from its C++ writer, not an OSError).
    tmp = tmp_path / f".ckpt-1.pt{ckpt.TMP_MARK}{os.getpid()}"
    tmp.symlink_to("/dev/full")
    with pytest.raises(ckpt.CheckpointError) as info:
        ckpt.save({"n": 2, "big": np.zeros(1 << 16)}, path)
    msg = str(info.value)
    assert msg == f"cannot write checkpoint {path}: disk full; the previous checkpoint is kept"
    assert "enforce fail" not in msg and "\n" not in msg
    assert ckpt.load(path)["n"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt-1.pt"]  # no temp file left


def test_nan_fitness_stops_run_and_keeps_last_checkpoint(tmp_path, monkeypatch):
    plugin = tmp_path / "nanfit.py"
    plugin.write_text(
        "import numpy as np\n"
        "from evo_ued.fitness import pvl\n"
        "calls = 0\n"
        "def pvl_then_nan(rollout, ctx):\n"
        "    global calls\n"
        "    calls += 1\n"
        "    s = pvl(rollout, ctx)\n"
        "    return s if calls < 7 else s * np.nan\n")  # call 1 is the dry run before training
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    from evo_ued.cli import parse_run_args
    from evo_ued.experiments.run import run

    cfg, _, _ = parse_run_args(["--preset", "dr", "--updates", "50", "--fitness", "nanfit:pvl_then_nan",
                                "--tracking-uri", f"sqlite:///{tmp_path}/s.db", *SMALL])
    with pytest.raises(RuntimeError, match=r"returned NaN or \+inf .* the last good checkpoint is .*ckpt-5\.pt"):
        run(cfg, progress=False)
    (run_dir,) = list((tmp_path / "checkpoints").iterdir())
    assert ckpt.load(ckpt.latest(run_dir))["loop"]["counters"]["updates"] == 5
    from mlflow.tracking import MlflowClient

    assert MlflowClient(f"sqlite:///{tmp_path}/s.db").get_run(run_dir.name).info.status == "FAILED"


MAP_CHARS = "#.AGL><v^\n: xg"
VALID = "name: t\nagent_dir: north\n######\n#A.L.#\n#.##G#\n######\n"


@settings(max_examples=300, deadline=None)
@given(st.one_of(
    st.text(alphabet=MAP_CHARS, max_size=80),
    st.text(max_size=60),
    st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.sampled_from(list(MAP_CHARS))), max_size=6).map(
        lambda edits: _mutate(VALID, edits)),
))
def test_parser_gives_a_level_or_a_one_line_error(text):
    try:
        lv = Level.from_text(text)
    except LevelError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    lv.validate()
    assert Level.from_text(lv.to_text()) == lv


def _mutate(text: str, edits) -> str:
    chars = list(text)
    for i, c in edits:
        chars[i] = c
    return "".join(chars)


def test_the_resume_hint_names_a_command_that_runs(monkeypatch, tmp_path):
    from evo_ued.experiments import recorder as R

    venv = tmp_path / "my venv" / "bin" / "evo-ued"
    monkeypatch.setattr(R.sys, "argv", [str(venv), "run"])
    monkeypatch.setattr("shutil.which", lambda name: None)          # the venv is not activated
    assert R.resume_hint("abc", "sqlite:///s.db") == f"'{venv}' run --resume abc --tracking-uri 'sqlite:///s.db'"
    monkeypatch.setattr("shutil.which", lambda name: str(venv))     # activated: the plain name works
    assert R.command_name() == "evo-ued"
    monkeypatch.setattr(R.sys, "argv", ["notebook.py"])            # the API: the installed command
    assert R.command_name() == "evo-ued"
