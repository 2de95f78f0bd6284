"""PAIRED's regret and Minimax's reward on hand-made rollouts (episode tables written by hand)."""

import copy

import numpy as np
import pytest

from evo_ued.levels.level import Level
from evo_ued.algorithms.paired import episode_max_mean, minimax_return, paired_regret
from evo_ued.envs.rollout import Rollout

LEVELS = [Level.empty(5, agent=(1, i + 1)) for i in range(3)]


def rollout(episodes, tags=(0, 1, 2)) -> Rollout:
    """A 3-env rollout (env i plays level i) with the given episodes: (level, return, complete)."""
    T, N = 8, 3
    z = np.zeros((T, N))
    return Rollout(
        images=np.zeros((T, N, 5, 5, 3), dtype=np.uint8), directions=z.astype(np.int64), actions=z.astype(np.int64),
        log_probs=z.astype(np.float32), values=z.astype(np.float32), rewards=z.astype(np.float32),
        dones=z.astype(bool), starts=z.astype(bool), level_idx=np.tile(np.arange(N), (T, 1)), levels=LEVELS,
        ep_env=np.array([e[0] for e in episodes]), ep_start=np.zeros(len(episodes), dtype=np.int64),
        ep_len=np.ones(len(episodes), dtype=np.int64), ep_level=np.array([e[0] for e in episodes]),
        ep_return=np.array([e[1] for e in episodes], dtype=np.float32),
        ep_complete=np.array([e[2] for e in episodes]), level_tags=np.array(tags))


# Level 0: the protagonist finishes twice (0.9, 0.5) and the antagonist once (0.8).
# Level 1: the protagonist finishes once (0.7) and is cut once (0.0, not counted); the antagonist
#          finishes 0.2 and 0.6.
# Level 2: the protagonist never finishes (cut); the antagonist finishes once (0.55).
PROT = rollout([(0, 0.9, True), (0, 0.5, True), (1, 0.7, True), (1, 0.0, False), (2, 0.0, False)])
ANTA = rollout([(0, 0.8, True), (1, 0.2, True), (1, 0.6, True), (2, 0.55, True)])


def test_max_and_mean_of_complete_episodes_per_level():
    best, mean = episode_max_mean(PROT)
    np.testing.assert_allclose(best, [0.9, 0.7, 0.0], rtol=1e-6)
    np.testing.assert_allclose(mean, [0.7, 0.7, 0.0], rtol=1e-6)


def test_paired_regret_is_max_antagonist_minus_mean_protagonist_clipped_at_zero():
    # level 0: 0.8 - 0.7 = 0.1; level 1: 0.6 - 0.7 < 0 -> 0; level 2: 0.55 - 0 (no protagonist episode).
    np.testing.assert_allclose(paired_regret(PROT, ANTA), [0.1, 0.0, 0.55], atol=1e-6)


def test_minimax_reward_is_minus_the_best_protagonist_return():
    got = minimax_return(PROT)
    np.testing.assert_allclose(got, [-0.9, -0.7, 0.0], rtol=1e-6)
    assert not np.signbit(got[2])   # 0, not -0, for a level the protagonist never solved


def test_rollouts_of_different_levels_are_refused():
    with pytest.raises(ValueError, match="same levels"):
        paired_regret(PROT, rollout([(0, 0.8, True)], tags=(0, 2, 1)))


SMALL = dict(num_envs=4, num_steps=32, grid_size=7, max_steps=20, threads=1, act_threads=1, eval_interval=0,
             image_interval=0)


def _loop(objective, n_blocks=6, **kw):
    from evo_ued.config import apply_overrides, preset_config
    from evo_ued.algorithms.paired import PairedLoop

    return PairedLoop(apply_overrides(preset_config("dr"), {**SMALL, **kw}, "test"), objective, n_blocks=n_blocks, z_dim=8)


@pytest.mark.parametrize("objective", ["paired", "minimax"])
def test_a_short_run_trains_every_network_and_logs_them(objective):
    import torch

    loop = _loop(objective)
    nets = [loop.student, loop.adversary] + ([loop.antagonist] if objective == "paired" else [])
    before = [[p.detach().clone() for p in n.parameters()] for n in nets]
    stats = [loop.cycle() for _ in range(3)]
    assert loop.updates == 3 and all(s.trained for s in stats)
    for n, b in zip(nets, before):
        assert any(not torch.equal(p, q) for p, q in zip(n.parameters(), b)), type(n).__name__
    m = stats[-1].metrics
    assert all(np.isfinite(m[k]) for k in ("student/policy_loss", "adversary/policy_loss", "adversary/reward"))
    assert ("antagonist/value_loss" in m) == (objective == "paired")
    assert 0 <= m["levels/new/walls"] <= 6
    if objective == "minimax":
        assert m["adversary/reward"] <= 0
    else:
        assert m["adversary/reward"] >= 0


@pytest.mark.parametrize("objective", ["paired", "minimax"])
def test_continuing_from_state_equals_an_uninterrupted_run(objective):
    ref = _loop(objective)
    for _ in range(2):
        ref.cycle()
    state = copy.deepcopy(ref.state_dict())   # a checkpoint's copy: the live tensors go on training
    want = [ref.cycle().metrics for _ in range(2)]
    resumed = _loop(objective, seed=99)        # a different seed: everything must come from the state
    resumed.load_state_dict(state)
    got = [resumed.cycle().metrics for _ in range(2)]
    assert got == want


@pytest.mark.parametrize("preset", ["paired", "minimax"])
def test_kill_9_then_resume_equals_an_uninterrupted_run(tmp_path, preset):
    import re
    import signal
    import subprocess
    import sys
    import time

    import torch
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms import checkpoint as ckpt

    tiny = ["--preset", preset, "--updates", "3", "--num-envs", "4", "--num-steps", "16", "--grid-size", "7",
            "--max-steps", "12", "--adversary-blocks", "5", "--threads", "1", "--act-threads", "1", "--eval-interval",
            "0", "--image-interval", "0", "--checkpoint-interval", "1", "--seed", "4"]
    env = {**__import__("os").environ, "MLFLOW_DISABLE_TELEMETRY": "true"}

    def cmd(folder, *args):
        return [sys.executable, "-m", "evo_ued.cli", "run", "--tracking-uri", f"sqlite:///{folder}/s.db", *args]

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    # The uninterrupted run trains beside the killed one (one thread each): the suite waits for one, not two.
    full = subprocess.Popen(cmd(a, *tiny), cwd=a, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc = subprocess.Popen(cmd(b, *tiny), cwd=b, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not list((b / "checkpoints").glob("*/ckpt-1.pt")):
        assert proc.poll() is None and time.time() - t0 < 240, "no checkpoint before the run ended"
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    (run_dir,) = list((b / "checkpoints").iterdir())
    resumed = subprocess.run(cmd(b, "--resume", run_dir.name), cwd=b, env=env, capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    _, err = full.communicate(timeout=300)
    assert full.returncode == 0, err[-2000:]
    assert re.search(r"walls \d+\.\d  path \d+\.\d", err), err[-2000:]   # the generated levels'
    (ra,) = list((a / "checkpoints").iterdir())
    la, lb = (ckpt.load(ckpt.latest(d))["loop"] for d in (ra, run_dir))
    nets = ["student", "adversary"] + (["antagonist"] if preset == "paired" else [])
    assert la["counters"] == lb["counters"] and la["counters"]["updates"] == 3
    for net in nets:
        for k in la[net]:
            assert torch.equal(la[net][k], lb[net][k]), f"{net}.{k}"
    client = MlflowClient(f"sqlite:///{b}/s.db")
    run = client.get_run(run_dir.name)
    assert run.info.status == "FINISHED" and run.data.tags["algorithm"] == {"paired": "PAIRED", "minimax": "Minimax"}[preset]
    assert "adversary/reward" in run.data.metrics and "levels/new/walls" in run.data.metrics
    # What `evo-ued report` reads of a run without a population: its generated levels' complexity
    # curves (figure 2) and its last batch best first (figure 4).
    from evo_ued.experiments import report as R
    from evo_ued.cli.report import complexity, fittest_levels

    rec = R.record(client, run)
    assert rec.updates == 3
    curves = complexity(client, [rec])
    assert all(sorted(c[0]) == [1, 2, 3] for c in curves.values()), curves
    best = fittest_levels(client, run_dir.name, 3, tmp_path)
    scores = [s for _, s in best]
    assert len(best) == 3 and scores == sorted(scores, reverse=True)
    assert all(lv.walls.shape == (7, 7) for lv, _ in best)


@pytest.mark.slow
@pytest.mark.parametrize("objective, cycles", [("minimax", 60), ("paired", 80)])
def test_the_adversary_learns_its_objective_against_fixed_students(objective, cycles):
    """The adversary alone learns: the students' learning rate is 0, so every change in the reward
    is the adversary's. Minimax must find levels the (random) protagonist fails on, PAIRED levels on
    which the antagonist's best episode beats the protagonist's average: both rewards rise.
    3x3 rooms, 4 blocks, a faster adversary (lr 3e-3) keep it to a minute or two; 0.58 s/cycle
    (minimax) and 1.2 s/cycle (paired) at 1 thread, measured 2026-12-17."""
    loop = _loop(objective, n_blocks=4, grid_size=5, num_envs=32, num_steps=64, max_steps=64)
    for opt in (loop.optimizer, loop.antagonist_optimizer):
        for group in opt.param_groups if opt is not None else ():
            group["lr"] = 0.0
    for group in loop.adversary_optimizer.param_groups:
        group["lr"] = 3e-3
    reward = np.array([loop.cycle().metrics["adversary/reward"] for _ in range(cycles)])
    first, last = reward[:10].mean(), reward[-10:].mean()
    # Measured (seeds 0, 1): minimax -0.24 -> -0.04 / -0.26 -> -0.11; paired 0.14 -> 0.20 at 80 cycles.
    assert last > first + {"minimax": 0.08, "paired": 0.03}[objective], (first, last)


@pytest.mark.parametrize("preset", ["lava-paired", "lava-minimax"])
def test_the_lava_presets_build_lava_levels_for_the_lava_student(preset):
    from evo_ued.algorithms.registry import make_algorithm
    from evo_ued.config import apply_overrides, preset_config, validate

    cfg = validate(apply_overrides(preset_config(preset), dict(num_envs=2, num_steps=16, threads=1, act_threads=1,
                                                               eval_interval=0, image_interval=0), "test"))
    assert (cfg.observation, cfg.reward, cfg.max_steps, cfg.adversary_blocks) == ("centred", "lava_paper", 100, 20)
    loop = make_algorithm(cfg)
    m = loop.cycle().metrics
    assert loop.updates == 1 and np.isfinite(m["adversary/reward"])
    assert all(lv.num_walls() == 0 and 0 <= lv.num_lava() <= 20 for lv in loop.last_levels)
    assert m["levels/new/walls"] == 0 and m["levels/new/lava"] == np.mean([lv.num_lava() for lv in loop.last_levels])
