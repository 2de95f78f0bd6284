"""Exact recurrent pass, GAE, PPO loss terms and the PPO update."""

import math

import numpy as np
import pytest
import torch

from evo_ued.levels.level import Level
from evo_ued.envs.rollout import Rollout, compute_gae
from evo_ued.student import LSTMRecord, PPOConfig, Student, collect_rollout, lstm_masked, lstm_reference, ppo_update
from evo_ued.student.fast.lstm_kernels import fast_sigmoid, fast_tanh
from evo_ued.student.ppo import make_optimizer, normalize_advantages, ppo_losses


# --------------------------------------------------------------------------- recurrent pass
def _random_starts(T, N, seed, mean_len):
    rng = np.random.default_rng(seed)
    starts = rng.random((T, N)) < 1.0 / mean_len
    starts[0, : N // 2] = True          # t = 0 must count as a start whether flagged or not
    starts[5, 0] = starts[6, 0] = True  # a length-1 episode
    starts[T - 1, 1] = True             # an episode of length 1 at the very end
    return starts


@pytest.mark.parametrize("mean_len", [1.5, 9, 1000])
def test_masked_lstm_equals_reference_outputs_and_grads(mean_len):
    torch.manual_seed(0)
    T, N, I = 64, 6, 149
    lstm = Student().lstm
    with torch.no_grad():
        lstm.bias_ih_l0.normal_(0, 0.2)
        lstm.bias_hh_l0.normal_(0, 0.2)
    starts = _random_starts(T, N, seed=1, mean_len=mean_len)
    x = torch.randn(T, N, I, requires_grad=True)
    w_out = torch.randn(T, N, 256)
    params = [lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0]

    def run(fn):
        lstm.zero_grad()
        x.grad = None
        y = fn()
        (y * w_out).sum().backward()
        return [y.detach(), x.grad.clone(), *[p.grad.clone() for p in params]]

    ref = run(lambda: lstm_reference(x, torch.from_numpy(starts), *params))
    got = run(lambda: lstm_masked(lstm, x, starts))
    for a, b in zip(ref, got):
        scale = max(1.0, float(a.abs().max()))
        assert float((a - b).abs().max()) <= 1e-5 * scale
    # The resets matter: without them the reference differs (the check can fail).
    no_reset = lstm_reference(x, torch.zeros(T, N, dtype=torch.bool), *params).detach()
    assert float((no_reset - ref[0]).abs().max()) > 1e-2


def test_masked_lstm_without_resets_equals_fused_lstm():
    torch.manual_seed(1)
    lstm = torch.nn.LSTM(7, 16)
    x = torch.randn(30, 3, 7)
    starts = np.zeros((30, 3), dtype=bool)  # t = 0 starts regardless
    assert torch.allclose(lstm_masked(lstm, x, starts), lstm(x)[0], atol=1e-6)


def test_masked_lstm_bad_input():
    lstm = torch.nn.LSTM(7, 16)
    with pytest.raises(ValueError, match=r"starts is \[5, 3\] but x is \[4, 3, ...\]"):
        lstm_masked(lstm, torch.randn(4, 3, 7), np.zeros((5, 3), dtype=bool))
    with pytest.raises(ValueError, match="CPU float32"):
        lstm_masked(lstm.double(), torch.randn(4, 3, 7, dtype=torch.float64), np.zeros((4, 3), dtype=bool))


def test_fast_nonlinearities_are_accurate():
    x = np.linspace(-20, 20, 40001).astype(np.float32)
    t = np.array([fast_tanh(v) for v in x])
    s = np.array([fast_sigmoid(v) for v in x])
    assert np.abs(t - np.tanh(x.astype(np.float64))).max() < 5e-7
    assert np.abs(s - 1 / (1 + np.exp(-x.astype(np.float64)))).max() < 5e-7
    assert fast_tanh(np.float32(0.0)) == 0.0
    assert fast_tanh(np.float32(1e30)) == fast_tanh(np.float32(50.0)) == -fast_tanh(np.float32(-50.0))


# --------------------------------------------------------------------------- GAE
def _rollout(rewards, values, dones, cut=None):
    T, N = rewards.shape
    z = np.zeros((T, N), dtype=np.int64)
    return Rollout(images=np.zeros((T, N, 5, 5, 3), np.uint8), directions=z, actions=z,
                   log_probs=np.zeros((T, N), np.float32), values=np.asarray(values, np.float32),
                   rewards=np.asarray(rewards, np.float32), dones=np.asarray(dones, bool),
                   starts=np.zeros((T, N), bool), level_idx=z, levels=[], ep_env=z[0], ep_start=z[0],
                   ep_len=z[0], ep_level=z[0], ep_return=np.zeros(N, np.float32), ep_complete=np.zeros(N, bool),
                   extras={} if cut is None else {"cut_at_end": np.asarray(cut, bool)})


def test_gae_hand_computed_with_a_done_and_the_cut():
    # env 0: goal at t=1, then an episode cut by the rollout end; env 1: done exactly at the last step.
    rewards = np.array([[0, 0], [1, 0], [0, 0], [0, 0.5]])
    values = np.array([[0.5, 0.1], [0.6, 0.1], [0.2, 0.1], [0.3, 0.1]])
    dones = np.array([[0, 0], [1, 0], [0, 0], [1, 1]], bool)
    g, lam = 0.9, 0.8
    r = compute_gae(_rollout(rewards, values, dones, cut=[True, False]), g, lam)
    # Hand computation: delta_t = r_t + g V_{t+1} (1 - done_t) - V_t; A_t = delta_t + g lam (1 - done_t) A_{t+1}.
    a0 = [0.04 + 0.72 * 0.4, 0.4, 0.07 + 0.72 * -0.3, -0.3]
    a1_3 = 0.4
    a1_2 = -0.01 + 0.72 * a1_3
    a1_1 = -0.01 + 0.72 * a1_2
    a1_0 = -0.01 + 0.72 * a1_1
    expected = np.array([a0, [a1_0, a1_1, a1_2, a1_3]]).T
    np.testing.assert_allclose(r.advantages, expected, atol=1e-6)
    np.testing.assert_allclose(r.returns, expected + values, atol=1e-6)
    # Bootstrapping the cut (value 1.0 after the last step) changes only env 0's cut episode.
    rb = compute_gae(_rollout(rewards, values, dones, cut=[True, False]), g, lam, bootstrap=np.array([1.0, 7.0]))
    exp_b = expected.copy()
    exp_b[3, 0] = 0.9 * 1.0 - 0.3
    exp_b[2, 0] = 0.07 + 0.72 * exp_b[3, 0]
    np.testing.assert_allclose(rb.advantages, exp_b, atol=1e-6)


# --------------------------------------------------------------------------- loss terms
def test_ppo_losses_hand_computed():
    cfg = PPOConfig(entropy_coef=0.01)
    logits = torch.tensor([[0.0, 0.0], [0.0, math.log(3.0)], [0.0, 0.0]])
    actions = torch.tensor([0, 1, 1])
    old_logp = torch.log(torch.tensor([0.4, 0.75, 1.0]))      # ratios 1.25, 1, 0.5
    adv = torch.tensor([1.0, -0.5, -1.0])
    values = torch.tensor([1.0, 0.0, 0.3])
    old_values = torch.tensor([0.5, 0.1, 0.3])
    returns = torch.tensor([2.0, 0.05, 0.3])
    t = ppo_losses(logits, values, actions, old_logp, old_values, returns, adv, cfg)
    # min(r A, clip(r) A): 1.2 (upper clip), -0.5, -0.8 (lower clip binds for a negative advantage).
    policy = -(1.2 - 0.5 - 0.8) / 3
    # max of unclipped and clipped squared errors: 1.69 (clipped to 0.7), 0.0025, 0.
    value = 0.5 * (1.69 + 0.0025 + 0.0) / 3
    ent = (math.log(2) + -(0.25 * math.log(0.25) + 0.75 * math.log(0.75)) + math.log(2)) / 3
    kl = ((0.25 - math.log(1.25)) + 0.0 + (-0.5 - math.log(0.5))) / 3
    assert float(t["policy_loss"]) == pytest.approx(policy, abs=1e-6)
    assert float(t["value_loss"]) == pytest.approx(value, abs=1e-6)
    assert float(t["entropy"]) == pytest.approx(ent, abs=1e-6)
    assert float(t["loss"]) == pytest.approx(policy + 0.5 * value - 0.01 * ent, abs=1e-6)
    assert float(t["clip_frac"]) == pytest.approx(2 / 3)
    assert float(t["approx_kl"]) == pytest.approx(kl, abs=1e-6)


def test_advantage_normalisation_uses_unbiased_std():
    out = normalize_advantages(torch.tensor([1.0, 2.0, 3.0, 4.0]))
    std = math.sqrt(5.0 / 3.0)
    torch.testing.assert_close(out, (torch.tensor([1.0, 2.0, 3.0, 4.0]) - 2.5) / (std + 1e-5))


# --------------------------------------------------------------------------- the update
def _real_rollout(student, n=8, steps=48, seed=0, record=None):
    from evo_ued.envs import BatchedMaze
    rng = np.random.default_rng(seed)
    levels = []
    for _ in range(n):
        lv = Level.empty(6)
        free = [(x, y) for x in range(1, 5) for y in range(1, 5)]
        i, j = rng.choice(len(free), 2, replace=False)
        levels.append(Level(lv.walls, free[i], free[j], int(rng.integers(4))))
    env = BatchedMaze(levels, max_steps=20)
    return collect_rollout(env, student, steps, generator=torch.Generator().manual_seed(seed), record=record)


def test_first_epoch_terms_match_the_collected_rollout():
    torch.manual_seed(0)
    s = Student()
    r = _real_rollout(s)
    before = [p.detach().clone() for p in s.parameters()]
    cfg = PPOConfig(epochs=1)
    stats = ppo_update(s, make_optimizer(s, cfg), r, cfg)
    # On the first pass the policy is the one that acted: ratio 1, so no clipping, no KL, and the
    # surrogate is -mean(normalised advantages) = 0; V = V_old, so the value loss is 0.5 mean((V - R)^2).
    assert stats["approx_kl"] == pytest.approx(0.0, abs=1e-6)
    assert stats["clip_frac"] == 0.0
    assert stats["policy_loss"] == pytest.approx(0.0, abs=1e-5)
    assert stats["value_loss"] == pytest.approx(0.5 * np.mean((r.values - r.returns) ** 2), rel=1e-4)
    assert stats["grad_norm"] > 0
    assert any(float((p.detach() - q).abs().max()) > 0 for p, q in zip(s.parameters(), before))


def test_update_moves_the_policy_and_clips_the_gradient():
    torch.manual_seed(1)
    s = Student()
    r = _real_rollout(s, seed=1)
    cfg = PPOConfig(epochs=3, minibatches=4, lr=1e-3)
    opt = make_optimizer(s, cfg)
    stats = ppo_update(s, opt, r, cfg, generator=torch.Generator().manual_seed(0))
    assert set(stats) == {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "grad_norm"}
    assert all(np.isfinite(v) for v in stats.values())
    assert stats["approx_kl"] > 0
    # Adam took epochs * minibatches steps.
    assert opt.state[next(iter(s.parameters()))]["step"] == 12
    with pytest.raises(ValueError, match="minibatches"):
        ppo_update(s, opt, r, PPOConfig(minibatches=3))
    with pytest.raises(ValueError, match="compute_gae"):
        r.advantages = None
        ppo_update(s, opt, r, cfg)


def _forward_and_grads(s, r, record):
    s.zero_grad(set_to_none=True)
    logits, values = s.evaluate(torch.from_numpy(r.images), torch.from_numpy(r.directions), r.starts, record)
    (logits.square().sum() + values.square().sum()).backward()
    return logits.detach(), values.detach(), [p.grad.clone() for p in s.parameters()]


def test_recorded_acting_pass_gives_the_masked_pass_outputs_and_gradients():
    torch.manual_seed(4)
    s = Student()
    rec = LSTMRecord.empty(48, 8, s.hidden)
    r = _real_rollout(s, seed=4, record=rec)
    assert r.starts[1:].sum() > 5                     # episodes end, and the state resets, inside
    lg0, v0, g0 = _forward_and_grads(s, r, None)
    lg1, v1, g1 = _forward_and_grads(s, r, rec)
    torch.testing.assert_close(lg1, lg0, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(v1, v0, atol=1e-5, rtol=1e-4)
    for a, b in zip(g1, g0):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    # The record is what acting saw: the heads on its h give the rollout's values.
    np.testing.assert_allclose(s.heads(rec.h)[1].detach().numpy(), r.values, atol=1e-5)
    # A record of the wrong rollout is caught; a corrupted one changes the result (the path is used).
    with pytest.raises(ValueError, match="record is for"):
        s.evaluate(torch.from_numpy(r.images[:10]), torch.from_numpy(r.directions[:10]), r.starts[:10], rec)
    rec.gates.mul_(0.5)
    assert (_forward_and_grads(s, r, rec)[2][0] - g0[0]).abs().max() > 1e-3


@pytest.mark.parametrize("minibatches", [1, 2])
def test_ppo_update_uses_the_record_only_at_the_acting_parameters(minibatches):
    cfg = PPOConfig(epochs=2, minibatches=minibatches, lr=1e-3)

    def run(record, corrupt=False, stale=False):
        torch.manual_seed(5)
        s = Student()
        rec = LSTMRecord.empty(48, 8, s.hidden) if record else None
        r = _real_rollout(s, seed=5, record=rec)
        if corrupt:
            rec.gates.fill_(0.3)
        if stale:                       # the parameters change after acting: the record must be ignored
            with torch.no_grad():
                s.critic_out.bias.add_(0.0)
        stats = ppo_update(s, make_optimizer(s, cfg), r, cfg, generator=torch.Generator().manual_seed(0), record=rec)
        return stats, [p.detach().clone() for p in s.parameters()]

    base, p0 = run(False)
    used, p1 = run(True)
    for k in base:
        assert used[k] == pytest.approx(base[k], rel=1e-3, abs=1e-6), k
    for a, b in zip(p1, p0):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    corrupted, _ = run(True, corrupt=True)                  # the update does read the record...
    assert abs(corrupted["grad_norm"] - base["grad_norm"]) > 1e-3
    stale, p2 = run(True, corrupt=True, stale=True)         # ...but not once the parameters moved
    assert stale == base and all(torch.equal(a, b) for a, b in zip(p2, p0))


def test_lstm_kernels_do_not_depend_on_the_thread_count():
    # The rows are split over numba's threads; each row's arithmetic must not depend on the split.
    from evo_ued.student.fast import lstm_kernels as K

    rng = np.random.default_rng(3)
    N, H = 7, 16
    f32 = lambda *shape: rng.normal(size=shape).astype(np.float32)  # noqa: E731
    gates, c_prev, dh_out, dh_rec, dc_in = f32(N, 4 * H), f32(N, H), f32(N, H), f32(N, H), f32(N, H)
    keep, keep_next = (rng.random(N) > 0.3).astype(np.float32), (rng.random(N) > 0.3).astype(np.float32)
    outs = []
    for threads in (1, 2):
        K.set_threads(threads)
        g, dc = gates.copy(), dc_in.copy()
        c, tanh_c, h, h_next = (np.zeros((N, H), np.float32) for _ in range(4))
        d = np.zeros_like(g)
        K.step_forward(g, c_prev, keep, c, tanh_c, h, h_next, keep_next, True)
        K.step_backward(dh_out, dh_rec, dc, g, c_prev, keep, tanh_c, keep_next, d)
        outs.append((g, c, tanh_c, h, h_next, d, dc))
    K.set_threads(torch.get_num_threads())
    assert np.abs(outs[0][5]).max() > 0
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


def test_the_kernels_leave_torchs_thread_count_alone():
    # numba's OpenMP layer shares torch's runtime; starting it once reset torch to all cores.
    import subprocess
    import sys

    code = ("import numpy as np, torch; torch.set_num_threads(1)\n"
            "from evo_ued.student.fast import lstm_kernels as K\n"
            "z = np.zeros((2, 4), np.float32); k = np.ones(2, np.float32)\n"
            "K.step_forward(np.zeros((2, 16), np.float32), z, k, z.copy(), z.copy(), z.copy(), z.copy(), k, True)\n"
            "print(torch.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-1000:]
    assert out.stdout.split() == ["1"]


def test_learning_rate_annealing_hand_computed():
    assert PPOConfig().lr_at(500) == 1e-4                      # 0: constant, the paper's
    cfg = PPOConfig(lr=1e-4, lr_anneal_updates=1000)
    assert [cfg.lr_at(u) for u in (0, 250, 400, 1000, 1200)] == pytest.approx([1e-4, 0.75e-4, 0.6e-4, 0.0, 0.0])
    with pytest.raises(ValueError, match="lr_anneal_updates"):
        PPOConfig(lr_anneal_updates=-1).validate()


def test_the_learner_sets_the_annealed_rate_before_each_update():
    from evo_ued.config import preset_config, apply_overrides
    from evo_ued.envs import BatchedMaze
    from evo_ued.algorithms.learner import Learner

    cfg = apply_overrides(preset_config("dr"), {"num_envs": 2, "num_steps": 8, "threads": 1, "act_threads": 1,
                                                "ppo": {"lr_anneal_updates": 4, "epochs": 1}}, "test")
    learner = Learner(cfg)
    env = BatchedMaze([Level.empty(15)] * 2, max_steps=250)
    gen = torch.Generator().manual_seed(0)
    seen = []
    for update in (1, 2, 4):
        learner.train(learner.rollout(env, gen, for_training=True), update)
        seen.append(learner.optimizer.param_groups[0]["lr"])
    assert seen == pytest.approx([1e-4, 0.75e-4, 0.25e-4])


def test_the_learner_bootstraps_cut_episodes_when_asked():
    from evo_ued.config import preset_config, apply_overrides
    from evo_ued.envs import BatchedMaze
    from evo_ued.algorithms.learner import Learner

    advantages = []
    for boot in (False, True):
        cfg = apply_overrides(preset_config("dr"), {"num_envs": 2, "num_steps": 8, "threads": 1, "act_threads": 1,
                                                    "ppo": {"bootstrap_cut": boot}}, "test")
        torch.manual_seed(0)
        r = Learner(cfg).rollout(BatchedMaze([Level.empty(15)] * 2, max_steps=250), torch.Generator().manual_seed(0))
        assert r.extras["cut_at_end"].all()
        advantages.append(r.advantages)
    assert np.abs(advantages[0][-1] - advantages[1][-1]).min() > 0
