"""A run's parameters as MLflow accepts them: flattened dotted keys, checked names, bounded values."""

from __future__ import annotations

import dataclasses
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

# MLflow's own per-request limits (mlflow/utils/validation.py); exceeding them makes log_batch raise.
MAX_PARAMS_PER_BATCH = 100


MAX_METRICS_PER_BATCH = 1000


MAX_PARAM_VALUE_LENGTH = 6000


MAX_KEY_LENGTH = 250


_KEY_RE = re.compile(r"^[A-Za-z0-9_\-./ :]+$")


IMAGE_KEY_RE = re.compile(r"^[A-Za-z0-9_\-./ ]+$")


def flatten_params(params: Mapping[str, Any] | Any, prefix: str = "") -> dict[str, str]:
    """Flatten a nested dict (or dataclass) to `{"ppo.lr": "0.0003", ...}` with string values.

    Flat lists/tuples of scalars become comma-separated ("add,remove,move_goal").
    """
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        params = dataclasses.asdict(params)
    if not isinstance(params, Mapping):
        raise ValueError(f"params must be a dict or dataclass, got {type(params).__name__}")
    out: dict[str, str] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            value = dataclasses.asdict(value)
        if isinstance(value, Mapping):
            out.update(flatten_params(value, prefix=f"{name}."))
        else:
            out[name] = _param_str(value)
    return out


def _param_str(value: Any) -> str:
    if isinstance(value, (list, tuple)) and all(
        isinstance(v, (str, int, float, bool)) or v is None for v in value
    ):
        return ",".join(str(v) for v in value)
    if isinstance(value, Path):
        return value.as_posix()
    return str(value)


def check_key(kind: str, key: str) -> None:
    if not key or len(key) > MAX_KEY_LENGTH or not _KEY_RE.match(key):
        raise ValueError(
            f"invalid {kind} name {key!r}: use 1-{MAX_KEY_LENGTH} of letters, digits, "
            "'_', '-', '.', '/', ' ', ':'"
        )


def truncate_param(key: str, value: str, warn: bool = True) -> str:
    if len(value) <= MAX_PARAM_VALUE_LENGTH:
        return value
    if warn:
        warnings.warn(
            f"param {key!r} is {len(value)} chars; truncated to MLflow's {MAX_PARAM_VALUE_LENGTH}",
            stacklevel=3,
        )
    return value[:MAX_PARAM_VALUE_LENGTH]
