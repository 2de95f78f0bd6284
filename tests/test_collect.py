"""The rollout collector's bookkeeping, against the real BatchedMaze."""

import numpy as np
import pytest
import torch

from evo_ued.envs import BatchedMaze
from evo_ued.levels.level import Level
from evo_ued.student import Student, collect_rollout
from evo_ued.student.collect import Refill


def _levels(n, size=6, seed=0):
    rng = np.random.default_rng(seed)
    base = Level.empty(size)
    free = [(x, y) for x in range(1, size - 1) for y in range(1, size - 1)]
    out = []
    for _ in range(n):
        i, j = rng.choice(len(free), 2, replace=False)
        out.append(Level(base.walls, free[i], free[j], int(rng.integers(4))))
    return out


def _student(seed=0):
    torch.manual_seed(seed)
    s = Student()
    with torch.no_grad():
        s.actor_out.weight.mul_(50.0)   # a less uniform policy: goals get reached, episodes vary
    return s


def _check_episode_table(r):
    T, N = r.num_steps, r.num_envs
    real_done = r.extras["terminated"] | r.extras["truncated"]
    assert r.dones[T - 1].all() and r.starts[0].all()
    np.testing.assert_array_equal(r.dones[:-1], real_done[:-1])
    np.testing.assert_array_equal(r.starts[1:], real_done[:-1])
    np.testing.assert_array_equal(r.extras["cut_at_end"], ~real_done[T - 1])
    for n in range(N):
        rows = np.flatnonzero(r.ep_env == n)
        seg_starts = np.flatnonzero(r.starts[:, n])
        np.testing.assert_array_equal(r.ep_start[rows], seg_starts)
        np.testing.assert_array_equal(r.ep_len[rows], np.diff(np.append(seg_starts, T)))
        for i in rows:
            steps, env = r.episode_steps(i)
            assert r.ep_return[i] == pytest.approx(float(r.rewards[steps, env].sum()), abs=1e-6)
            assert (r.level_idx[steps, env] == r.ep_level[i]).all()
        complete = r.ep_complete[rows]
        # Only the last episode of an env can be cut, and it is cut iff the env was still running.
        assert complete[:-1].all()
        assert complete[-1] == (not r.extras["cut_at_end"][n])
    # Rows are in order of their episode's end.
    ends = r.ep_start + r.ep_len
    assert (np.diff(ends) >= 0).all()


SHARED_TAG = 99_999


def test_bookkeeping_without_replay():
    levels = _levels(4)
    env = BatchedMaze(levels, max_steps=7)
    r = collect_rollout(env, _student(), 30, generator=torch.Generator().manual_seed(0))
    _check_episode_table(r)
    assert len(r.levels) == 4 and all(a is b for a, b in zip(r.levels, levels))
    np.testing.assert_array_equal(r.level_idx, np.broadcast_to(np.arange(4), (30, 4)))
    assert r.extras["truncated"].any() and r.extras["cut_at_end"].any()
    trunc = r.extras["truncated"]
    t_idx, n_idx = np.nonzero(trunc)
    for t, n in zip(t_idx, n_idx):      # a time-out episode is exactly max_steps long
        row = np.flatnonzero((r.ep_env == n) & (r.ep_start + r.ep_len == t + 1))[0]
        assert r.ep_len[row] == 7 and r.ep_return[row] == 0
    # The stored images are the observations the actions were taken on: replaying the actions in a
    # fresh env reproduces them.
    env2 = BatchedMaze(levels, max_steps=7)
    obs = env2.reset()
    for t in range(30):
        np.testing.assert_array_equal(obs["image"], r.images[t])
        np.testing.assert_array_equal(obs["direction"], r.directions[t])
        obs, rew, term, trunc = env2.step(r.actions[t])
        np.testing.assert_array_equal(rew, r.rewards[t])
    assert r.advantages is not None and r.returns is not None


def test_values_and_log_probs_match_the_sequence_forward():
    s = _student(1)
    env = BatchedMaze(_levels(6, seed=1), max_steps=9)
    r = collect_rollout(env, s, 40, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        logits, values = s.evaluate(torch.from_numpy(r.images), torch.from_numpy(r.directions),
                                    torch.from_numpy(r.starts))
    logp = logits.log_softmax(-1).gather(-1, torch.from_numpy(r.actions).unsqueeze(-1)).squeeze(-1)
    np.testing.assert_allclose(values.numpy(), r.values, atol=1e-5)
    np.testing.assert_allclose(logp.numpy(), r.log_probs, atol=1e-5)


def test_replay_hook_loads_a_fresh_level_per_finished_episode():
    start = _levels(3, seed=2)
    pool = _levels(200, seed=3)
    shared = pool[0]
    env = BatchedMaze(start, max_steps=5)
    calls, returned = [], []

    def on_end(idx):
        assert len(idx) > 0
        calls.append(np.array(idx))
        out = [pool[1 + len(calls) * 3 + k] for k in range(len(idx))]
        if len(calls) in (2, 3):                 # the same level under the same tag twice: one rollout level
            out[0] = shared
        returned.append(out)
        if len(calls) in (2, 3):
            return Refill(out, [SHARED_TAG] + [10_000 + len(calls) * 10 + k for k in range(1, len(out))])
        return out

    r = collect_rollout(env, _student(2), 25, on_episode_end=on_end, generator=torch.Generator().manual_seed(2))
    _check_episode_table(r)
    real_done = r.extras["terminated"] | r.extras["truncated"]
    # Called after every step with a finished episode, except the last step, with exactly those envs.
    steps = [t for t in range(24) if real_done[t].any()]
    assert len(calls) == len(steps) >= 3
    assert all(np.array_equal(c, np.flatnonzero(real_done[t])) for c, t in zip(calls, steps))
    # After an episode ends, the env plays the level the hook returned.
    for t, idx, out in zip(steps, calls, returned):
        for n, lv in zip(idx, out):
            assert r.levels[r.level_idx[t + 1, n]] is lv
    for n in range(3):
        assert r.levels[r.level_idx[-1, n]] is env.levels[n]
    # Rollout levels are the distinct tags: every untagged load is its own entry, a repeated tag one.
    assert len(set(r.level_tags.tolist())) == len(r.levels)
    assert (r.level_tags == SHARED_TAG).sum() == 1
    assert r.levels[int(np.flatnonzero(r.level_tags == SHARED_TAG)[0])] is shared
    assert len(r.levels) == 3 + sum(len(c) for c in calls) - 1
    # The same object loaded into two envs without tags: two entries.
    r2 = collect_rollout(BatchedMaze([start[0], start[0]], max_steps=5), _student(2), 6)
    assert len(r2.levels) == 2 and r2.levels[0] is r2.levels[1]


def test_bootstrap_changes_only_cut_episodes():
    levels = _levels(8, seed=4)
    s = _student(3)
    r0 = collect_rollout(BatchedMaze(levels, max_steps=30), s, 20, generator=torch.Generator().manual_seed(5))
    r1 = collect_rollout(BatchedMaze(levels, max_steps=30), s, 20, generator=torch.Generator().manual_seed(5),
                         bootstrap=True)
    np.testing.assert_array_equal(r0.actions, r1.actions)
    cut = r0.extras["cut_at_end"]
    assert cut.any()
    np.testing.assert_array_equal(r0.advantages[:, ~cut], r1.advantages[:, ~cut])
    assert np.abs(r0.advantages[-1, cut] - r1.advantages[-1, cut]).min() > 0


def test_bad_arguments():
    env = BatchedMaze(_levels(2), max_steps=5)
    with pytest.raises(ValueError, match="student expects"):
        collect_rollout(env, Student(view_size=7), 4)
    with pytest.raises(ValueError, match="num_steps"):
        collect_rollout(env, Student(), 0)
    with pytest.raises(ValueError, match="on_episode_end returned"):
        collect_rollout(env, _student(), 12, on_episode_end=lambda idx: [])
