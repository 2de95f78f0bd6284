"""One writer per run: the run lock, a resume that takes its own run's checkpoint,
and a run that dies on a full disk is FAILED. The two-process case is in test_interruptions.py
(test_ctrl_c_stops_cleanly_and_marks_the_run_killed), beside the run it borrows."""

import errno
import json
import subprocess
import sys
import time

import numpy as np
import pytest

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.tracking import runlock
from evo_ued.tracking.store import process_identity

SMALL = ["--num-envs", "4", "--num-steps", "16", "--capacity", "8", "--grid-size", "7", "--max-steps", "20",
         "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0",
         "--episode-gifs", "off", "--no-progress"]


def _lock_file(folder, identity, heartbeat, host=None):
    folder.mkdir(parents=True, exist_ok=True)
    pid = int(identity.split(":")[2])
    (folder / runlock.LOCK_NAME).write_text(json.dumps({"run_id": "r", "process": identity, "pid": pid,
                                                        "host": host or identity.split(":")[0], "heartbeat": heartbeat}))


def test_a_run_lock_refuses_a_live_writer_and_takes_over_only_a_stale_one(tmp_path):
    folder = tmp_path / "run"
    _lock_file(folder, process_identity(1), time.time())           # pid 1 is alive on this host
    with pytest.raises(runlock.RunLockedError, match=r"^run r is being written by pid 1 .*on this host") as info:
        runlock.acquire(folder, "r")
    assert "\n" not in str(info.value)
    assert runlock.holder(folder).startswith("pid 1")

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    _lock_file(folder, process_identity(int(dead.stdout)), time.time())  # its process ended
    with runlock.acquire(folder, "r") as lock:                                # taken over
        assert json.loads(lock.path.read_text())["process"] == process_identity()
        with runlock.acquire(folder, "r"):                                   # the same process may re-enter
            pass
    assert not (folder / runlock.LOCK_NAME).exists()                         # released

    elsewhere = "other-host:boot:4242:99"
    _lock_file(folder, elsewhere, time.time() - 10)                           # another host, beating
    with pytest.raises(runlock.RunLockedError, match="pid 4242 on host other-host"):
        runlock.acquire(folder, "r")
    _lock_file(folder, elsewhere, time.time() - runlock.STALE_S - 1)          # its heartbeat stopped
    runlock.acquire(folder, "r").release()
    (folder / runlock.LOCK_NAME).write_text("{torn")                          # unreadable: no lock
    runlock.acquire(folder, "r").release()


def test_the_heartbeat_is_refreshed_while_the_lock_is_held(tmp_path, monkeypatch):
    monkeypatch.setattr(runlock, "HEARTBEAT_S", 0.05)
    lock = runlock.acquire(tmp_path, "r")
    try:
        first = json.loads(lock.path.read_text())["heartbeat"]
        deadline = time.time() + 5
        while json.loads(lock.path.read_text())["heartbeat"] == first and time.time() < deadline:
            time.sleep(0.02)
        assert json.loads(lock.path.read_text())["heartbeat"] > first
    finally:
        lock.release()


def test_a_resume_takes_its_own_runs_checkpoint_not_a_newer_one_of_another_run(tmp_path, monkeypatch, capsys):
    from evo_ued.tracking.locate import load_checkpoint

    monkeypatch.chdir(tmp_path)
    a, b = "a" * 32, "b" * 32
    folder = tmp_path / "runs" / "checkpoints" / a
    ckpt.save({"run_id": a, "n": np.arange(3)}, folder / "ckpt-2.pt")
    ckpt.save({"run_id": b, "n": np.arange(9)}, folder / "ckpt-9.pt")        # B's, copied in, newer
    path, state = load_checkpoint(a)
    assert path.name == "ckpt-2.pt" and state["run_id"] == a
    err = capsys.readouterr().err
    assert f"ckpt-9.pt: it is a checkpoint of run {b}, not of run {a}; using" in err
    (folder / "ckpt-2.pt").unlink()
    with pytest.raises(ckpt.CheckpointError, match=rf"no checkpoint of run {a} in .*: its 1 ckpt-\*\.pt belong to run {b}"):
        load_checkpoint(a)


def test_a_full_disk_while_checkpointing_marks_the_run_failed_and_releases_its_lock(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from evo_ued.cli import parse_run_args
    from evo_ued.experiments.run import run

    monkeypatch.chdir(tmp_path)
    uri = f"sqlite:///{tmp_path}/s.db"
    real_save, calls = ckpt.torch.save, []

    def save(obj, fh):          # an injected fault: the second checkpoint's write finds the disk full
        calls.append(1)
        if len(calls) == 2:
            fh.write(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, fh)

    monkeypatch.setattr(ckpt.torch, "save", save)
    cfg, _, _ = parse_run_args(["--preset", "dr", "--updates", "3", "--checkpoint-interval", "1",
                                "--tracking-uri", uri, *SMALL])
    with pytest.raises(RuntimeError, match=r"stopped: cannot write checkpoint .*ckpt-2\.pt: disk full; the previous "
                                           r"checkpoint is kept; the last good checkpoint is .*ckpt-1\.pt$"):
        run(cfg, progress=False)
    (folder,) = (tmp_path / "checkpoints").iterdir()
    run_info = MlflowClient(uri).get_run(folder.name)
    assert run_info.info.status == "FAILED" and "disk full" in run_info.data.tags["evo_ued.failure"]
    assert [p.name for p in ckpt.checkpoints(folder)] == ["ckpt-1.pt"]
    assert not (folder / runlock.LOCK_NAME).exists()


# Takes the lock of run 'r' in argv[1] and says so, then holds it until the file argv[2] exists.
HOLD = ("import os, sys, time\n"
        "from evo_ued.tracking import runlock\n"
        "try:\n"
        "    lock = runlock.acquire(sys.argv[1], 'r')\n"
        "except runlock.RunLockedError as exc:\n"
        "    print('refused', exc, flush=True)\n"
        "    sys.exit(3)\n"
        "print('won', flush=True)\n"
        "while not os.path.exists(sys.argv[2]):\n"
        "    time.sleep(0.05)\n"
        "lock.release()\n")


def test_of_writers_started_together_one_wins_and_a_killed_writer_is_taken_over(tmp_path):
    # Real processes, importing only the lock (no torch, no MLflow): the look-and-take is one step.
    go = tmp_path / "release"
    procs = [subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path), str(go)], stdout=subprocess.PIPE, text=True)
             for _ in range(3)]
    outs = [p.stdout.readline() for p in procs]     # each one's answer, the winner still holding
    go.touch()
    for p in procs:
        p.wait(timeout=60)
    assert sorted(o.split()[0] for o in outs) == ["refused", "refused", "won"], outs
    assert all("is being written by pid" in o for o in outs if o.startswith("refused"))
    assert not (tmp_path / runlock.LOCK_NAME).exists()             # the winner released it

    go.unlink()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path), str(go)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "won"
    with pytest.raises(runlock.RunLockedError, match=f"being written by pid {holder.pid} "):
        runlock.acquire(tmp_path, "r")
    holder.kill()                                                    # kill -9: no release
    holder.wait(timeout=30)
    assert (tmp_path / runlock.LOCK_NAME).exists()
    runlock.acquire(tmp_path, "r").release()                         # its process is gone: taken over
