"""The device path: one place decides the device, the student and everything of its hot path live
there, and `--device cpu --backend reference` runs the same code a CUDA run does (no numba).

Tests that need a GPU are marked ``gpu`` and skipped where torch sees none; `bench/gpu_check.sh`
runs them on a GPU machine."""

import numpy as np
import pytest
import torch

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.config import ConfigError, apply_overrides, preset_config, validate
from evo_ued.common.device import DeviceError, backend_for, resolve
from evo_ued.algorithms.loop import Loop
from evo_ued.student.sequences import episode_layout, lstm_episodes, lstm_reference

SMALL = dict(num_envs=4, num_steps=48, capacity=8, grid_size=7, max_steps=20, threads=1, act_threads=1,
             eval_interval=0, image_interval=0)
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device visible to torch")


def small(preset: str = "accel", **kw) -> Loop:
    return Loop(validate(apply_overrides(preset_config(preset), {**SMALL, **kw}, "test")))


def test_device_specs_resolve_or_fail_in_one_line():
    assert resolve("cpu") == torch.device("cpu")
    assert resolve("auto") == torch.device("cuda:0" if torch.cuda.is_available() else "cpu")
    with pytest.raises(DeviceError, match=r"^unknown device 'gpu'; allowed: auto, cpu, cuda, cuda:N$"):
        resolve("gpu")
    with pytest.raises(DeviceError, match=r"^--device cuda:7: .*available: cpu"):
        resolve("cuda:7")
    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match=r"^--device cuda: .*; available: cpu$"):
            resolve("cuda")
        with pytest.raises(ConfigError, match=r"^--device cuda: .*available: cpu$"):
            validate(apply_overrides(preset_config("accel"), {"device": "cuda"}, "test"))
    assert backend_for("auto", torch.device("cpu")) == "fast"
    assert backend_for("auto", torch.device("cuda", 0)) == "reference"
    with pytest.raises(DeviceError, match="--backend fast runs on the CPU only"):
        backend_for("fast", torch.device("cuda", 0))


def test_episode_layout_by_hand():
    starts = np.array([[1, 1], [0, 0], [1, 0], [0, 1]], dtype=bool)   # env 0: 0-1, 2-3; env 1: 0-2, 3
    seg, off, seg_env, begin = episode_layout(starts)
    np.testing.assert_array_equal(seg, [[0, 2], [0, 2], [1, 2], [1, 3]])
    np.testing.assert_array_equal(off, [[0, 0], [1, 1], [0, 2], [1, 0]])
    np.testing.assert_array_equal(seg_env, [0, 0, 1, 1])
    np.testing.assert_array_equal(begin, [0, 2, 0, 3])


def test_lstm_over_episodes_equals_the_recurrence_values_and_gradients():
    torch.manual_seed(0)
    lstm = torch.nn.LSTM(7, 11)
    x = torch.randn(40, 6, 7, requires_grad=True)
    starts = np.random.default_rng(1).random((40, 6)) < 0.12
    starts[:, 0] = False   # one env plays a single 40-step episode
    a = lstm_episodes(lstm, x, starts)
    b = lstm_reference(x, torch.as_tensor(starts), lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0,
                       lstm.bias_hh_l0)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    wrt = [x, *lstm.parameters()]
    for ga, gb in zip(torch.autograd.grad(a.square().sum(), wrt), torch.autograd.grad(b.square().sum(), wrt)):
        torch.testing.assert_close(ga, gb, rtol=1e-5, atol=1e-5)


def _devices_of(loop: Loop) -> set[torch.device]:
    found = {p.device for p in loop.student.parameters()} | {b.device for b in loop.student.buffers()}
    for state in loop.optimizer.state.values():
        found |= {v.device for v in state.values() if isinstance(v, torch.Tensor) and v.dim() > 0}
    return found


def _train(loop: Loop, updates: int) -> None:
    while loop.updates < updates:
        loop.cycle()


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda", marks=[pytest.mark.gpu, needs_cuda])])
def test_a_run_lives_on_its_device_and_trains(device):
    loop = small("dr", device=device, backend="reference")
    assert loop.student.backend == "reference" and loop.student.device.type == device
    before = [p.detach().cpu().clone() for p in loop.student.parameters()]
    _train(loop, 2)
    assert _devices_of(loop) == {loop.student.device}
    assert any(not torch.equal(a, p.detach().cpu()) for a, p in zip(before, loop.student.parameters()))
    # The rollout's arrays stay on the host for the env and the fitness functions.
    rollout, _ = loop.play([loop.individual() for _ in range(4)])
    assert isinstance(rollout.values, np.ndarray) and np.isfinite(rollout.values).all()


def test_the_reference_backend_acts_with_the_fast_backends_draws():
    # Same seed, same uniforms: the two backends pick the same actions on the same levels.
    fast, ref = small("dr", seed=2, backend="fast"), small("dr", seed=2, backend="reference")
    ref.student.load_state_dict(fast.student.state_dict())
    a, _ = fast.play([fast.individual() for _ in range(4)])
    b, _ = ref.play([ref.individual() for _ in range(4)])
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_allclose(a.values, b.values, atol=1e-5)


def _roundtrip(src: str, dst: str, tmp_path) -> None:
    a = small("accel", seed=5, device=src, backend="reference")
    _train(a, 2)
    path = ckpt.save({"loop": a.state_dict()}, tmp_path / "ckpt.pt")
    b = small("accel", seed=99, device=dst, backend="reference")
    b.load_state_dict(ckpt.load(path)["loop"])
    assert _devices_of(b) == {b.student.device}
    for p, q in zip(a.student.parameters(), b.student.parameters()):
        torch.testing.assert_close(p.detach().cpu(), q.detach().cpu(), rtol=0, atol=0)
    _train(b, 3)   # and it trains on where it landed


def test_a_checkpoint_loads_onto_the_configured_device(tmp_path):
    _roundtrip("cpu", "cpu", tmp_path)


@pytest.mark.gpu
@needs_cuda
@pytest.mark.parametrize("src,dst", [("cuda", "cpu"), ("cpu", "cuda")])
def test_a_checkpoint_moves_between_cuda_and_cpu(src, dst, tmp_path):
    _roundtrip(src, dst, tmp_path)


@pytest.mark.gpu
@needs_cuda
def test_cuda_and_cpu_runs_agree_statistically():
    # Not bit for bit (cuDNN and CPU kernels round differently); the same levels and env draws, so the
    # first update's losses agree closely and the first rollout's actions are the same.
    cpu, gpu = small("dr", seed=4, device="cpu", backend="reference"), small("dr", seed=4, device="cuda")
    a, b = cpu.cycle().metrics, gpu.cycle().metrics
    assert a["levels/new/walls"] == b["levels/new/walls"]
    for k in ("student/value_loss", "student/entropy"):
        assert a[k] == pytest.approx(b[k], rel=1e-3, abs=1e-4)


@pytest.mark.parametrize("device,preset", [
    ("cpu", "minimax"),  # the feed-forward adversary: the same device code at a sixteenth of PAIRED's size
    pytest.param("cuda", "paired", marks=[pytest.mark.gpu, needs_cuda]),
    pytest.param("cuda", "minimax", marks=[pytest.mark.gpu, needs_cuda])])
def test_the_adversary_lives_on_the_runs_device_and_builds_the_same_levels(device, preset):
    # The adversary computes on the run's device; actions are drawn on the host from the run's
    # generator, so the seed builds the same first batch on every device.
    from evo_ued.algorithms.paired import PairedLoop

    cfg = dict(SMALL, device=device, backend="reference", adversary_blocks=10, updates=1)
    loops = [PairedLoop(validate(apply_overrides(preset_config(preset), {**cfg, "device": d}, "test")))
             for d in ("cpu", device)]
    assert {p.device.type for p in loops[1].adversary.parameters()} == {device}
    stats = [loop.cycle().metrics for loop in loops]
    assert {p.device.type for p in loops[1].adversary.parameters()} == {device}
    assert loops[0].last_levels == loops[1].last_levels
    assert stats[0]["adversary/reward"] == pytest.approx(stats[1]["adversary/reward"], abs=1e-3)
