"""The student network: size, initialisation, input layout, and the lean act path's exactness."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from evo_ued.student import LeanActor, Student
from evo_ued.student.collect import lean_actor


def _inputs(n, shape, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.randint(0, 11, (n, *shape, 3), dtype=torch.uint8, generator=g)
    d = torch.randint(0, 4, (n,), generator=g)
    st = (torch.randn(n, 256, generator=g), torch.randn(n, 256, generator=g))
    return img, d, st


def test_parameter_count_matches_paper():
    assert sum(p.numel() for p in Student().parameters()) == 433_953
    # View 7: the conv output grows to 16*5*5 = 400 features, the LSTM input to 405.
    s7 = Student(view_size=7)
    assert s7.lstm.input_size == 405
    assert sum(p.numel() for p in s7.parameters()) == 433_953 + 4 * 256 * (405 - 149)


def test_initialisation_gains():
    torch.manual_seed(1)
    s = Student()
    # Conv: Xavier-uniform, gain 1 (fan_in 27, fan_out 144), bias 0.
    bound = math.sqrt(6.0 / (27 + 144))
    assert s.conv.weight.abs().max() <= bound and s.conv.weight.abs().max() > 0.9 * bound
    assert torch.all(s.conv.bias == 0)
    # LSTM: each whole weight matrix orthogonal with gain 1 (tall: W^T W = I); biases zero.
    for w in (s.lstm.weight_ih_l0, s.lstm.weight_hh_l0):
        torch.testing.assert_close(w.t() @ w, torch.eye(w.shape[1]), atol=1e-5, rtol=0)
    assert torch.all(s.lstm.bias_ih_l0 == 0) and torch.all(s.lstm.bias_hh_l0 == 0)
    # Heads (wide: W W^T = gain^2 I).
    for layer, gain in ((s.actor_hidden, math.sqrt(2)), (s.actor_out, 0.01), (s.critic_hidden, math.sqrt(2)),
                        (s.critic_out, 1.0)):
        w = layer.weight
        torch.testing.assert_close(w @ w.t(), gain ** 2 * torch.eye(w.shape[0]), atol=1e-5, rtol=0)
        assert torch.all(layer.bias == 0)
    # Direction Linear keeps PyTorch's default: uniform within 1/sqrt(fan_in) = 0.5.
    assert s.dir_embed.weight.abs().max() <= 0.5 and s.dir_embed.bias.abs().max() <= 0.5
    assert s.dir_embed.bias.abs().max() > 0


def test_jaxued_initialisation():
    torch.manual_seed(1)
    s = Student(init="jaxued")
    # LeCun normal (flax's default kernel init): truncated at 2 sigma, variance 1/fan_in after truncation.
    for w, fan_in in ((s.conv.weight, 27), (s.lstm.weight_ih_l0, 149)):
        sigma = 1 / math.sqrt(fan_in) / 0.87962566103423978
        assert w.abs().max() <= 2 * sigma
        assert abs(w.std().item() * math.sqrt(fan_in) - 1.0) < 0.05
    # The recurrent kernel is orthogonal gate by gate ([H, H] blocks), not as one [4H, H] matrix.
    blocks = s.lstm.weight_hh_l0.split(256, 0)
    for w in blocks:
        torch.testing.assert_close(w @ w.t(), torch.eye(256), atol=1e-5, rtol=0)
    assert (blocks[0].t() @ blocks[1]).abs().max() > 0.1
    assert all(torch.all(p == 0) for n, p in s.named_parameters() if n.endswith("bias") or "bias_" in n)
    # The direction Dense: orthogonal with gain sqrt 2 ([5, 4] is tall: W^T W = 2 I); heads gain 2.
    torch.testing.assert_close(s.dir_embed.weight.t() @ s.dir_embed.weight, 2 * torch.eye(4), atol=1e-5, rtol=0)
    for layer, gain in ((s.actor_hidden, 2.0), (s.actor_out, 0.01), (s.critic_hidden, 2.0), (s.critic_out, 1.0)):
        torch.testing.assert_close(layer.weight @ layer.weight.t(), gain ** 2 * torch.eye(layer.weight.shape[0]),
                                   atol=1e-5, rtol=0)


def test_relu_heads_are_relu():
    torch.manual_seed(3)
    s = Student(head_activation="relu")
    h = torch.randn(6, 256)
    logits, value = s.heads(h)
    torch.testing.assert_close(logits, s.actor_out(torch.relu(s.actor_hidden(h))))
    torch.testing.assert_close(value, s.critic_out(torch.relu(s.critic_hidden(h))).squeeze(-1))
    assert not torch.allclose(logits, Student.heads(Student(), h)[0])


def test_image_layout_is_channels_first_view_x_view_y():
    s = Student()
    with torch.no_grad():
        s.conv.weight.zero_()
        s.conv.bias.zero_()
        # Filter 0 reads channel 1 at kernel offset (i=0, j=1): out[0, a, b] = x[1, a, b + 1].
        s.conv.weight[0, 1, 0, 1] = 1.0
    img = torch.randint(0, 11, (2, 5, 5, 3), dtype=torch.uint8)
    feats = s.features(img, torch.tensor([0, 3]))
    conv = feats[:, :144].view(2, 16, 3, 3)
    expected = img[:, :, :, 1].float()[:, 0:3, 1:4] / 10.0     # [n, view_x, view_y]
    torch.testing.assert_close(conv[:, 0], expected)


def test_direction_is_a_per_sample_one_hot():
    s = Student()
    img = torch.zeros(4, 5, 5, 3, dtype=torch.uint8)
    d = torch.tensor([0, 1, 2, 3])
    emb = s.features(img, d)[:, 144:]
    one_hot = torch.nn.functional.one_hot(d, 4).float()
    torch.testing.assert_close(emb, s.dir_embed(one_hot))
    # Each row depends only on its own direction (not on the batch's other rows).
    torch.testing.assert_close(s.features(img[:1], d[3:4])[:, 144:], emb[3:4])


@pytest.mark.parametrize("kwargs,shape", [({"view_size": 5}, (5, 5)), ({"view_size": 7}, (7, 7)),
                                          ({"observation": "full", "grid_shape": (9, 7)}, (9, 7)),
                                          ({"observation": "full", "grid_shape": (15, 15)}, (15, 15)),
                                          ({"observation": "centred", "grid_shape": (9, 9)}, (13, 13)),
                                          ({"view_size": 5, "head_activation": "relu"}, (5, 5))])
def test_lean_actor_equals_module(kwargs, shape):
    torch.manual_seed(2)
    s = Student(**kwargs)
    with torch.no_grad():   # non-zero biases so every folded term is exercised
        for p in s.parameters():
            if p.dim() == 1:
                p.normal_(0, 0.1)
    img, d, st = _inputs(32, shape)
    with torch.no_grad():
        l1, v1, (h1, c1) = s.step(img, d, st)
    l2, v2, (h2, c2) = LeanActor(s)(img, d, st)
    for a, b in ((l1, l2), (v1, v2), (h1, h2), (c1, c2)):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_lean_actor_refresh_follows_weight_changes():
    s = Student()
    img, d, st = _inputs(8, (5, 5))
    actor = lean_actor(s)
    assert lean_actor(s) is actor               # cached while weights are unchanged
    with torch.no_grad():
        s.lstm.weight_hh_l0.mul_(1.5)
        s.critic_out.bias.fill_(0.3)
    actor2 = lean_actor(s)
    assert actor2 is not actor                  # rebuilt after an in-place change
    with torch.no_grad():
        l1, v1, _ = s.step(img, d, st)
    l2, v2, _ = actor2(img, d, st)
    torch.testing.assert_close(l1, l2, atol=1e-5, rtol=0)
    torch.testing.assert_close(v1, v2, atol=1e-5, rtol=0)
    # The stale actor no longer matches: the test can fail.
    assert (actor(img, d, st)[1] - v1).abs().max() > 0.1


def test_act_samples_from_the_softmax():
    s = Student()
    with torch.no_grad():
        s.actor_out.weight.mul_(100.0)          # make the policy far from uniform
    actor = LeanActor(s)
    img, d, st = _inputs(1, (5, 5))
    img, d = img.expand(20000, 5, 5, 3).contiguous(), d.expand(20000).contiguous()
    st = (st[0].expand(20000, 256).contiguous(), st[1].expand(20000, 256).contiguous())
    g = torch.Generator().manual_seed(3)
    a, logp, v, _ = actor.act(img, d, st, generator=g)
    logits, _, _ = actor(img[:1], d[:1], (st[0][:1], st[1][:1]))
    p = logits.softmax(1)[0].numpy().astype(np.float64)
    freq = np.bincount(a.numpy(), minlength=7) / 20000
    assert np.abs(freq - p).max() < 4 * np.sqrt(p.max() * (1 - p.max()) / 20000) + 1e-3
    torch.testing.assert_close(logp, logits.log_softmax(1)[0][a])
    # Same generator seed, same actions.
    a2, *_ = actor.act(img, d, st, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, a2)



def test_gumbel_kernel_hand_cases():
    from evo_ued.student.fast.act_kernels import sample_actions

    logits = np.array([[0.0, np.log(3.0), 50.0], [1.0, 1.0, 1.0]], dtype=np.float32)
    # Row 0: u = 0 scores -inf (never drawn, whatever its logit); among the rest, -log(-log u) decides.
    u = np.array([[np.exp(-1.0), np.exp(-1.0), 0.0], [0.5, 0.9, 0.1]], dtype=np.float32)
    actions, logp = np.empty(2, dtype=np.int64), np.empty(2, dtype=np.float32)
    sample_actions(logits, u, actions, logp)
    assert actions.tolist() == [1, 1]
    lse = np.log(1.0 + 3.0 + np.exp(50.0))
    np.testing.assert_allclose(logp, [np.log(3.0) - lse, -np.log(3.0)], rtol=1e-6)

def test_bad_inputs_raise_clear_errors():
    for kw in ({"head_activation": "gelu"}, {"init": "kaiming"}, {"backend": "jax"}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            Student(**kw)
    with pytest.raises(ValueError, match="observation"):
        Student(observation="pixels")
    with pytest.raises(ValueError, match="grid_shape"):
        Student(observation="full")
    with pytest.raises(ValueError, match=r"observation='centred' needs grid_shape=\(A, B\) with both >= 5"):
        Student(observation="centred", grid_shape=(4, 9))
    with pytest.raises(ValueError, match="view_size"):
        Student(view_size=2)
    s = Student()
    with pytest.raises(ValueError, match="image shape"):
        s.features(torch.zeros(2, 7, 7, 3, dtype=torch.uint8), torch.zeros(2, dtype=torch.long))


@pytest.mark.parametrize("kwargs,shape", [({"view_size": 5}, (5, 5)),
                                          ({"observation": "full", "grid_shape": (9, 7)}, (9, 7))])
def test_dense_conv_features_equal_the_conv(kwargs, shape):
    # Small views run the conv as one matrix on the raw pixels; it must be the module's conv on
    # channels-first images / 10, values and gradients.
    torch.manual_seed(6)
    s = Student(**kwargs)
    assert s.dense_conv
    with torch.no_grad():
        s.conv.bias.normal_(0, 0.1)
    img, d, _ = _inputs(64, shape)
    ref = F.relu(s.conv(img.permute(0, 3, 1, 2).float() / 10.0)).flatten(1)
    got = s.features(img, d)[:, :s.conv_out]
    torch.testing.assert_close(got, ref, atol=1e-6, rtol=1e-5)
    g_ref = torch.autograd.grad(ref.square().sum(), (s.conv.weight, s.conv.bias))
    g_got = torch.autograd.grad(got.square().sum(), (s.conv.weight, s.conv.bias))
    for a, b in zip(g_got, g_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    assert not Student(observation="centred", grid_shape=(9, 9)).dense_conv
