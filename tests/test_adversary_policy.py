"""The adversary's network (the original's sizes), its rollout, GAE on a terminal-only reward, and PPO."""

import numpy as np
import pytest
import torch

from evo_ued.envs.adversary import AdversaryEnv
from evo_ued.config.ppo import PPOConfig
from evo_ued.student.adversary import (AdversaryNetwork, adversary_gae, adversary_ppo_update,
                                       collect_adversary_rollout)


def _params(net):
    return sum(p.numel() for p in net.parameters())


def test_network_has_the_original_sizes():
    # 15 x 15, 50 blocks: 52 steps, 169 actions; conv 13*13*128 = 21,632 + time 10 + z 50 = 21,692.
    rec = AdversaryNetwork(15, 52, 50, recurrent=True)
    ff = AdversaryNetwork(15, 52, 50, recurrent=False)
    assert rec.num_actions == 169 and rec.core_in == 21_692 and rec.first_conv.shape == (128, 169, 1024)
    assert _params(rec) == 3_584 + 540 + 4 * 256 * (21_692 + 256) + 2 * 4 * 256 + 2 * (256 * 32 + 32) + 32 * 169 + 169 + 33
    assert round(_params(rec) / 1e6, 2) == 22.50 and round(_params(ff) / 1e6, 2) == 1.40


def test_gae_of_a_terminal_only_reward_by_hand():
    values = np.array([[0.5], [0.2], [0.1]], dtype=np.float32)
    adv, ret = adversary_gae(values, np.array([1.0]), gamma=0.9, lam=0.5)
    d2 = 1.0 - 0.1                     # last step: reward, terminal
    d1 = 0.9 * 0.1 - 0.2
    d0 = 0.9 * 0.2 - 0.5
    expect = [d0 + 0.45 * (d1 + 0.45 * d2), d1 + 0.45 * d2, d2]
    np.testing.assert_allclose(adv[:, 0], expect, rtol=1e-6)
    np.testing.assert_allclose(ret, adv + values, rtol=1e-6)


@pytest.mark.parametrize("recurrent", [True, False])
def test_rollout_builds_valid_levels_and_is_reproducible(recurrent):
    def run():
        torch.manual_seed(0)
        net = AdversaryNetwork(7, 6, 5, hidden=16, recurrent=recurrent)
        env = AdversaryEnv(8, size=7, n_blocks=4, z_dim=5, rng=np.random.default_rng(1))
        return collect_adversary_rollout(env, net, torch.Generator().manual_seed(2))

    a, b = run(), run()
    assert a.images.shape == (6, 8, 7, 7, 3) and a.actions.shape == (6, 8) and a.z.shape == (6, 8, 5)
    assert (a.time_steps == np.arange(6)[:, None]).all()
    assert np.array_equal(a.actions, b.actions) and [lv.to_text() for lv in a.levels] == [lv.to_text() for lv in b.levels]
    for lv in a.levels:
        lv.validate()
        assert lv.num_walls() <= 4 and lv.goal != lv.agent


@pytest.mark.parametrize("recurrent", [True, False])
def test_ppo_moves_the_adversary_toward_the_rewarded_goal_cell(recurrent):
    # Reward 1 when the goal (step 0) went to cell 0: a few updates must raise that action's probability.
    torch.manual_seed(3)
    net = AdversaryNetwork(6, 4, 4, hidden=16, recurrent=recurrent)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3, eps=1e-5)
    env = AdversaryEnv(64, size=6, n_blocks=2, z_dim=4, rng=np.random.default_rng(4))
    gen = torch.Generator().manual_seed(5)
    cfg = PPOConfig(epochs=4)

    def p_cell0():
        r = collect_adversary_rollout(env, net, gen)
        with torch.no_grad():
            logits, _ = net.evaluate(*(torch.from_numpy(x) for x in (r.images[:1], r.time_steps[:1], r.z[:1])))
        return float(logits[0].softmax(-1)[:, 0].mean()), r

    before, r = p_cell0()
    for _ in range(15):
        stats = adversary_ppo_update(net, opt, r, (r.actions[0] == 0).astype(float), cfg)
        assert all(np.isfinite(v) for v in stats.values())
        r = collect_adversary_rollout(env, net, gen)
    after, _ = p_cell0()
    assert before == pytest.approx(1 / 16, rel=0.1) and after > 2 * before


@pytest.mark.parametrize("recurrent", [True, False])
def test_the_grid_difference_path_equals_the_dense_network(recurrent):
    # Acting (carried first layer), evaluate (running sum of grid differences) and the reference
    # (the dense layer at every step, the student's reference LSTM) agree in values, log-probabilities
    # and gradients.
    torch.manual_seed(6)
    net = AdversaryNetwork(9, 22, 6, hidden=32, recurrent=recurrent)
    with torch.no_grad():                      # leave the all-zero biases: every term must matter
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    env = AdversaryEnv(16, size=9, n_blocks=20, z_dim=6, rng=np.random.default_rng(7))
    r = collect_adversary_rollout(env, net, torch.Generator().manual_seed(8))
    assert (r.images[1:] == r.images[:-1]).all(axis=(2, 3, 4)).any()     # a wasted step (wall on a wall) included
    episodes = [torch.from_numpy(x) for x in (r.images, r.time_steps, r.z)]
    # Whole episodes (identical first grids), and their tails from step 3 (distinct first grids).
    for start in (0, 3):
        grads, outs = [], []
        for fn in (net.evaluate, net.evaluate_dense):
            net.zero_grad()
            logits, values = fn(*(x[start:] for x in episodes))
            (logits.log_softmax(-1)[..., :5].sum() + values.square().sum()).backward()
            outs.append((logits.detach(), values.detach()))
            grads.append({k: p.grad.clone() for k, p in net.named_parameters()})
        torch.testing.assert_close(outs[0], outs[1], rtol=1e-5, atol=1e-5)
        for k, want in grads[1].items():   # float32 sums regrouped: errors of ~1e-6 of each tensor's scale
            assert (grads[0][k] - want).abs().max() <= 2e-5 * want.abs().max(), (start, k)
        if start == 0:
            logp = outs[1][0].log_softmax(-1).gather(-1, torch.from_numpy(r.actions)[..., None])[..., 0]
            torch.testing.assert_close(logp, torch.from_numpy(r.log_probs), rtol=1e-5, atol=1e-5)
