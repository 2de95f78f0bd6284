"""The paper's MiniGrid student: 3x3 conv (16) + direction embedding + LSTM(256) + 32-unit tanh heads
(ReLU heads and JaxUED's initialisation are options, for the parity bench).

Images come as the environment gives them, uint8 ``[..., A, B, 3]`` indexed ``[view_x, view_y, c]``
(or ``[x, y, c]`` for the fully observed grid); the network divides by 10 and moves channels first,
as the original's preprocessing wrapper did.

``backend`` picks how the same function is computed: ``fast`` (the CPU default: the masked LSTM with a
hand-written backward and the fused acting path of :mod:`evo_ued.student.fast`) or ``reference``
(:mod:`evo_ued.student.reference`: ``nn.LSTM`` steps and one ``nn.LSTM`` call over a rollout's episodes,
the path a CUDA student takes).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from evo_ued.envs.batched import OBSERVATIONS, centred_view_size
from evo_ued.common.precision import native_bf16
from evo_ued.student.fast.lstm import LSTMRecord, lstm_masked, lstm_recorded
from evo_ued.student.products import Products
from evo_ued.student.sequences import lstm_episodes

BACKENDS = ("fast", "reference")
COMPUTE_PRECISIONS = ("fp32", "bf16")  # what --precision resolves to (evo_ued.common.precision)
HEAD_ACTIVATIONS = ("tanh", "relu")
INITS = ("original", "jaxued")

NUM_ACTIONS = 7
NUM_DIRECTIONS = 4
DIR_FEATURES = 5
CONV_FILTERS = 16
HEAD_HIDDEN = 32

# Above this many matrix entries the dense conv matrix costs more than the conv itself.
MAX_DENSE_CONV = 400_000

State = tuple[torch.Tensor, torch.Tensor]


def lecun_normal_(weight: torch.Tensor) -> torch.Tensor:
    """flax's default kernel initialiser in place: a normal truncated at two standard deviations whose
    variance after truncation is 1 / fan_in (fan_in over every axis but the first of torch's layout)."""
    fan_in = weight[0].numel()
    # The truncation at +-2 sigma leaves 0.8796 of the standard deviation; flax scales it back.
    std = math.sqrt(1.0 / fan_in) / 0.87962566103423978
    return nn.init.trunc_normal_(weight, std=std, a=-2 * std, b=2 * std)


def parameter_key(module: nn.Module) -> tuple:
    """Identifies a module's current parameter values: each tensor's id and version counter
    (optimizer steps and ``load_state_dict`` bump it)."""
    return tuple((id(p), p._version) for p in module.parameters())


class Student(nn.Module):
    """The MiniGrid agent of the ACCEL paper (433,953 parameters for view 5).

    ``observation="view"``: egocentric ``view_size`` x ``view_size`` view plus direction.
    ``observation="full"``: the whole ``grid_shape`` = (A, B) grid (image ``[A, B, 3]``) plus direction.
    ``observation="centred"``: the whole grid centred on the agent and turned to its heading, image
    ``[S, S, 3]`` with ``S = centred_view_size(A, B)`` (13 for the lava setting's 9 x 9), plus direction.
    """

    def __init__(self, view_size: int = 5, hidden: int = 256, observation: str = "view",
                 grid_shape: tuple[int, int] | None = None, backend: str = "fast", head_activation: str = "tanh",
                 init: str = "original", precision: str = "fp32") -> None:
        super().__init__()
        for name, value, allowed in (("backend", backend, BACKENDS), ("head_activation", head_activation,
                                     HEAD_ACTIVATIONS), ("init", init, INITS),
                                     ("precision", precision, COMPUTE_PRECISIONS)):
            if value not in allowed:
                raise ValueError(f"{name} {value!r} is not one of {', '.join(allowed)}")
        self.backend = backend
        self.precision = precision
        self._products: tuple[str, Products] | None = None
        self.head_activation = head_activation
        self.init = init
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation {observation!r} is not one of {', '.join(OBSERVATIONS)}")
        if observation == "view":
            if view_size < 3:
                raise ValueError(f"view_size {view_size} too small: the 3x3 valid conv needs view_size >= 3")
            spatial = (int(view_size), int(view_size))
        else:
            low = 3 if observation == "full" else 5
            if grid_shape is None or len(grid_shape) != 2 or min(grid_shape) < low:
                raise ValueError(f"observation={observation!r} needs grid_shape=(A, B) with both >= {low}, "
                                 f"got {grid_shape!r}")
            if observation == "full":
                spatial = (int(grid_shape[0]), int(grid_shape[1]))
            else:
                side = centred_view_size(*grid_shape)
                spatial = (side, side)
        if hidden < 1:
            raise ValueError(f"hidden {hidden} must be >= 1")
        self.observation = observation
        self.view_size = int(view_size)
        self.spatial = spatial
        self.hidden = int(hidden)
        self.conv_out = CONV_FILTERS * (spatial[0] - 2) * (spatial[1] - 2)

        self.conv = nn.Conv2d(3, CONV_FILTERS, 3)
        self.dir_embed = nn.Linear(NUM_DIRECTIONS, DIR_FEATURES)
        self.lstm = nn.LSTM(self.conv_out + DIR_FEATURES, hidden)
        self.actor_hidden = nn.Linear(hidden, HEAD_HIDDEN)
        self.actor_out = nn.Linear(HEAD_HIDDEN, NUM_ACTIONS)
        self.critic_hidden = nn.Linear(hidden, HEAD_HIDDEN)
        self.critic_out = nn.Linear(HEAD_HIDDEN, 1)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``init="original"``: the original code's (a Xavier conv, one orthogonal matrix per LSTM weight,
        the direction Linear at PyTorch's default, head gains sqrt 2 and 0.01 / 1). ``init="jaxued"``:
        JaxUED's maze network under flax's defaults (LeCun-normal conv and LSTM input kernels, an
        orthogonal recurrent kernel per gate, the direction Dense orthogonal with gain sqrt 2, head
        gains 2 and 0.01 / 1). Every bias is zero but the original's direction Linear's."""
        hidden_gain = math.sqrt(2) if self.init == "original" else 2.0
        if self.init == "original":
            nn.init.xavier_uniform_(self.conv.weight, gain=1.0)
            self.dir_embed.reset_parameters()
            for name, p in self.lstm.named_parameters():
                if name.startswith("weight"):
                    nn.init.orthogonal_(p, gain=1.0)
        else:
            lecun_normal_(self.conv.weight)
            nn.init.orthogonal_(self.dir_embed.weight, gain=math.sqrt(2))
            nn.init.zeros_(self.dir_embed.bias)
            lecun_normal_(self.lstm.weight_ih_l0)
            with torch.no_grad():
                for gate in self.lstm.weight_hh_l0.split(self.hidden, 0):
                    gate.copy_(nn.init.orthogonal_(torch.empty_like(gate)))
        nn.init.zeros_(self.conv.bias)
        for name, p in self.lstm.named_parameters():
            if name.startswith("bias"):
                nn.init.zeros_(p)
        for layer, gain in ((self.actor_hidden, hidden_gain), (self.actor_out, 0.01),
                            (self.critic_hidden, hidden_gain), (self.critic_out, 1.0)):
            nn.init.orthogonal_(layer.weight, gain=gain)
            nn.init.zeros_(layer.bias)

    # ------------------------------------------------------------------ pieces
    @property
    def image_shape(self) -> tuple[int, int, int]:
        return (*self.spatial, 3)

    @property
    def device(self) -> torch.device:
        """Where the student computes; every tensor of its hot path is made here (evo_ued.common.device)."""
        return self.conv.weight.device

    @property
    def products(self) -> Products:
        """The fast backend's matrix products in the student's precision on its current device
        (:mod:`evo_ued.student.products`): native bf16 where the device has it, else emulated."""
        where = str(self.device)
        if self._products is None or self._products[0] != where:
            self._products = (where, Products(self.precision, self.precision == "bf16" and native_bf16(self.device)))
        return self._products[1]

    def autocast(self) -> contextlib.AbstractContextManager:
        """The reference backend's bf16: ``torch.autocast`` on the student's device (cuDNN's or
        oneDNN's bf16 LSTM, conv and linear layers); nothing in fp32 (no context per acting step)."""
        if self.precision != "bf16":
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def initial_state(self, batch: int) -> State:
        z = torch.zeros(batch, self.hidden, device=self.device)
        return z, z.clone()

    def _check_image(self, image: torch.Tensor) -> None:
        if tuple(image.shape[-3:]) != self.image_shape:
            raise ValueError(f"image shape {tuple(image.shape)} does not end in {self.image_shape} "
                             f"(expected [..., {self.spatial[0]}, {self.spatial[1]}, 3])")

    @property
    def dense_conv(self) -> bool:
        """Whether the view conv runs as one dense matrix on the raw pixels (small views)."""
        return int(np.prod(self.image_shape)) * self.conv_out <= MAX_DENSE_CONV

    def dense_conv_matrix(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The conv (with the /10 input scaling) as ``x @ w + b`` on the raw pixels in the env's
        ``[x, y, c]`` byte order: ``w`` [A*B*3, conv_out], ``b`` [conv_out]; differentiable in the conv."""
        n_in = int(np.prod(self.image_shape))
        basis = torch.eye(n_in, device=self.device).reshape(n_in, *self.image_shape).permute(0, 3, 1, 2)
        w = F.conv2d(basis, self.conv.weight).flatten(1) / 10.0
        b = self.conv.bias.repeat_interleave(self.conv_out // CONV_FILTERS)
        return w, b

    def conv_features(self, image: torch.Tensor) -> torch.Tensor:
        """relu(conv) [M, conv_out], flattened channel-major, of uint8 images [M, A, B, 3]."""
        if self.dense_conv:
            # One [M, A*B*3] x [A*B*3, conv_out] product: ~2x cheaper than the small conv, forward and
            # backward (the images need no gradient).
            w, b = self.dense_conv_matrix()
            return F.relu(torch.addmm(b, image.reshape(-1, w.shape[0]).float(), w))
        x = image.reshape(-1, *self.image_shape).permute(0, 3, 1, 2).float() / 10.0
        return F.relu(self.conv(x)).flatten(1)

    def features(self, image: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
        """LSTM input [..., conv_out + 5] from uint8 images [..., A, B, 3] and directions [...]."""
        self._check_image(image)
        lead = image.shape[:-3]
        conv = self.conv_features(image)
        # A per-sample one-hot times the Linear is the Linear's column plus its bias.
        d = direction.reshape(-1).long()
        emb = self.dir_embed.weight.t()[d] + self.dir_embed.bias
        return torch.cat([conv, emb], dim=1).reshape(*lead, -1)

    def heads(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits [..., 7], value [...]) from LSTM outputs [..., hidden], in float32 in every
        precision (under 3 % of the FLOPs; the log-probabilities PPO's ratio compares stay exact)."""
        if self.precision == "bf16":
            with torch.autocast(self.device.type, enabled=False):
                return self._heads(h.float())
        return self._heads(h)

    def _heads(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        act = torch.relu if self.head_activation == "relu" else torch.tanh
        logits = self.actor_out(act(self.actor_hidden(h)))
        value = self.critic_out(act(self.critic_hidden(h))).squeeze(-1)
        return logits, value

    # ------------------------------------------------------------------ forward
    def step(self, image: torch.Tensor, direction: torch.Tensor,
             state: State) -> tuple[torch.Tensor, torch.Tensor, State]:
        """One step for a batch: (logits [N, 7], value [N], new state). The caller zeroes ``state``
        for envs that start a new episode. In bf16 the conv and the LSTM run under :meth:`autocast`;
        the state between steps stays float32."""
        with self.autocast():
            x = self.features(image, direction)
            out, (h, c) = self.lstm(x.unsqueeze(0), (state[0].unsqueeze(0), state[1].unsqueeze(0)))
        logits, value = self.heads(out[0])
        return logits, value, (h[0].float(), c[0].float())

    forward = step

    def evaluate(self, images: torch.Tensor, directions: torch.Tensor, starts: torch.Tensor | np.ndarray,
                 record: LSTMRecord | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Whole sequences, time-major: images [T, N, A, B, 3], directions/starts [T, N] ->
        (logits [T, N, 7], values [T, N]). Exact BPTT with the state zeroed at every start (and at t=0).
        ``record``: the acting pass's LSTM activations on these inputs at the current parameters,
        used instead of recomputing the recurrent forward (the caller checks that they match)."""
        if self.backend == "reference":
            with self.autocast():
                h = lstm_episodes(self.lstm, self.features(images, directions), starts)
            return self.heads(h)
        x = self.features(images, directions)
        if record is None:
            h = lstm_masked(self.lstm, x, starts, self.products)
        else:
            h = lstm_recorded(self.lstm, x, starts, record, self.products)
        return self.heads(h)
