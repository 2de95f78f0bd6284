"""User plugins (``module:function`` operators, generators, fitness, selection, parents) checked at every call.

Unchecked, a user function with a wrong signature, a wrong return value or an invalid level would fail
deep inside training with a traceback that does not name it. The loop wraps each user plugin so that
any such problem is a one-line :class:`PluginError` naming the plugin; :func:`evo_ued.experiments.preflight.dry_run`
calls them all on a small level and rollout before training starts. Built-in functions are tested and
not wrapped (they run in the hot path).
"""

from __future__ import annotations

import functools
from typing import Callable

import numpy as np

from evo_ued.levels.level import Level, LevelError


class PluginError(ValueError):
    """A plugin broke its contract; one line naming the plugin and what it must do instead."""


class NonFiniteScores(PluginError, FloatingPointError):
    """A fitness returned NaN or +inf: bad input in the dry run (a ValueError), a stopped run during
    training (a FloatingPointError, as the other non-finite values)."""


class PluginInterrupt(KeyboardInterrupt):
    """A plugin raised SystemExit: the run ends as interrupted (its last checkpoint kept, a non-zero
    exit, one line naming the plugin), not as a clean exit 0 with no word."""


def is_user_plugin(spec: object) -> bool:
    return isinstance(spec, str) and ":" in spec


def _call(kind: str, name: str, fn: Callable, *args, **kw):
    try:
        return fn(*args, **kw)
    except PluginError:
        raise
    except SystemExit as exc:
        raise PluginInterrupt(f"{kind} {name!r} raised SystemExit({exc.code!r})") from None
    except Exception as exc:  # noqa: BLE001 - any failure inside user code is reported naming it
        msg = (str(exc).strip().splitlines() or [""])[0][:200]
        raise PluginError(f"{kind} {name!r} raised {type(exc).__name__}: {msg}") from exc


def _check_level(kind: str, name: str, level: Level, what: str) -> None:
    try:
        level.validate()
    except LevelError as exc:
        raise PluginError(f"{kind} {name!r} {what} an invalid level: {exc}") from None


def checked_operator(fn: Callable, name: str) -> Callable:
    """``fn`` with DEAP's operator contract enforced: edits the individual in place, returns
    ``(individual,)``, leaves a valid level of the same size."""

    @functools.wraps(fn)
    def op(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
        shape = individual.walls.shape
        out = _call("operator", name, fn, individual, rng, **kw)
        if not (isinstance(out, tuple) and len(out) == 1 and out[0] is individual):
            raise PluginError(f"operator {name!r} returned {_describe(out)}; it must edit the individual in place "
                              "and return the 1-tuple (individual,)")
        if individual.walls.shape != shape or individual.lava.shape != shape:
            raise PluginError(f"operator {name!r} changed the level's size; operators keep it")
        _check_level("operator", name, individual, "left")
        return out

    return op


def checked_generator(fn: Callable, name: str) -> Callable:
    """``fn`` returning a valid :class:`Level` of the requested size, or a one-line error naming it."""

    @functools.wraps(fn)
    def gen(rng: np.random.Generator, size: int, **kw) -> Level:
        level = _call("generator", name, fn, rng, size=size, **kw)
        if not isinstance(level, Level):
            raise PluginError(f"generator {name!r} returned {_describe(level)}; it must return an evo_ued.Level")
        _check_level("generator", name, level, "returned")
        if level.size != (size, size):
            raise PluginError(f"generator {name!r} returned a {level.width}x{level.height} level; "
                              f"--grid-size asks for {size}x{size}")
        return level

    return gen


def checked_fitness(fn: Callable, name: str) -> Callable:
    """``fn`` whose exceptions name it; the loop checks the scores' shape and values."""

    @functools.wraps(fn)
    def fitness(rollout, ctx):
        return _call("fitness", name, fn, rollout, ctx)

    return fitness


def _check_picks(kind: str, name: str, out: object, k: int, allowed: list, where: str) -> list:
    if not isinstance(out, (list, tuple)):
        raise PluginError(f"{kind} {name!r} returned {_describe(out)}; it must return a list of {k} individuals")
    if len(out) != k:
        raise PluginError(f"{kind} {name!r} returned {len(out)} individuals; it must return a list of {k}")
    ids = {id(x) for x in allowed}
    if any(id(x) not in ids for x in out):
        raise PluginError(f"{kind} {name!r} returned an individual that is not {where}; return references to them")
    return list(out)


def checked_selection(fn: Callable, name: str) -> Callable:
    """``fn(population, k, rng)`` returning ``k`` stored individuals, or a one-line error naming it."""

    @functools.wraps(fn)
    def select(population, k: int, rng: np.random.Generator) -> list:
        out = _call("selection", name, fn, population, k, rng)
        picks = _check_picks("selection", name, out, k, list(population.members), "in the population")
        for ind in picks:  # a stored level no longer under its own key was edited by the plugin
            try:
                slot = population.slot_of(ind)
            except Exception:  # noqa: BLE001 - edited so far that it has no key any more
                slot = None
            if slot is None or population[slot] is not ind:
                raise PluginError(f"selection {name!r} changed a stored level; a selection picks levels, it must "
                                  "not edit them (copy one to change it)")
        return picks

    return select


def checked_parents(fn: Callable, name: str) -> Callable:
    """``fn(played, scores, rollout, k)`` returning ``k`` of the played individuals."""

    @functools.wraps(fn)
    def parents(played, scores, rollout, k: int) -> list:
        before = [ind.key() for ind in played]
        out = _call("parents", name, fn, played, scores, rollout, k)
        if any(_key_or_none(ind) != key for ind, key in zip(played, before)):
            raise PluginError(f"parents {name!r} changed a replayed level; a parent choice picks levels, it must "
                              "not edit them (the editor makes the children)")
        return _check_picks("parents", name, out, k, played, "among the replayed levels")

    return parents


def _key_or_none(ind: Level) -> bytes | None:
    try:
        return ind.key()
    except Exception:  # noqa: BLE001 - a level broken so far that it has no key was changed too
        return None


def check_scores(scores: object, n: int, name: str, updates: int) -> np.ndarray:
    """A fitness result as float64 ``[n]``: PluginError for a wrong type or shape or complex numbers
    (whose imaginary part numpy would drop), NonFiniteScores for NaN or +inf (-inf is the only
    allowed 'no score')."""
    if np.iscomplexobj(scores) or (isinstance(scores, (list, tuple)) and any(isinstance(v, complex) for v in scores)):
        raise PluginError(f"fitness {name!r} returned complex scores; it must return one real float per played "
                          f"level ({n},)")
    try:
        arr = np.asarray(scores, dtype=np.float64)
    except (TypeError, ValueError):
        raise PluginError(f"fitness {name!r} returned {_describe(scores)}; it must return one float per "
                          f"played level ({n},)") from None
    if arr.shape != (n,):
        raise PluginError(f"fitness {name!r} returned shape {arr.shape}; expected one score per played level ({n},)")
    if np.isnan(arr).any() or np.isposinf(arr).any():
        raise NonFiniteScores(f"fitness {name!r} returned NaN or +inf at update {updates} "
                                 "(-inf is the only allowed 'no score')")
    return arr


def _describe(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:60]}" if len(text) <= 60 else type(value).__name__
