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


def test_a_grid_is_the_product_of_its_settings_each_cell_a_variant(tmp_path):
    from evo_ued.config import variant
    from evo_ued.experiments.sweep.grid import check_grid, load_grid_file, parse_grid_flags
    from evo_ued.experiments.sweep.spec import cell_args, run_ident

    (tmp_path / "grid.toml").write_text('[grid]\ntrain_on_new = [true, false]\n[grid.ppo]\nlr = [1e-4, 3e-4]\n')
    axes = check_grid(load_grid_file(str(tmp_path / "grid.toml")) + parse_grid_flags(["operators=add,remove"]),
                      ["accel"], ["--num-envs", "4"])
    assert axes == [["train_on_new", ["true", "false"]], ["ppo.lr", ["0.0001", "0.0003"]], ["operators", ["add", "remove"]]]
    spec = S.SweepSpec(["accel"], [0, 1], ["--eval-interval", "0"], grid=axes,
                       checkpoint_root=str(tmp_path))
    cells = spec.cells()
    assert len(cells) == 2 * 2 * 2 * 2 and len(set(cells)) == len(cells)
    cell = S.Cell("accel", 1, (("train_on_new", "false"), ("ppo.lr", "0.0003"), ("operators", "add")))
    assert cell in cells and cell.label == "accel+train_on_new=false+ppo.lr=0.0003+operators=add"
    assert cell_args(spec, cell) == ["--preset", "accel", "--seed", "1", "--eval-interval", "0", "--no-train-on-new", "--ppo.lr=0.0003", "--operators=add"]
    assert re.fullmatch(r"accel-[0-9a-f]{12}-s1", cell.key) and S.Cell("dr", 3).key == "dr-s3"  # lock file names
    configs = S.cell_configs(spec, f"sqlite:///{tmp_path}/s.db", "x")
    cfg = configs[cell]
    assert (cfg.train_on_new, cfg.ppo.lr, cfg.operators, cfg.editor, cfg.seed) == (False, 3e-4, "add", "random_ops", 1)
    assert variant(cfg) == "accel+editor=random_ops+operators=add+ppo.lr=0.0003"
    assert len({(c.preset, variant(configs[c])) for c in cells}) == len(cells) // 2  # one variant per setting
    # A child run's tags name its cell; runs of a sweep without a grid (no sweep.cell tag) match plain cells.
    assert run_ident({"preset": "accel", "seed": "1", "sweep.cell": cell.setting}) == cell.ident()
    assert run_ident({"preset": "dr", "seed": "3"}) == S.Cell("dr", 3).ident()


def test_report_names_cells_by_their_grid_settings_unless_two_variants_share_them():
    from evo_ued.experiments import report as R

    def rec(i, variant, cell=None):
        tags = {"variant": variant, **({"sweep.cell": cell} if cell else {})}
        return R.RunRecord(f"run{i:02d}abcdef", "ACCEL", "accel", 0, "FINISHED", 3, generator="empty",
                           algorithm="ACCEL", variant=variant, budget=3, tags=tags)

    recs = [rec(0, "accel+grid_size=7~1a2b3c4d", "replay_prob=0.8"), rec(1, "accel+grid_size=7~5e6f7a8b", "replay_prob=0.9"),
            rec(2, "accel")]
    R.label_methods(recs)
    assert [r.method for r in recs] == ["ACCEL [accel+replay_prob=0.8]", "ACCEL [accel+replay_prob=0.9]", "ACCEL [accel]"]
    # Two sweeps' cells of one setting that are different runs: their variants name them apart.
    recs = [rec(0, "accel+grid_size=7~1a2b3c4d", "replay_prob=0.8"), rec(1, "accel+grid_size=9~9f8e7d6c", "replay_prob=0.8")]
    R.label_methods(recs)
    assert [r.method for r in recs] == ["ACCEL [accel+grid_size=7~1a2b3c4d]", "ACCEL [accel+grid_size=9~9f8e7d6c]"]


def test_bad_grids_are_one_line_before_any_work(capsys, tmp_path):
    fresh = f"sqlite:///{tmp_path}/never.db"
    base = ["--presets", "accel", "--seeds", "0", "--tracking-uri", fresh]
    (tmp_path / "two.toml").write_text('[grid]\nreplay_prob = [0.8]\n[other]\nx = 1\n')
    (tmp_path / "scalar.toml").write_text('[grid]\nreplay_prob = 0.8\n')
    for grid, said in [(["--grid", "nope=1,2"], "--grid nope: unknown field 'nope'; allowed: num_envs, num_steps"),
                       (["--grid", "updates=1,2"], "--grid updates: updates does not make another variant"),
                       (["--grid", "preset=dr"], "--grid preset: use --presets"),
                       (["--grid", "replay_prob=0.8,x"], "--grid replay_prob=x: argument --replay-prob: invalid float "
                                                        "value: 'x'"),
                       (["--grid", "replay_prob=0.8,0.80"], "cells accel+replay_prob=0.8 and accel+replay_prob=0.80 "
                                                           "are the same run (accel)"),
                       (["--grid", "replay_prob=0.5,1.5"], "--grid replay_prob=1.5: 'replay_prob' must be in [0, 1]"),
                       (["--grid", "editor=zzz"], "cell accel+editor=zzz: unknown editor 'zzz'; allowed:"),
                       (["--grid", "edit_levels=yes"], "--grid edit_levels=yes: edit_levels is a switch, give true or false"),
                       (["--grid", "replay_prob=0.9", "--replay-prob", "0.5"], "--grid replay_prob and the run flag "
                                                                              "--replay-prob both set replay_prob"),
                       (["--grid", "fitness=pvl", "--grid", "fitness=l1"], "--grid fitness is given twice"),
                       (["--grid-file", str(tmp_path / "two.toml")], "a grid file holds one [grid] table"),
                       (["--grid-file", str(tmp_path / "scalar.toml")], "grid key 'replay_prob' must be a list of values"),
                       (["--grid", "num_edits=" + ",".join(map(str, range(10_001)))], "= 10,001 runs; a sweep runs at "
                                                                                       "most 10,000")]:
        assert said in _one_line_error(capsys, [*base, *grid]), grid
    assert not (tmp_path / "never.db").exists()


def test_resume_writes_only_under_a_folder_its_command_line_names(cluster_sweep, capsys, tmp_path, monkeypatch):
    """A stored spec's checkpoint root is store data: a resume writes there only if it is the store's
    default root, the --checkpoint-root given, or accepted with --accept-stored-root. The spec is an
    older version's (no grid key): it still resumes."""
    import json

    from evo_ued.tracking.store import client_for

    monkeypatch.chdir(tmp_path)
    store, uri, _, _ = cluster_sweep  # a store that exists (a new one takes seconds to create)
    client = client_for(uri)
    elsewhere = tmp_path / "not-mine"
    exp, sid = S.create_parent(client, uri, "crafted-root", S.SweepSpec(["dr"], [0], checkpoint_root=str(elsewhere)), "x")
    old = json.loads(client.get_run(sid).data.tags[S.SPEC_TAG])
    del old["grid"]
    client.set_tag(sid, S.SPEC_TAG, json.dumps(old))
    child = client.create_run(exp, tags={"mlflow.parentRunId": sid, "preset": "dr", "seed": "0"}).info.run_id
    client.set_terminated(child, "FINISHED")  # every cell finished: a resume that is let through trains nothing

    err = _one_line_error(capsys, ["--resume", sid, "--tracking-uri", uri])
    assert f"stored checkpoint root {elsewhere} is not inside a folder this command names ({store / 'checkpoints'}" in err
    assert "give --checkpoint-root DIR" in err and "--accept-stored-root" in err
    for resume in (["--checkpoint-root", "mine"], ["--accept-stored-root"]):
        assert S.main(["--resume", sid, "--tracking-uri", uri, *resume]) == 0
        assert "nothing to train" in capsys.readouterr().err
    assert S.load_sweep(client, sid)[1].checkpoint_root == str(tmp_path / "mine")  # what the command line named
    assert not elsewhere.exists()
    # The default beside the store, however the stored path spells it, needs no flag.
    client.set_tag(sid, S.SPEC_TAG, json.dumps({**old, "checkpoint_root": str(store / "x" / ".." / "checkpoints")}))
    assert S.main(["--resume", sid, "--tracking-uri", uri]) == 0
    capsys.readouterr()


def test_owned_and_abbreviated_flags_are_refused(capsys, tmp_path):
    fresh = f"sqlite:///{tmp_path}/never.db"
    base = ["--presets", "dr", "--seeds", "0", "--tracking-uri", fresh]
    assert "--checkpoint-dir is set by the sweep (give `evo-ued sweep` --checkpoint-root)" in \
        _one_line_error(capsys, [*base, "--checkpoint-dir", str(tmp_path)])
    assert "--run-name is set by the sweep" in _one_line_error(capsys, [*base, "--run-name", "x"])
    # An abbreviation of --preset passed through to the runs is an error, not the runs' --preset.
    assert "unrecognized arguments: --pre accel" in _one_line_error(capsys, [*base, "--pre", "accel"])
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


def _listeners(pids: set[int]) -> set[tuple[str, str, int]]:
    """(process name, address, port) of every TCP socket in LISTEN state that one of ``pids`` holds,
    read from /proc (psutil is not a dependency of this project)."""
    import ipaddress

    def address(hexed: str) -> tuple[str, int]:
        ip, port = hexed.split(":")
        raw = bytes.fromhex(ip)
        raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # each 32-bit word is host order
        return str(ipaddress.ip_address(raw)), int(port, 16)

    inodes = {}
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A":  # TCP_LISTEN
                inodes[fields[9]] = address(fields[1])
    found = set()
    for pid in pids:
        try:
            name = Path(f"/proc/{pid}/comm").read_text().strip()
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:[") and target[8:-1] in inodes:
                    found.add((name, *inodes[target[8:-1]]))
        except OSError:  # the process ended meanwhile
            continue
    return found


def _descendants(pid: int) -> set[int]:
    parent = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(stat.parent.name)] = int(fields[1])
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        out.add(p)
        todo += [c for c, pp in parent.items() if pp == p and c not in out]
    return out


def _is_loopback(ip: str) -> bool:
    import ipaddress

    a = ipaddress.ip_address(ip)
    return a.is_loopback or (a.version == 6 and a.ipv4_mapped is not None and a.ipv4_mapped.is_loopback)


def test_default_sweep_runs_a_grid_on_a_private_local_ray_that_listens_on_loopback_only(tmp_path):
    """The one test that starts the private local Ray: a 2x2 grid end to end, each cell its variant's
    run, the report's methods are the grid's cells, and while Ray ran no process of the sweep listened
    beyond 127.0.0.1."""
    from mlflow.tracking import MlflowClient

    from evo_ued.experiments import report as R

    uri = f"sqlite:///{tmp_path}/local.db"
    # 1 update, no held-out evaluation or GIFs: four runs of Ray's start-up and a checkpoint each.
    args = [a if a != "3" else "1" for a in TINY_RUN] + ["--eval-interval", "0", "--episode-gifs", "off"]
    log = open(tmp_path / "driver.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "evo_ued.cli", "sweep", "--presets", "dr", "--seeds", "5",
                             "--grid", "ppo.lr=1e-4,3e-4", "--grid", "head_activation=tanh,relu",
                             "--tracking-uri", uri, "--poll", "1", *args], cwd=tmp_path, env=cli_env(), stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    seen: set[tuple[str, str, int]] = set()
    try:
        while proc.poll() is None:
            seen |= _listeners(_descendants(proc.pid))
            time.sleep(0.5)
    finally:
        stop_group(proc)
        log.close()
    stderr = (tmp_path / "driver.log").read_text()
    assert proc.returncode == 0, stderr[-4000:]
    assert any(name == "gcs_server" for name, _, _ in seen), seen  # Ray's own servers were seen listening
    assert all(_is_loopback(ip) for _, ip, _ in seen), sorted(seen)

    sweep_id = re.search(r"sweep ([0-9a-f]{32}):", stderr).group(1)
    client = MlflowClient(uri)
    kids = client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'")
    assert float(client.get_run(sweep_id).data.tags["sweep.ray_start_s"]) > 0
    assert client.get_run(sweep_id).data.params["grid.ppo.lr"] == "1e-4,3e-4"
    assert sorted(r.data.tags["sweep.cell"] for r in kids) == sorted(
        f"ppo.lr={lr}+head_activation={act}" for lr in ("1e-4", "3e-4") for act in ("tanh", "relu"))
    variants = {r.data.tags["variant"] for r in kids}
    assert len(variants) == 4  # each cell its own variant (the tiny settings make them long: hashed)
    for r in kids:
        assert r.info.status == "FINISHED" and (r.data.tags["preset"], r.data.tags["seed"]) == ("dr", "5")
        assert r.info.run_name == f"{r.data.tags['variant']}-s5"
        assert r.data.tags["sweep.cell"] == f"ppo.lr={r.data.tags['grid.ppo.lr']}+head_activation=" \
                                            f"{r.data.tags['grid.head_activation']}"
        assert (tmp_path / "checkpoints" / r.info.run_id / "ckpt-1.pt").is_file()  # next to the store
    assert re.search(r"dr\+ppo.lr=3e-4\+head_activation=relu s5\s+1/1\s+upd", stderr)
    runs, parent = R.collect(client, [sweep_id])
    records = [R.record(client, r) for r in runs]
    R.label_methods(records)
    # A method per cell, named by its swept values (its variant, hashed here, would hide them).
    assert parent.info.run_id == sweep_id and {r.method for r in records} == {
        f"DR [dr+ppo.lr={lr}+head_activation={act}]" for lr in ("1e-4", "3e-4") for act in ("tanh", "relu")}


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
