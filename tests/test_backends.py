"""The reference backend (readable) and the fast backend (the default) compute the same student."""

import numpy as np
import pytest
import torch

from evo_ued.config import apply_overrides, preset_config
from evo_ued.envs import BatchedMaze
from evo_ued.levels.generators import dr
from evo_ued.algorithms.loop import Loop
from evo_ued.student import LeanActor, ReferenceActor, Student, actor_for, collect_rollout


def _pair(**kw):
    torch.manual_seed(0)
    fast = Student(**kw)
    ref = Student(**kw, backend="reference")
    ref.load_state_dict(fast.state_dict())
    return fast, ref


def test_backend_is_checked_and_picks_the_acting_path():
    fast, ref = _pair()
    assert isinstance(actor_for(fast), LeanActor) and isinstance(actor_for(ref), ReferenceActor)
    with pytest.raises(ValueError, match="backend 'slow' is not one of fast, reference"):
        Student(backend="slow")


def test_reference_acting_draws_what_the_fast_path_draws():
    fast, ref = _pair()
    rng = np.random.default_rng(0)
    image = torch.from_numpy(rng.integers(0, 11, (64, 5, 5, 3), dtype=np.uint8))
    direction = torch.from_numpy(rng.integers(0, 4, 64))
    state = fast.initial_state(64)
    a1, lp1, v1, (h1, _) = LeanActor(fast).act(image, direction, state, torch.Generator().manual_seed(1))
    a2, lp2, v2, (h2, _) = ReferenceActor(ref).act(image, direction, state, torch.Generator().manual_seed(1))
    assert torch.equal(a1, a2)
    torch.testing.assert_close(lp1, lp2, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(v1, v2, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(h1, h2, atol=1e-5, rtol=1e-4)


def test_reference_sequence_pass_gives_the_fast_outputs_and_gradients():
    fast, ref = _pair()
    rng = np.random.default_rng(2)
    levels = [dr(rng, 9) for _ in range(6)]
    r = collect_rollout(BatchedMaze(levels, max_steps=15), fast, 40, generator=torch.Generator().manual_seed(3))
    assert r.starts[1:].sum() > 3   # episodes restart inside the rollout
    out = []
    for s in (fast, ref):
        s.zero_grad(set_to_none=True)
        logits, values = s.evaluate(torch.from_numpy(r.images), torch.from_numpy(r.directions), r.starts)
        (logits.square().sum() + values.square().sum()).backward()
        out.append((logits.detach(), values.detach(), [p.grad.clone() for p in s.parameters()]))
    (l1, v1, g1), (l2, v2, g2) = out
    torch.testing.assert_close(l2, l1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(v2, v1, atol=1e-5, rtol=1e-4)
    for a, b in zip(g2, g1):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-3)


def test_a_run_on_the_reference_backend_trains_like_the_fast_one():
    small = dict(num_envs=4, num_steps=48, capacity=8, grid_size=7, max_steps=20, threads=1, act_threads=1,
                 eval_interval=0, image_interval=0)
    runs = {}
    for backend in ("fast", "reference"):
        loop = Loop(apply_overrides(preset_config("dr"), {**small, "backend": backend}, "test"))
        runs[backend] = [loop.cycle().metrics for _ in range(3)]
    for f, r in zip(runs["fast"], runs["reference"]):
        # Same seed, same uniforms: the same actions, so the same episodes; PPO agrees to round-off.
        assert f["student/new_return"] == pytest.approx(r["student/new_return"], abs=1e-6)
        for k in ("student/policy_loss", "student/value_loss", "student/entropy"):
            assert f[k] == pytest.approx(r[k], rel=1e-3, abs=1e-5), k
