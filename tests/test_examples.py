"""The shipped examples work as docs/usage.md says: the TOML configs and the user plugins through the CLI."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TINY = ["--updates", "2", "--grid-size", "7", "--num-envs", "4", "--num-steps", "16", "--capacity", "16",
        "--max-steps", "20", "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0",
        "--checkpoint-interval", "0"]



def _examples_path() -> str:
    """examples/ ahead of the caller's PYTHONPATH, which may name the checkout under test."""
    return os.pathsep.join(p for p in (str(EXAMPLES), os.environ.get("PYTHONPATH", "")) if p)


@pytest.mark.parametrize("preset", ["accel", "plr-robust", "dr"])
def test_example_config_is_its_preset_and_valid(preset):
    from evo_ued.cli import parse_run_args
    from evo_ued.config import changes, preset_config, validate

    cfg, _, _ = parse_run_args(["--config", str(EXAMPLES / f"{preset}.toml"), "--seed", "3"])
    validate(cfg)
    # The commented file spells out the preset's paper settings; only the flag differs.
    assert changes(preset_config(preset), cfg) == {"seed": 3}


def test_user_operator_adds_two_neighbouring_walls():
    sys.path.insert(0, str(EXAMPLES))
    try:
        from my_operators import add_wall_pair
    finally:
        sys.path.remove(str(EXAMPLES))
    from evo_ued.levels.level import Level

    lv = Level.empty(9, goal=(7, 7), agent=(1, 1))
    (out,) = add_wall_pair(lv, np.random.default_rng(0))
    new = np.argwhere(out.walls[1:-1, 1:-1])
    assert out is lv and len(new) == 2 and np.abs(new[0] - new[1]).sum() == 1
    assert out.goal == (7, 7) and out.agent == (1, 1) and out.validate() is out


def test_user_selection_is_a_tournament_on_regret():
    sys.path.insert(0, str(EXAMPLES))
    try:
        from my_selection import regret_tournament
    finally:
        sys.path.remove(str(EXAMPLES))
    import random

    from evo_ued.levels.individual import make_individual
    from evo_ued.levels.level import Level
    from evo_ued.evolution.population import Population

    pop = Population(capacity=4)
    low, high = (make_individual(Level.empty(7, goal=(5, 5), agent=(1, g)), uid=g) for g in (1, 2))
    pop.curate([low, high], np.array([0.1, 0.9]))
    random.seed(0)
    picks = regret_tournament(pop, 2000, np.random.default_rng(0))
    assert len(picks) == 2000 and all(p is low or p is high for p in picks)
    # A tournament of 3 uniform draws from 2 levels is won by the low-regret one only when all 3 hit it.
    assert abs(np.mean([p is low for p in picks]) - 1 / 8) < 0.03


def test_user_plugins_run_through_the_cli(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/m.db"
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": _examples_path()}
    proc = subprocess.run(
        [sys.executable, "-m", "evo_ued.cli", "run", "--config", str(EXAMPLES / "accel.toml"),
         "--operators", "add,remove,my_operators:add_wall_pair", "--fitness", "my_fitness:pvl_times_uncertainty",
         "--selection", "my_selection:regret_tournament", "--tracking-uri", uri, *TINY], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_id = proc.stdout.split("run ")[1].split(":")[0]
    run = MlflowClient(uri).get_run(run_id)
    assert run.data.params["fitness"] == "my_fitness:pvl_times_uncertainty"
    assert run.data.params["operators"] == "add,remove,my_operators:add_wall_pair"
    assert run.data.params["selection"] == "my_selection:regret_tournament"
    assert run.data.metrics["loop/replay"] in (0.0, 1.0) and "levels/replay/walls" in run.data.metrics
    assert run.info.status == "FINISHED" and "population/fitness_mean" in run.data.metrics


def test_a_user_algorithm_runs_through_the_cli_and_resumes_exactly(tmp_path):
    # examples/my_algorithm.py: one file, no change to evo-ued. A run of 4 updates killed after 2 and
    # resumed equals the uninterrupted one (its buffer travels in the checkpoint).
    from mlflow.tracking import MlflowClient

    import torch

    from evo_ued.algorithms import checkpoint as ckpt

    sys.path.insert(0, str(EXAMPLES))
    try:
        import my_algorithm
    finally:
        sys.path.remove(str(EXAMPLES))
    uri = f"sqlite:///{tmp_path}/m.db"
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": _examples_path()}
    proc = subprocess.run(
        [sys.executable, "-m", "evo_ued.cli", "run", "--preset", "dr", *TINY, "--algorithm",
         "my_algorithm:SamplingForLearnability", "--algo.keep", "8", "--updates", "4", "--checkpoint-interval", "2",
         "--tracking-uri", uri],
        cwd=tmp_path, env=env,
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_id = proc.stdout.split("run ")[1].split(":")[0]
    run = MlflowClient(uri).get_run(run_id)
    assert run.info.status == "FINISHED" and run.data.tags["algorithm"] == "SFL"
    assert run.data.params["algorithm"] == "my_algorithm:SamplingForLearnability"
    # Its own settings are params, the one set and the defaults; its description names what it scores by.
    assert (run.data.params["algo.keep"], run.data.params["algo.rounds"], run.data.params["algo.refresh"]) == ("8", "2", "10")
    assert run.data.tags["fitness"] == "learnability" and "+algo.keep=8" in run.data.tags["variant"]
    assert "warm-up" not in proc.stderr  # it trains from its first cycle: no population warm-up to announce
    assert "student/replay_levels_solved" in run.data.metrics and "levels/new/walls" in run.data.metrics
    arts = {a.path for a in MlflowClient(uri).list_artifacts(run_id)}
    assert "sfl_buffer.txt" in arts
    # Continuing from the update-2 checkpoint in this process gives the run's own update-4 state.
    folder = tmp_path / "checkpoints" / run_id
    mid, end = ckpt.load(folder / "ckpt-2.pt"), ckpt.load(folder / "ckpt-4.pt")
    from evo_ued.config import from_dict

    algo = my_algorithm.SamplingForLearnability(from_dict(mid["config"]))
    algo.load_state_dict(mid["loop"])
    while algo.updates < 4:
        algo.cycle()
    for name, value in algo.state_dict()["student"].items():
        assert torch.equal(value, end["loop"]["student"][name]), name
    assert algo.state_dict()["sfl"] == end["loop"]["sfl"]


# The metrics the population loop's cycle adds whatever its steps do.
FRAMEWORK_METRICS = ("perf/cycle_seconds", "perf/env_steps_per_s", "perf/env_steps", "loop/cycles")


def _tiny_dr():
    from evo_ued.config import apply_overrides, preset_config

    return apply_overrides(preset_config("dr"), dict(num_envs=4, num_steps=16, capacity=8, grid_size=7, max_steps=20,
                                                     threads=1, act_threads=1, eval_interval=0, image_interval=0,
                                                     seed=3), "test")


def test_the_user_algorithm_keeps_the_loops_metrics_logbook_and_livelock_guard(monkeypatch):
    # SFL overrides steps of the cycle, not the cycle: the framework's part stays. A guard of one stalled
    # cycle would stop it at once if its training (every cycle; its population stays empty) went unseen.
    from evo_ued.algorithms import loop as loop_module

    sys.path.insert(0, str(EXAMPLES))
    try:
        import my_algorithm
    finally:
        sys.path.remove(str(EXAMPLES))
    monkeypatch.setattr(loop_module, "STALL_CYCLES", 1)
    algo = my_algorithm.SamplingForLearnability(_tiny_dr())
    stats = [algo.cycle() for _ in range(3)]
    for n, st in enumerate(stats, 1):
        assert set(FRAMEWORK_METRICS) <= st.metrics.keys(), sorted(st.metrics)
        assert st.metrics["loop/cycles"] == n and st.trained and st.kind == "replay"
    assert stats[-1].metrics["perf/env_steps"] == algo.env_steps > 0
    assert [row["gen"] for row in algo.logbook] == [1, 2, 3] and algo.updates == 3
    assert "replay" in algo.logbook.chapters and len(algo.logbook.chapters["replay"]) == 3


def test_a_subclass_overriding_a_step_keeps_the_framework_part(monkeypatch):
    from evo_ued.algorithms import loop as loop_module
    from evo_ued.algorithms.loop import LivelockError, Loop, Step

    class PlayOnly(Loop):
        def new_step(self, record):
            rollout, played = self.play([self.individual() for _ in range(self.cfg.num_envs)])
            return Step(played, np.full(len(played), -np.inf), len(played))

    algo = PlayOnly(_tiny_dr())
    st = algo.cycle()
    assert set(FRAMEWORK_METRICS) <= st.metrics.keys() and not st.trained and len(algo.logbook) == 1
    # It never trains and stores nothing: the guard still stops it.
    monkeypatch.setattr(loop_module, "STALL_CYCLES", 1)
    with pytest.raises(LivelockError, match="scored no level"):
        algo.cycle()


def test_a_user_algorithms_settings_are_flags_toml_keys_and_checked_once(tmp_path, monkeypatch, capsys):
    from evo_ued.config import ConfigError
    from evo_ued.experiments.preflight import prepare
    from evo_ued.experiments.run_args import parse_run_args

    monkeypatch.syspath_prepend(str(EXAMPLES))
    algo = ["--preset", "dr", "--algorithm", "my_algorithm:SamplingForLearnability"]
    with pytest.raises(SystemExit):
        parse_run_args([*algo, "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--algo.keep N Levels kept in the buffer. (default: 32)" in help_text
    assert "settings of the algorithm my_algorithm:SamplingForLearnability" in help_text
    cfg, _, _ = parse_run_args([*algo, "--algo.keep", "8"])
    assert cfg.algo == {"keep": 8}
    toml = tmp_path / "sfl.toml"
    toml.write_text('preset = "dr"\nalgorithm = "my_algorithm:SamplingForLearnability"\n[algo]\nkeep = 8\n',
                    encoding="utf-8")
    assert parse_run_args(["--config", str(toml)])[0].algo == {"keep": 8}
    assert parse_run_args(["--config", str(toml), "--algo.keep", "4"])[0].algo == {"keep": 4}  # flags win
    # A key it does not declare, or a value of the wrong type, is one line before anything runs.
    for bad, message in (('[algo]\nkep = 8\n', "unknown config key 'algo.kep'; allowed: algo.refresh, algo.rounds, "
                                                "algo.keep"),
                         ('[algo]\nkeep = "many"\n', "'algo.keep' must be an integer")):
        toml.write_text(f'preset = "dr"\nalgorithm = "my_algorithm:SamplingForLearnability"\n{bad}', encoding="utf-8")
        with pytest.raises(ConfigError, match=message):
            parse_run_args(["--config", str(toml)])
    # A built-in algorithm declares none: an [algo] table for it is refused at the check (prepare) too.
    from evo_ued.config import apply_overrides, preset_config

    with pytest.raises(ConfigError, match="algorithm Loop declares no settings"):
        prepare(apply_overrides(preset_config("dr"), {"algo": {"keep": 8}, "tracking_uri": f"sqlite:///{tmp_path}/s.db"},
                                "test"))


def test_a_decide_step_naming_no_step_is_one_line():
    from evo_ued.algorithms.contract import AlgorithmError
    from evo_ued.algorithms.loop import Loop

    class Typo(Loop):
        def decide(self) -> str:
            return "replya"

    with pytest.raises(AlgorithmError, match=r"Typo.decide\(\) returned 'replya'; it returns one of 'replay', 'new'"):
        Typo(_tiny_dr()).cycle()
