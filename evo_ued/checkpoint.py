"""Checkpoints: everything needed to continue a run exactly, written atomically, loaded safely.

A checkpoint holds the student and optimiser state, the whole population (levels, scores, staleness,
max returns, lineage), every RNG state (numpy, torch, Python ``random``), the counters, the resolved
config and the MLflow run id. Files are written to a temporary name and renamed, so a torn write never
replaces a good checkpoint; they are loaded with ``torch.load(weights_only=True)``, so a checkpoint
from elsewhere cannot execute code. numpy arrays travel as tensors (the safe loader refuses numpy).
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .errors import CheckpointError  # re-exported; defined torch-free for the CLI

FORMAT_VERSION = 1
_ND = "__ndarray__"


def pack(obj: Any) -> Any:
    """numpy arrays -> tagged tensors, recursively (dicts, lists, tuples)."""
    if isinstance(obj, np.ndarray):
        return {_ND: torch.from_numpy(np.ascontiguousarray(obj)).clone(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(pack(v) for v in obj)
    return obj


def unpack(obj: Any) -> Any:
    if isinstance(obj, dict):
        if _ND in obj:
            return obj[_ND].numpy().astype(obj["dtype"], copy=False)
        return {k: unpack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(unpack(v) for v in obj)
    return obj


def _rng_state_to_safe(state: Any) -> Any:
    # Python's big ints (numpy's PCG64 state) pickle fine; tuples of ints are kept as lists.
    if isinstance(state, tuple):
        return ["__tuple__", *[_rng_state_to_safe(s) for s in state]]
    if isinstance(state, dict):
        return {k: _rng_state_to_safe(v) for k, v in state.items()}
    return state


def _rng_state_from_safe(state: Any) -> Any:
    if isinstance(state, list) and state and state[0] == "__tuple__":
        return tuple(_rng_state_from_safe(s) for s in state[1:])
    if isinstance(state, dict):
        return {k: _rng_state_from_safe(v) for k, v in state.items()}
    return state


def capture_rng(np_rng: np.random.Generator, torch_gen: torch.Generator) -> dict[str, Any]:
    return {
        "numpy": _rng_state_to_safe(np_rng.bit_generator.state),
        "python": _rng_state_to_safe(random.getstate()),
        "torch_global": torch.get_rng_state(),
        "torch_gen": torch_gen.get_state(),
    }


def restore_rng(state: dict[str, Any], np_rng: np.random.Generator, torch_gen: torch.Generator) -> None:
    np_rng.bit_generator.state = _rng_state_from_safe(state["numpy"])
    random.setstate(_rng_state_from_safe(state["python"]))
    torch.set_rng_state(state["torch_global"])
    torch_gen.set_state(state["torch_gen"])


def save(payload: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write ``payload`` atomically to ``path`` (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            torch.save({"format": FORMAT_VERSION, **pack(payload)}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CheckpointError(f"cannot write checkpoint {path}: {exc.strerror or exc}; the previous checkpoint is kept") from None
    return path


def load(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # the safe unpickler raises several types on foreign or torn files
        raise CheckpointError(f"{path} is not a readable evo-ued checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION:
        raise CheckpointError(f"{path} is not an evo-ued checkpoint of format {FORMAT_VERSION}")
    return unpack(data)


def rotate(folder: Path, keep: int) -> None:
    """Keep the ``keep`` newest ``ckpt-*.pt`` files in ``folder``."""
    files = sorted(folder.glob("ckpt-*.pt"), key=lambda p: int(p.stem.split("-")[1]))
    for old in files[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)


def latest(folder: Path) -> Path | None:
    files = sorted(folder.glob("ckpt-*.pt"), key=lambda p: int(p.stem.split("-")[1]))
    return files[-1] if files else None
