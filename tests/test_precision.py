"""``--precision``: bf16 matrix products with float32 accumulation, float32 everywhere else.

The bf16 path runs on every CPU: where bf16 is not native the products are emulated (bf16 operands
held in float32), and the first test holds the emulation to torch's own bf16 kernel.
"""

import numpy as np
import pytest
import torch

from evo_ued.common.errors import CheckpointError
from evo_ued.algorithms.loop import Loop
from evo_ued.common import precision as P
from evo_ued.config import ConfigError, apply_overrides, preset_config, validate
from evo_ued.experiments.preflight import resume_precision
from evo_ued.levels.level import Level
from evo_ued.envs import BatchedMaze
from evo_ued.student import LSTMRecord, PPOConfig, Student, collect_rollout, lstm_masked, lstm_reference, ppo_update
from evo_ued.student.ppo import make_optimizer
from evo_ued.student.products import Products, linear

CPU = torch.device("cpu")
EMULATED, NATIVE = Products("bf16", native=False), Products("bf16", native=True)


def _bf16(t: torch.Tensor) -> torch.Tensor:
    return t.to(torch.bfloat16).float()


def test_emulated_products_are_torchs_bf16_kernel():
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(32, 149, generator=g), torch.randn(149, 96, generator=g)
    bias = torch.randn(96, generator=g)
    emu = EMULATED.mm(EMULATED.cast(a), EMULATED.cast(b))
    nat = NATIVE.mm(NATIVE.cast(a), NATIVE.cast(b))
    assert emu.dtype == nat.dtype == torch.float32
    # Both round the float32 sum of exact bf16 products once: at most one bf16 step apart (sum order).
    assert torch.allclose(emu, nat, rtol=2 ** -7, atol=1e-6)
    assert torch.equal(emu, _bf16(emu))                    # the result is a bf16 value
    assert torch.allclose(EMULATED.addmm(bias, EMULATED.cast(a), EMULATED.cast(b)), emu + bias)
    exact = a @ b
    err = float((emu - exact).abs().max() / exact.abs().max())
    assert 1e-4 < err < 2e-2                               # bf16 is applied, at bf16's size


def test_linear_gradients_are_bf16_products_of_the_same_operands():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(40, 30, generator=g, requires_grad=True)
    w = torch.randn(20, 30, generator=g, requires_grad=True)
    b = torch.randn(20, generator=g, requires_grad=True)
    dy = torch.randn(40, 20, generator=g)
    linear(x, w, b, EMULATED).backward(dy)
    # By hand: every product of rounded operands, rounded.
    assert torch.allclose(x.grad, _bf16(_bf16(dy) @ _bf16(w.detach())), rtol=2 ** -7, atol=1e-6)
    assert torch.allclose(w.grad, _bf16(_bf16(dy).t() @ _bf16(x.detach())), rtol=2 ** -7, atol=1e-6)
    assert torch.allclose(b.grad, dy.sum(0))               # a sum, not a product: float32
    out = linear(x, w, b, Products("fp32"))
    assert torch.equal(out, torch.addmm(b, x, w.t()))      # fp32 is the plain product


def test_bf16_masked_lstm_follows_the_definition_at_bf16_accuracy():
    torch.manual_seed(0)
    T, N, I = 48, 5, 149
    student = Student()
    lstm = student.lstm
    x = torch.randn(T, N, I, requires_grad=True)
    starts = np.random.default_rng(0).random((T, N)) < 0.1
    ref = lstm_reference(x, torch.from_numpy(starts), lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0,
                         lstm.bias_hh_l0)
    (g_ref,) = torch.autograd.grad(ref.square().sum(), lstm.weight_hh_l0)
    out = lstm_masked(lstm, x, starts, EMULATED)
    (g_bf,) = torch.autograd.grad(out.square().sum(), lstm.weight_hh_l0)
    err = float((out - ref).detach().abs().max())
    assert 1e-5 < err < 3e-2
    assert float((g_bf - g_ref).norm() / g_ref.norm()) < 3e-2
    assert out.dtype == g_bf.dtype == torch.float32


def _rollout(student: Student, record: LSTMRecord | None, seed: int = 0):
    rng = np.random.default_rng(seed)
    levels = []
    for _ in range(8):
        free = [(x, y) for x in range(1, 5) for y in range(1, 5)]
        i, j = rng.choice(len(free), 2, replace=False)
        levels.append(Level(Level.empty(6).walls, free[i], free[j], int(rng.integers(4))))
    env = BatchedMaze(levels, max_steps=20)
    return collect_rollout(env, student, 40, generator=torch.Generator().manual_seed(seed), record=record)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_the_first_epoch_ratio_is_one(precision):
    """PPO's first step takes acting's recurrent forward (the record) and float32 heads: the policy it
    differentiates is the one that acted, in bf16 as in fp32."""
    torch.manual_seed(0)
    s = Student(precision=precision)
    record = LSTMRecord.empty(40, 8, s.hidden)
    r = _rollout(s, record)
    with torch.no_grad():
        logits, values = s.evaluate(torch.from_numpy(r.images), torch.from_numpy(r.directions), r.starts, record)
    logp = logits.log_softmax(-1).gather(-1, torch.from_numpy(r.actions).unsqueeze(-1)).squeeze(-1)
    assert float((logp - torch.from_numpy(r.log_probs)).abs().max()) < 1e-5
    assert float((values - torch.from_numpy(r.values)).abs().max()) < 1e-5
    cfg = PPOConfig(epochs=1)
    opt = make_optimizer(s, cfg)
    stats = ppo_update(s, opt, r, cfg, record=record)
    assert stats["approx_kl"] == pytest.approx(0.0, abs=1e-6)
    assert stats["clip_frac"] == 0.0
    # Master weights, Adam's moments and the LSTM activations stay float32.
    assert all(p.dtype == torch.float32 for p in s.parameters())
    assert all(v.dtype == torch.float32 for st in opt.state.values() for v in st.values() if v.dim())
    assert all(t.dtype == torch.float32 for t in (record.gates, record.c, record.h))


def test_bf16_acting_differs_from_fp32_at_bf16_size():
    torch.manual_seed(0)
    s32 = Student()
    s16 = Student(precision="bf16")
    s16.load_state_dict(s32.state_dict())
    r32, r16 = _rollout(s32, None), _rollout(s16, None)
    first = np.s_[0]                                   # same observations before the actions can differ
    v32, v16 = r32.values[first], r16.values[first]
    assert 1e-6 < float(np.abs(v32 - v16).max()) < 1e-2


def _tiny(precision: str, **extra):
    cfg = apply_overrides(preset_config("dr"), dict(
        precision=precision, num_envs=4, num_steps=16, capacity=16, updates=3, seed=3, threads=1, act_threads=1,
        eval_interval=0, **extra), "test")
    return validate(cfg)


def _metrics(cfg, cycles: int = 3) -> list[str]:
    """Each cycle's metrics but the timings, as text (so that NaN equals NaN)."""
    loop = Loop(cfg)
    return [repr({k: v for k, v in loop.cycle().metrics.items() if not k.startswith("perf/")})
            for _ in range(cycles)]


def test_a_bf16_run_is_reproducible_from_its_seed_and_differs_from_fp32():
    a, b = _metrics(_tiny("bf16")), _metrics(_tiny("bf16"))
    assert a == b
    fp = _metrics(_tiny("fp32"))
    assert any("'student/policy_loss'" in m for m in a), "the tiny run never trained"
    assert a != fp


def test_auto_is_bf16_only_where_the_cpu_multiplies_bf16(monkeypatch):
    monkeypatch.setattr(P.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(P, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    assert P.resolve("auto", CPU) == "fp32"
    assert P.resolve("bf16", CPU) == "bf16" and P.resolve("fp32", CPU) == "fp32"
    assert "emulated" in P.describe("bf16", CPU)
    for flag in ("avx512_bf16", "amx_bf16"):
        monkeypatch.setattr(P, "cpu_flags", lambda flag=flag: frozenset({"avx2", flag}))
        assert P.resolve("auto", CPU) == "bf16"
        assert P.describe("bf16", CPU) == "bf16"
    monkeypatch.setattr(P.platform, "machine", lambda: "aarch64")
    monkeypatch.setattr(P, "cpu_flags", lambda: frozenset({"asimd", "bf16"}))
    assert P.resolve("auto", CPU) == "bf16"
    with pytest.raises(P.PrecisionError, match=r"^unknown precision 'fp16'; allowed: fp32, bf16, auto$"):
        P.resolve("fp16", CPU)


def test_the_flag_is_validated_and_the_reference_cpu_path_needs_native_bf16(monkeypatch):
    with pytest.raises(ConfigError, match=r"^unknown precision 'half'; allowed: fp32, bf16, auto$"):
        validate(apply_overrides(preset_config("accel"), {"precision": "half"}, "test"))
    monkeypatch.setattr(P, "native_bf16", lambda device: False)
    with pytest.raises(ConfigError, match=r"^--precision bf16 with --backend reference needs a CPU with native bf16"):
        validate(apply_overrides(preset_config("accel"), {"precision": "bf16", "backend": "reference",
                                                          "device": "cpu"}, "test"))
    validate(apply_overrides(preset_config("accel"), {"precision": "bf16", "device": "cpu"}, "test"))


def test_a_resume_in_another_precision_must_be_asked_for(monkeypatch):
    monkeypatch.setattr(P, "native_bf16", lambda device: False)
    saved = _tiny("auto", device="cpu")
    state = {"run_id": "abc", "precision": "bf16"}       # trained where auto was bf16
    with pytest.raises(CheckpointError, match=r"^run abc trained in bf16, but --precision auto is fp32 on this "
                                              r"machine; resume with an explicit --precision bf16 or --precision fp32$"):
        resume_precision(saved, saved, state)
    assert resume_precision(_tiny("fp32", device="cpu"), saved, state) == (
        "resuming run abc in fp32: it trained in bf16 until this checkpoint")
    assert resume_precision(_tiny("bf16", device="cpu"), saved, state) is None
    # A checkpoint from before --precision existed trained in fp32.
    assert resume_precision(_tiny("fp32", device="cpu"), _tiny("fp32", device="cpu"), {"run_id": "x"}) is None


needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device visible to torch")


@needs_cuda
def test_cuda_bf16_autocast_follows_fp32():
    torch.manual_seed(0)
    s32 = Student(backend="reference").cuda()
    s16 = Student(backend="reference", precision="bf16").cuda()
    s16.load_state_dict(s32.state_dict())
    T, N = 32, 8
    img = torch.randint(0, 11, (T, N, 5, 5, 3), dtype=torch.uint8, device="cuda")
    d = torch.randint(0, 4, (T, N), device="cuda")
    starts = np.zeros((T, N), dtype=bool)
    l32, v32 = s32.evaluate(img, d, starts)
    l16, v16 = s16.evaluate(img, d, starts)
    assert l16.dtype == v16.dtype == torch.float32
    assert 1e-6 < float((v32 - v16).abs().max()) < 5e-2
