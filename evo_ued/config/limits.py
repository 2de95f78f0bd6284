"""The stated range of every float setting and the memory a request needs, checked before any work.

A value inside its type but outside any sensible range (``--ppo.lr 1e300``) otherwise fails late, after
the run exists; a count whose product allocates more than the machine has (``--num-envs 4096
--num-steps 100000``, ``eval --episodes 99999999999``) ends in the allocator's message, or never.
Torch-free and independent of :class:`evo_ued.config.RunConfig` (which imports this module).
"""

from __future__ import annotations

import math
import os

# (low, high, low included, high included). Upper bounds are far beyond any setting in the literature:
# they catch typos (1e300 for 1e-3), not choices.
Range = tuple[float, float, bool, bool]
FLOAT_RANGES: dict[str, Range] = {
    "replay_prob": (0.0, 1.0, True, True),
    "min_fill": (0.0, 1.0, True, True),
    "staleness_coef": (0.0, 1.0, True, True),
    "rank_temperature": (0.0, 1000.0, False, True),
}
# PPOConfig's, by its own names (`--ppo.NAME`). A zero clip, epsilon or gradient-norm cap divides by
# zero or freezes training in the first update; a negative loss weight rewards the loss.
PPO_FLOAT_RANGES: dict[str, Range] = {
    "gamma": (0.0, 1.0, False, True),
    "gae_lambda": (0.0, 1.0, True, True),
    "clip": (0.0, 100.0, False, True),
    "value_clip": (0.0, 1e6, False, True),
    "value_coef": (0.0, 1e6, True, True),
    "entropy_coef": (0.0, 1e6, True, True),
    "lr": (0.0, 1.0, False, True),
    "adam_eps": (0.0, 1.0, False, True),
    "max_grad_norm": (0.0, 1e9, False, True),
}


def range_text(r: Range) -> str:
    """``in [0, 1]`` for a unit range, else ``> 0 and <= 1e+06``."""
    lo, hi, lo_in, hi_in = r
    if hi <= 1:
        return f"in {'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"
    return f"{'>=' if lo_in else '>'} {lo:g} and {'<=' if hi_in else '<'} {hi:g}"


def float_problem(key: str, value: float, table: dict[str, Range] = FLOAT_RANGES) -> str | None:
    """Why ``value`` is not allowed for the float setting ``key`` of ``table`` (one line), or None."""
    r = table.get(key)
    if not math.isfinite(value):
        return f"'{key}' must be a finite number{' ' + range_text(r) if r else ''}, got {value}"
    if r is None:
        return None
    lo, hi, lo_in, hi_in = r
    if value < lo or (value == lo and not lo_in) or value > hi or (value == hi and not hi_in):
        return f"'{key}' must be {range_text(r)}, got {value:g}"
    return None


def physical_memory() -> int | None:
    """Bytes of RAM of this machine, or None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def human_bytes(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:,.0f} {unit}" if unit == "bytes" else f"{n:,.1f} {unit}"
        n /= 1000
    return f"{n:,.1f} PB"  # pragma: no cover - the loop returns


# Per env step of a training rollout and its PPO update: the LSTM's gates and states (6 x hidden floats)
# kept for the backward pass and their gradients, the conv features likewise, the stored step itself.
LSTM_HIDDEN = 256
CONV_CHANNELS = 16


def rollout_bytes(num_envs: int, num_steps: int, view_cells: int) -> int:
    """Memory one training rollout and its PPO update need, ``view_cells`` the observed grid's cells."""
    per_step = 2 * 4 * (6 * LSTM_HIDDEN + CONV_CHANNELS * view_cells) + 3 * view_cells + 64
    return num_envs * num_steps * per_step


def episodes_bytes(episodes: int, level_cells: int) -> int:
    """Memory ``episodes`` evaluation episodes played at once need on levels of ``level_cells`` cells:
    each level's arrays (the level, the env's copy), its observation and its student state."""
    return episodes * (6 * level_cells + 2 * 4 * 2 * LSTM_HIDDEN + 2048)


def memory_problem(need: int, what: str, fix: str) -> str | None:
    """Why a request of ``need`` bytes cannot run here (more than this machine's RAM), or None."""
    have = physical_memory()
    if have is None or need <= have:
        return None
    return f"{what} would need about {human_bytes(need)} of memory; this machine has {human_bytes(have)}; {fix}"


def count_problem(flag: str, value: int, low: int, high: int) -> str | None:
    """Why the integer ``value`` of ``flag`` is outside ``[low, high]``, or None."""
    if isinstance(value, bool) or not isinstance(value, int):
        return f"{flag} must be an integer, got {value!r}"
    if not low <= value <= high:
        return f"{flag} must be in [{low:,}, {high:,}], got {value:,}"
    return None
