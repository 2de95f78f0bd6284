"""Where the student computes: the one place a run's torch device is decided.

Every tensor of the hot path is made on the student's device or from tensors already there
(:attr:`evo_ued.student.Student.device`); the environment, the rollout arrays and the fitness stay
numpy on the host. The fast backend's kernels are numba CPU code, so a CUDA student computes with the
reference backend (``nn.LSTM`` steps for acting, cuDNN over the episodes of a rollout for PPO).
"""

from __future__ import annotations

import re

DEVICE_SPEC = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


class DeviceError(ValueError):
    """A device that this machine does not have; the message is one line naming what it has."""


def available() -> list[str]:
    """The devices a run can use here: ``cpu`` and one ``cuda:N`` per visible GPU."""
    import torch

    return ["cpu"] + [f"cuda:{i}" for i in range(torch.cuda.device_count())] if torch.cuda.is_available() else ["cpu"]


def check_spec(spec: str) -> None:
    """A syntax check that imports nothing (config validation runs before torch is needed)."""
    if not isinstance(spec, str) or not DEVICE_SPEC.match(spec):
        raise DeviceError(f"unknown device {spec!r}; allowed: auto, cpu, cuda, cuda:N")


def resolve(spec: str):
    """``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N`` as a ``torch.device``;
    DeviceError when this machine has no such device."""
    import torch

    check_spec(spec)
    if spec == "auto":
        return torch.device("cuda:0" if torch.cuda.is_available() else "cpu")
    if spec == "cpu":
        return torch.device("cpu")
    have = available()
    index = int(spec.split(":")[1]) if ":" in spec else 0
    if not torch.cuda.is_available():
        why = "this torch build has no CUDA" if torch.version.cuda is None else "no CUDA GPU is visible"
        raise DeviceError(f"--device {spec}: {why} (torch {torch.__version__}); available: {', '.join(have)}")
    if index >= torch.cuda.device_count():
        raise DeviceError(f"--device {spec}: this machine has {torch.cuda.device_count()} CUDA device(s); "
                          f"available: {', '.join(have)}")
    return torch.device(f"cuda:{index}")


def backend_for(backend: str, device) -> str:
    """The student backend a config's ``backend`` means on ``device``: ``auto`` is the fast backend on
    the CPU and the reference backend elsewhere; the fast backend exists only on the CPU."""
    if backend == "auto":
        return "fast" if device.type == "cpu" else "reference"
    if backend == "fast" and device.type != "cpu":
        raise DeviceError(f"--backend fast runs on the CPU only (numba kernels), not on {device}; "
                          "use --backend reference or auto")
    return backend
