"""`evo-ued` as a user runs it: a subprocess against a temporary SQLite MLflow store."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import cli_error

SMALL = ["--num-envs", "4", "--num-steps", "48", "--capacity", "8", "--grid-size", "7", "--max-steps", "20",
         "--threads", "1", "--act-threads", "1", "--eval-interval", "1", "--eval-episodes", "2", "--eval-mazes", "SixteenRooms,Maze",
         "--image-interval", "1", "--checkpoint-interval", "1", "--image-count", "4"]


def evo(args, cwd, timeout=300):
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    env.pop("MLFLOW_TRACKING_URI", None)
    return subprocess.run([sys.executable, "-m", "evo_ued.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)



def _run_name(args: list[str]) -> str:
    from evo_ued.experiments.run_args import parse_run_args
    from evo_ued.tracking.locate import default_run_name

    return default_run_name(parse_run_args(args)[0])


# The default --image-interval (1000): a 2-update run still logs its levels, at half its budget and at its end.
FINISHED = ["--operators", "add,remove,move_goal", "--updates", "2", "--seed", "1", *SMALL, "--image-interval", "1000"]
RUN_NAME = _run_name(FINISHED)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    # Started in one folder, recorded in a store in another: nothing may depend on the start folder.
    tmp = tmp_path_factory.mktemp("cli")
    (tmp / "start").mkdir()
    uri = f"sqlite:///{tmp}/store/store.db"
    proc = evo(["run", *FINISHED, "--tracking-uri", uri], cwd=tmp / "start")
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_id = proc.stdout.split("run ")[1].split(":")[0]
    (tmp / "stdout.txt").write_text(proc.stdout)
    return tmp, uri, run_id, proc.stderr


def test_a_run_ends_with_a_summary(finished_run):
    tmp, uri, run_id, _ = finished_run
    lines = (tmp / "stdout.txt").read_text().splitlines()
    assert re.fullmatch(rf"run {run_id}: finished at 2 updates in \d+m\d\ds", lines[0]), lines
    assert re.fullmatch(r"  held-out solved  \d\.\d{3} \(mean over the training-time mazes, at update 2\)", lines[1])
    assert lines[2] == f"  checkpoint       {tmp / 'store' / 'checkpoints' / run_id / 'ckpt-2.pt'}"
    assert lines[3].startswith(f"  open in UI       evo-ued ui --tracking-uri '{uri}'  then  http://127.0.0.1:5000/#/")
    assert lines[3].endswith(f"/runs/{run_id}")


def checkpoints_of(tmp, run_id):
    return sorted((tmp / "store" / "checkpoints" / run_id).glob("ckpt-*.pt"), key=lambda p: int(p.stem[5:]))


def test_run_records_params_tags_metrics_artifacts(finished_run):
    from mlflow.tracking import MlflowClient

    tmp, uri, run_id, _ = finished_run
    client = MlflowClient(uri)
    run = client.get_run(run_id)
    assert run.info.status == "FINISHED"
    p = run.data.params
    assert p["operators"] == "add,remove,move_goal" and p["updates"] == "2" and p["ppo.lr"] == "0.0001"
    assert p["preset"] == "accel" and p["fitness"] == "pvl" and p["num_envs"] == "4"
    t = run.data.tags
    assert t["algorithm"] == "ACCEL" and t["fitness"] == "pvl" and t["generator"] == "empty"
    assert t["operators"] == "add,remove,move_goal" and "torch.version" in t and "evo_ued.version" in t
    assert t["editor"] == "random_ops"
    assert t["preset"] == "accel" and t["mlflow.runColor"].startswith("#")
    # The package's own checkout (this project's editable install), although the run started in a plain folder.
    head = subprocess.run(["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"], capture_output=True, text=True)
    assert t["git.commit"] == head.stdout.strip() and t["git.dirty"] in ("true", "false")
    assert p["experiment"] == "evo-ued" and p["run_name"] == RUN_NAME  # resolved names, never None
    # The name is the variant (the preset and what differs from it) and the seed.
    assert RUN_NAME == f"{t['variant']}-s1" and t["variant"].startswith("accel+") and "editor=random_ops" in t["variant"]
    assert p["tracking_uri"] == uri and p["checkpoint_dir"] == str(tmp / "store" / "checkpoints")
    exp = client.get_experiment(run.info.experiment_id)
    assert exp.name == "evo-ued" and exp.tags["mlflow.experimentKind"] == "custom_model_development"
    # MLflow's saved views: envelopes around the page state, one opening on the curves (runs grouped),
    # one on the level images (runs ungrouped: MLflow shows no images while grouped).
    import json

    view = json.loads(exp.tags["mlflow.sharedViewState.evo-ued-curves"])
    assert view["name"] == "evo-ued curves" and isinstance(view["createdAt"], int)
    charts = json.loads(view["state"])["compareRunCharts"]
    assert [c["metricKey"] for c in charts if c["type"] == "LINE"][:2] == ["eval/mean/solved_rate", "eval/mean/return"]
    assert not [c for c in charts if c["type"] == "IMAGE"]
    levels = json.loads(exp.tags["mlflow.sharedViewState.evo-ued-levels"])
    (image,) = json.loads(levels["state"])["compareRunCharts"]
    assert levels["name"] == "evo-ued levels" and image["type"] == "IMAGE"
    # The card opens at the end of the budget, where every run of the study has its levels.
    assert image["imageKeys"] == ["levels/top_fitness"] and image["showRunParams"] is False and image["step"] == 2
    hist = client.get_metric_history(run_id, "student/policy_loss")
    assert sorted(m.step for m in hist) == [1, 2]
    sizes = client.get_metric_history(run_id, "population/size")
    # One point per update: the warm-up cycles before the first update are merged into step 1's point.
    assert sorted(m.step for m in sizes) == [1, 2]
    for name in ("eval/SixteenRooms/solved_rate", "eval/Maze/return", "eval/mean/solved_rate"):
        assert sorted(m.step for m in client.get_metric_history(run_id, name)) == [1, 2]
    assert client.get_metric_history(run_id, "perf/env_steps_per_s")

    def names(path):
        return [a.path for a in client.list_artifacts(run_id, path)]

    images = names("images")  # at update 1 (half the budget) and 2 (the end), although the interval is 1000
    assert any("step+1+" in n for n in images) and any("step+2+" in n for n in images)
    assert names("levels/top_fitness") == ["levels/top_fitness/step-000001.png", "levels/top_fitness/step-000002.png"]
    assert "config.json" in names("")
    assert "population/lineage.csv" in names("population")
    lineage = Path(client.download_artifacts(run_id, "population/lineage.csv", str(tmp))).read_text().splitlines()
    assert lineage[0].startswith("slot,uid,parent,generation")
    assert len(lineage) - 1 == len(names("population/levels"))
    assert any(n.endswith(".pt") for n in names("checkpoints"))
    assert "logbook.json" in names("") and "halloffame.txt" in names("")
    hof = Path(client.download_artifacts(run_id, "halloffame.txt", str(tmp))).read_text()
    first = hof.split("\n\n")[0]
    from evo_ued import Level

    assert Level.from_text(first).meta["scored_at_update"].isdigit() and "fitness: " in first
    assert [c.name for c in checkpoints_of(tmp, run_id)][-1] == "ckpt-2.pt"  # beside the store
    assert not (tmp / "start" / "runs").exists()  # nothing in the folder the run was started from


def test_eval_logs_final_metrics_into_the_run(finished_run):
    from mlflow.tracking import MlflowClient

    tmp, uri, run_id, _ = finished_run
    (tmp / "elsewhere").mkdir(exist_ok=True)
    proc = evo(["eval", run_id, "--mazes", "SixteenRooms,Labyrinth", "--episodes", "3", "--tracking-uri", uri],
               cwd=tmp / "elsewhere")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "SixteenRooms" in proc.stdout and "Labyrinth" in proc.stdout
    assert "±" not in proc.stdout and "runs)" not in proc.stdout  # one run: no standard error over runs
    client = MlflowClient(uri)
    m = client.get_run(run_id).data.metrics
    assert 0.0 <= m["eval/final/SixteenRooms/solved_rate"] <= 1.0
    assert "eval/final/mean/return" in m
    hist = client.get_metric_history(run_id, "eval/final/Labyrinth/solved_rate")
    assert [h.step for h in hist] == [2]


def test_eval_results_survive_a_failed_log_back(finished_run, monkeypatch, capsys):
    from evo_ued.cli import main

    tmp, uri, run_id, _ = finished_run
    other = tmp / "no-such-store" / "other.db"
    monkeypatch.chdir(tmp)
    Path("tiny.txt").write_text("name: Tiny\nmax_steps: 20\n#####\n#A..#\n#..G#\n#####\n")
    # The checkpoint file itself (a run id would be looked up in the missing store and refused before
    # any work); the log-back then targets its run in a store that does not hold it.
    code = main(["eval", str(checkpoints_of(tmp, run_id)[-1]), "--mazes", "tiny.txt", "--episodes", "2", "--tracking-uri", f"sqlite:///{other}"])
    out, err = capsys.readouterr()
    assert code == 1 and "Traceback" not in err, err
    assert "Tiny" in out and "solved" in out  # the table is printed
    (line,) = [ln for ln in err.splitlines() if ln.strip()]
    assert line.startswith(f"evo-ued eval: could not log the results back (run {run_id}: tracking store {other} "
                           "does not exist")
    saved = Path(line.rsplit("the table is saved in ", 1)[1])
    assert (tmp / saved).read_text().strip() == out.strip()
    assert not other.parent.exists()  # no empty store (or folder) made on the way


def test_eval_of_several_runs_prints_method_statistics(finished_run):
    tmp, uri, run_id, _ = finished_run
    ck = checkpoints_of(tmp, run_id)
    proc = evo(["eval", str(ck[0]), str(ck[-1]), "--mazes", "Maze", "--episodes", "2", "--no-log"], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ACCEL (2 runs)" in proc.stdout and "IQM" in proc.stdout
    assert f"warning: ACCEL has seed 1 2 times (runs {run_id[:8]}, {run_id[:8]})" in proc.stdout


def test_eval_keeps_variants_apart(finished_run, tmp_path):
    from evo_ued.algorithms import checkpoint as ckpt
    from evo_ued.config import from_dict, variant

    tmp, uri, run_id, _ = finished_run
    last = checkpoints_of(tmp, run_id)[-1]
    state = ckpt.load(last)
    state["config"]["fitness"] = "maxmc"           # the same student under another fitness: another variant
    other = ckpt.save(state, tmp_path / "ckpt-maxmc.pt")
    proc = evo(["eval", str(last), str(other), "--mazes", "Maze", "--episodes", "2", "--no-log"], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    names = {variant(from_dict(ckpt.load(p)["config"])) for p in (last, other)}
    assert len(names) == 2 and all(n.startswith("accel+") for n in names)
    for n in names:
        assert f"ACCEL [{n}] run {run_id}" in proc.stdout
    assert "runs)" not in proc.stdout           # two methods of one run each: no statistics over runs


def test_a_run_logs_one_episode_gif_per_held_out_maze(finished_run):
    from mlflow.tracking import MlflowClient
    from PIL import Image

    tmp, uri, run_id, _ = finished_run
    client = MlflowClient(uri)
    gifs = [a.path for a in client.list_artifacts(run_id, "episodes/update-000002")]
    assert gifs == ["episodes/update-000002/Maze.gif", "episodes/update-000002/SixteenRooms.gif"]
    with Image.open(client.download_artifacts(run_id, gifs[0], str(tmp))) as im:
        assert im.format == "GIF" and im.n_frames > 1
    assert not client.list_artifacts(run_id, "episodes/update-000001")  # --episode-gifs end: not at each eval


def test_show_with_a_run_writes_the_episode_as_a_gif(finished_run, tmp_path, monkeypatch, capsys):
    from PIL import Image

    from evo_ued.cli import main

    tmp, uri, run_id, _ = finished_run
    monkeypatch.chdir(tmp_path)
    assert main(["show", "SixteenRooms", "--run", run_id, "--tracking-uri", uri, "-o", "ep.gif"]) == 0
    out = capsys.readouterr().out
    steps = int(re.search(r"^SixteenRooms: (\d+) steps of \d+, return", out, re.M).group(1))
    with Image.open(tmp_path / "ep.gif") as im:
        assert im.n_frames == steps + 1 > 1
    assert f"episode: ep.gif ({steps + 1} frames)" in out


def test_show_with_a_run_refuses_bad_input_in_one_line(finished_run, tmp_path, monkeypatch, capsys):
    import shutil

    from mlflow.tracking import MlflowClient

    tmp, uri, run_id, _ = finished_run
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "copy.db"  # a run that wrote no checkpoint, in a copy of the store
    shutil.copy(tmp / "store" / "store.db", store)
    bare = MlflowClient(f"sqlite:///{store}").create_run("0").info.run_id
    cases = [
        (["show", "Atlantis", "--run", run_id, "--tracking-uri", uri], "'Atlantis' is neither a held-out maze (SixteenRooms,"),
        (["show", "Maze", "--run", "f" * 32, "--tracking-uri", uri], f"no checkpoint for '{'f' * 32}': no such run in"),
        (["show", "Maze", "--run", "nope", "--tracking-uri", uri], "not a file, and not an MLflow run id (32 hex digits)"),
        (["show", "Maze", "--run", bare, "--tracking-uri", f"sqlite:///{store}"], f"no checkpoint for run '{bare}': none in"),
        (["show", "Maze", "--run", run_id, "--tracking-uri", uri, "-o", "ep.png"], "give a path ending in .gif"),
        (["show", "Maze", "--seed", "3"], "--seed applies to an episode: give --run"),
    ]
    for args, fragment in cases:
        code, lines, err = cli_error(args, capsys)
        assert code == 2 and len(lines) == 1 and fragment in lines[0], (args, err)
    assert not list(tmp_path.glob("*.gif"))


def test_eval_says_an_unknown_run_id_fast_without_torch_or_mlflow(finished_run, tmp_path):
    # It took ~21 s: torch, scipy and the algorithms were imported before the lookup, and MLflow's store
    # (mlflow + SQLAlchemy) was built only to say the run is not there. Now the store file is read directly.
    import shutil
    import time

    from evo_ued.tracking.locate import sqlite_has_run

    tmp, uri, run_id, _ = finished_run
    (tmp_path / "with-store" / "runs").mkdir(parents=True)
    shutil.copy(tmp / "store" / "store.db", tmp_path / "with-store" / "runs" / "mlflow.db")  # the default store
    (tmp_path / "no-store").mkdir()
    probe = ("import sys\nfrom evo_ued.cli import main\ncode = main(sys.argv[1:])\n"
             "print(code, sorted(m for m in ('torch', 'mlflow', 'sqlalchemy', 'scipy', 'numba') if m in sys.modules))")
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    env.pop("MLFLOW_TRACKING_URI", None)
    for folder, said in (("with-store", "no such run in sqlite:///runs/mlflow.db"),
                         ("no-store", "the store sqlite:///runs/mlflow.db does not exist")):
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", probe, "eval", "0" * 32], cwd=tmp_path / folder, env=env,
                              capture_output=True, text=True, timeout=60)
        elapsed = time.perf_counter() - t0
        assert proc.stdout.strip() == "2 []", (folder, proc.stdout, proc.stderr[-2000:])
        assert said in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert elapsed < 3.0, (folder, elapsed)
    db = tmp / "store" / "store.db"
    assert sqlite_has_run(db, run_id) is True and sqlite_has_run(db, "0" * 32) is False
    (tmp_path / "garbage.db").write_bytes(b"not sqlite at all" * 100)
    assert sqlite_has_run(tmp_path / "garbage.db", run_id) is None  # MLflow's client then explains


@pytest.mark.parametrize("args, fragment", [
    (["run", "--operators", "add,teleport"], "unknown operator 'teleport'; known: add"),
    (["run", "--preset", "poet"], "unknown preset 'poet'; allowed: accel, plr-robust, plr, dr, paired, minimax"),
    (["run", "--fitness", "regret"], "unknown fitness 'regret'; known:"),
    (["run", "--generator", "nope"], "unknown generator 'nope'"),
    (["run", "--updates", "0"], "'updates' must be >= 1"),
    (["run", "--replay-prob", "1.5"], "'replay_prob' must be in [0, 1]"),
    (["run", "--num-envs", "many"], "invalid int value: 'many'"),
    (["run", "--no-such-flag"], "unrecognized arguments: --no-such-flag"),
    (["run", "--eval-mazes", "Atlantis"], "unknown held-out maze 'Atlantis'"),
    (["run", "--resume", "no-such-run"], "no checkpoint for 'no-such-run'"),
    (["run", "--resume", "0123456789abcdef0123456789abcdef"], "the store sqlite:///runs/mlflow.db does not exist"),
    (["run", "--config", "missing.toml"], "missing.toml: cannot read config file"),
    (["eval", "no-such-run"], "no checkpoint for 'no-such-run'"),
    (["run", "--eval-mazes", "all,Atlantis"], "unknown held-out maze 'all'"),
    (["eval", "x", "--mazes", "nowhere/level.txt"], "neither a held-out maze"),
    (["show", "nowhere/level.txt"], "neither a held-out maze"),
    (["frobnicate"], "unknown command 'frobnicate'; allowed: run, eval, ui, show"),
])
def test_bad_input_is_one_line_before_any_work(tmp_path, monkeypatch, capsys, args, fragment):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    code, lines, err = cli_error(args, capsys)
    assert code == 2
    assert len(lines) == 1, err
    assert fragment in lines[0]
    assert not (tmp_path / "runs").exists()  # nothing written


def test_config_file_typo_and_precedence(tmp_path, capsys):
    from evo_ued.cli import main, parse_run_args

    (tmp_path / "bad.toml").write_text("updates = 5\nnum_env = 4\n")
    assert main(["run", "--config", str(tmp_path / "bad.toml")]) == 2
    assert "unknown config key 'num_env'; allowed: preset, updates" in capsys.readouterr().err
    (tmp_path / "bad2.toml").write_text("[ppo]\nlearning_rate = 1\n")
    assert main(["run", "--config", str(tmp_path / "bad2.toml")]) == 2
    assert "unknown config key 'ppo.learning_rate'" in capsys.readouterr().err
    (tmp_path / "bad3.toml").write_text("updates = \n")
    assert main(["run", "--config", str(tmp_path / "bad3.toml")]) == 2
    assert "not valid TOML" in capsys.readouterr().err

    (tmp_path / "ok.toml").write_text('preset = "dr"\nupdates = 7\nseed = 3\n[ppo]\nlr = 0.0003\n')
    cfg, resume, _ = parse_run_args(["--config", str(tmp_path / "ok.toml"), "--seed", "9"])
    assert (cfg.preset, cfg.updates, cfg.seed, cfg.ppo.lr, cfg.replay_prob, cfg.train_on_new) == ("dr", 7, 9, 3e-4, 0.0, True)
    cfg, _, _ = parse_run_args(["--preset", "plr-robust", "--no-train-on-new", "--ppo.entropy-coef", "0.01"])
    assert cfg.generator == "dr" and cfg.replay_prob == 0.5 and cfg.ppo.entropy_coef == 0.01


def test_help_documents_every_field(capsys):
    from evo_ued.cli import main
    from evo_ued.config import RunConfig, field_names
    from evo_ued.student import PPOConfig

    with pytest.raises(SystemExit) as info:
        main(["run", "--help"])
    assert info.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for name in field_names(RunConfig):
        if name != "ppo":
            assert "--" + name.replace("_", "-") in out
    for name in field_names(PPOConfig):
        assert "--ppo." + name.replace("_", "-") in out
    assert "Budget in student gradient updates" in out


def test_help_is_fast_and_imports_no_heavy_library():
    # The goal is < 1 s (median ~0.3-0.4 s measured on this 2-core machine); the bound is generous for a loaded box.
    import statistics
    import time

    probe = ("import sys\nfrom evo_ued.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "print(sorted(m for m in ('torch', 'mlflow', 'numba', 'minigrid', 'scipy', 'ray', 'matplotlib') if m in sys.modules))")
    for args in (["--help"], ["run", "--help"], ["eval", "--help"]):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True, timeout=60)
            times.append(time.perf_counter() - t0)
            assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip().splitlines()[-1] == "[]", (args, proc.stdout[-300:])
        assert statistics.median(times) < 4.0, (args, times)


def test_start_banner_and_status_lines_without_a_terminal(finished_run):
    tmp, uri, run_id, stderr = finished_run
    lines = stderr.splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("evo-ued run "))
    head = lines[first:first + 5]
    assert head[0] == f"evo-ued run {run_id} ({RUN_NAME}, new run) in experiment 'evo-ued'"
    assert head[1].split() == ["store", uri]
    assert head[2].split() == ["checkpoints", str(tmp / "store" / "checkpoints" / run_id)]
    assert f"evo-ued ui --tracking-uri '{uri}'" in head[3] and f"/runs/{run_id}" in head[3]
    assert head[4].startswith("  config       preset accel, 2 updates; differs from the preset in: ")
    assert "num_envs=4" in head[4] and "seed=1" in head[4] and "tracking_uri" not in head[4]
    assert lines[first + 5] == "  student      fast backend on cpu, precision fp32 (--precision fp32)"
    # ACCEL trains on replayed levels only: the banner says how long it stays silent (4 of 8 levels, 4 a cycle).
    assert lines[first + 6] == ("  warm-up      no update before the population holds 4 levels (--min-fill 0.5 x "
                                "--capacity 8): at least 1 cycle of 4 new levels")
    # Output piped (no terminal): one-line status reports, the last at the end of the run.
    status = [ln for ln in lines if ln.startswith("[evo-ued] ")]
    assert status, stderr[-2000:]
    last = status[-1]
    for field in ("2/2 updates", "s/update", "ETA", "return", "held-out solved", "(@2)", "walls", "path"):
        assert field in last, last


def test_status_mode_falls_back_to_lines_on_a_zero_column_terminal():
    import fcntl
    import struct
    import termios

    from evo_ued.experiments.status import status_mode, terminal_columns

    master, slave = os.openpty()
    try:
        with os.fdopen(slave, "w") as tty:
            fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 0, 0, 0))
            assert tty.isatty() and terminal_columns(tty) == 0 and status_mode(None, tty) == "lines"
            fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
            assert terminal_columns(tty) == 120 and status_mode(None, tty) == "bar"
            assert status_mode(False, tty) == "lines"
    finally:
        os.close(master)


def test_resume_by_run_id_from_another_directory_falls_back_to_the_artifact(finished_run):
    import shutil

    from mlflow.tracking import MlflowClient

    tmp, uri, run_id, _ = finished_run
    # The local checkpoint folder is gone (another machine, a cleaned disk): the logged artifact is used.
    folder = tmp / "store" / "checkpoints" / run_id
    kept = tmp / "kept-checkpoints"
    folder.rename(kept)
    try:
        (tmp / "other").mkdir(exist_ok=True)
        proc = evo(["run", "--resume", run_id, "--updates", "3", "--tracking-uri", uri], cwd=tmp / "other")
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert f"evo-ued run {run_id} ({RUN_NAME}, resumed at update 2)" in proc.stderr
        assert (folder / "ckpt-3.pt").is_file() and (folder / "ckpt-2.pt").is_file()  # downloaded, then continued
        assert MlflowClient(uri).get_run(run_id).data.tags["resume.updates"] == "3"
        assert not (tmp / "other" / "runs").exists()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        kept.rename(folder)


def test_a_run_resumes_twice_with_a_growing_budget_and_in_another_precision(tmp_path, capsys, monkeypatch):
    from mlflow.tracking import MlflowClient

    from evo_ued.cli import main

    monkeypatch.chdir(tmp_path)   # in-process: three interpreter starts would cost the suite ~20 s
    uri = f"sqlite:///{tmp_path}/m.db"
    quick = [*SMALL, "--eval-interval", "0", "--image-interval", "0", "--episode-gifs", "off", "--tracking-uri", uri,
             "--no-progress"]
    assert main(["run", "--preset", "dr", "--updates", "1", *quick]) == 0
    run_id = capsys.readouterr().out.split("run ")[1].split(":")[0]
    assert main(["run", "--resume", run_id, "--updates", "2", "--tracking-uri", uri, "--no-progress"]) == 0
    # The second resume: its checkpoint holds the budget the first one raised.
    assert main(["run", "--resume", run_id, "--updates", "3", "--precision", "bf16", "--tracking-uri", uri,
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert f"resuming run {run_id} in bf16: it trained in fp32 until this checkpoint" in err
    assert "precision bf16 (emulated" in err or "precision bf16 (--precision" in err
    assert not list(tmp_path.glob("checkpoints/*/run.lock"))  # each run released its lock at its clean end
    run = MlflowClient(uri).get_run(run_id)
    assert run.data.params["updates"] == "1" and run.data.tags["resume.updates"] == "3"
    assert run.data.tags["precision"] == "bf16" and run.data.metrics["perf/updates"] == 3
