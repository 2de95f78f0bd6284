"""Stop-gradient rollouts of the student in a :class:`evo_ued.envs.BatchedMaze`."""

from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import numpy as np
import torch

from evo_ued.envs.rollout import Rollout, compute_gae
from evo_ued.levels.level import Level
from evo_ued.student.fast.actor import LeanActor
from evo_ued.student.fast.lstm import LSTMRecord
from evo_ued.student.network import Student, parameter_key
from evo_ued.student.reference import ReferenceActor


class Refill(NamedTuple):
    """What an episode-end hook may return instead of bare levels: the levels and a tag for each."""

    levels: Sequence[Level]
    tags: Sequence[int]


EpisodeEndHook = Callable[[np.ndarray], "Sequence[Level] | Refill | None"]


def actor_for(student: Student) -> LeanActor | ReferenceActor:
    """The acting path of the student's backend."""
    return ReferenceActor(student) if student.backend == "reference" else lean_actor(student)


def lean_actor(student: Student) -> LeanActor:
    """The student's cached :class:`LeanActor`, rebuilt when any parameter changed since the last
    call (optimizer steps and ``load_state_dict`` bump the tensors' version counters)."""
    cached = getattr(student, "_lean_actor_cache", None)
    if cached is None or cached[0] != parameter_key(student):
        actor = LeanActor(student)
        # The key is read after the rebuild: refresh itself must not count as a change.
        object.__setattr__(student, "_lean_actor_cache", (parameter_key(student), actor))
        return actor
    return cached[1]


def collect_rollout(env, student: Student, num_steps: int = 256, on_episode_end: EpisodeEndHook | None = None,
                    generator: torch.Generator | None = None, bootstrap: bool = False,
                    gamma: float = 0.995, lam: float = 0.95, record: LSTMRecord | None = None) -> Rollout:
    """Play ``num_steps`` steps in every env of ``env`` (a ``BatchedMaze``), no gradient anywhere.

    ``env.reset()`` starts fresh episodes from a zero LSTM state; the state is zeroed for an env whose
    episode ended. After each step (except the last) ``on_episode_end(env_indices)`` may return one
    level per finished env, loaded with ``env.set_levels`` (a replay level per finished episode).
    The last step is a forced ``done``; episodes running then are cut (``ep_complete`` False,
    ``extras['cut_at_end']``). GAE(gamma, lam) is filled in; the cut is terminal unless
    ``bootstrap``, which values the state after the last step for the cut envs. ``record``
    (``LSTMRecord.empty(num_steps, num_envs, student.hidden)``, ~60 MB for 32 x 256) receives the
    acting pass's LSTM activations, for a PPO update that follows at the same parameters
    (``ppo_update(..., record=record)``).
    """
    if num_steps < 1:
        raise ValueError(f"num_steps {num_steps} must be >= 1")
    actor = actor_for(student)
    if student.backend == "reference":
        record = None  # the reference backend recomputes the recurrent forward in PPO
    T, N = int(num_steps), int(env.num_envs)

    # Rollout levels are the distinct env tags, in order of first play.
    levels: list[Level] = []
    tags: list[int] = []
    local: dict[int, int] = {}

    def index_of(env_i: int) -> int:
        tag = int(env.tags[env_i])
        k = local.get(tag)
        if k is None:
            k = local[tag] = len(levels)
            levels.append(env.levels[env_i])
            tags.append(tag)
        return k

    obs = env.reset()
    image_shape = tuple(obs["image"].shape[1:])
    if image_shape != student.image_shape:
        raise ValueError(f"env images are {image_shape} but the student expects {student.image_shape}")
    images = np.empty((T, N, *image_shape), dtype=np.uint8)
    directions = np.empty((T, N), dtype=np.int64)
    actions = np.empty((T, N), dtype=np.int64)
    log_probs = np.empty((T, N), dtype=np.float32)
    values = np.empty((T, N), dtype=np.float32)
    rewards = np.empty((T, N), dtype=np.float32)
    terminated = np.empty((T, N), dtype=bool)
    truncated = np.empty((T, N), dtype=bool)
    starts = np.zeros((T, N), dtype=bool)
    level_idx = np.empty((T, N), dtype=np.int64)

    cur_level = np.array([index_of(i) for i in range(N)], dtype=np.int64)
    ep_begin = np.zeros(N, dtype=np.int64)
    ep_ret = np.zeros(N, dtype=np.float64)
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    lstm_record = record
    if lstm_record is not None:
        if tuple(lstm_record.h.shape) != (T, N, student.hidden):
            raise ValueError(f"record is {tuple(lstm_record.h.shape)[:2]} steps x envs; this rollout is {T} x {N}")
        lstm_record.key = parameter_key(student)
    h, c = student.initial_state(N)
    starts[0] = True
    with torch.no_grad():
        for t in range(T):
            images[t] = obs["image"]
            directions[t] = obs["direction"]
            level_idx[t] = cur_level
            a, lp, v, (h, c) = actor.act(torch.from_numpy(images[t]), torch.from_numpy(directions[t]), (h, c),
                                         generator, None if lstm_record is None else lstm_record.step(t))
            actions[t] = a.numpy()
            log_probs[t] = lp.numpy()
            values[t] = v.numpy()
            obs, r, term, trunc = env.step(actions[t])
            rewards[t] = r
            terminated[t] = term
            truncated[t] = trunc
            ep_ret += r
            done = terminated[t] | truncated[t]
            if not done.any():
                continue
            fin = np.flatnonzero(done)
            rows.append((fin, ep_begin[fin], t + 1 - ep_begin[fin], cur_level[fin], ep_ret[fin],
                         np.ones(len(fin), dtype=bool)))
            ep_begin[fin] = t + 1
            ep_ret[fin] = 0.0
            if t + 1 < T:
                starts[t + 1, fin] = True
                idx = torch.from_numpy(fin)
                # Copies: the state may be the record's views, which must keep the step's outputs.
                h, c = h.clone(), c.clone()
                h[idx] = 0.0
                c[idx] = 0.0
                if on_episode_end is not None:
                    new = on_episode_end(fin)
                    if new is not None:
                        new_levels, new_tags = (list(new.levels), new.tags) if isinstance(new, Refill) else (list(new), None)
                        if len(new_levels) != len(fin):
                            raise ValueError(f"on_episode_end returned {len(new_levels)} levels for {len(fin)} "
                                             "finished envs")
                        obs = env.set_levels(fin, new_levels, new_tags)
                        cur_level[fin] = [index_of(i) for i in fin.tolist()]

        cut = ep_begin < T
        fin = np.flatnonzero(cut)
        if len(fin):
            rows.append((fin, ep_begin[fin], T - ep_begin[fin], cur_level[fin], ep_ret[fin],
                         np.zeros(len(fin), dtype=bool)))
        boot = None
        if bootstrap:
            _, v_next, _ = actor.forward(torch.from_numpy(np.ascontiguousarray(obs["image"])),
                                         torch.from_numpy(np.asarray(obs["direction"], dtype=np.int64)), (h, c))
            boot = np.where(cut, v_next.cpu().numpy(), 0.0).astype(np.float32)

    dones = terminated | truncated
    dones[T - 1] = True
    cols = [np.concatenate([r[k] for r in rows]) for k in range(6)]
    rollout = Rollout(
        images=images, directions=directions, actions=actions, log_probs=log_probs, values=values,
        rewards=rewards, dones=dones, starts=starts, level_idx=level_idx, levels=levels,
        level_tags=np.array(tags, dtype=np.int64),
        ep_env=cols[0].astype(np.int64), ep_start=cols[1].astype(np.int64), ep_len=cols[2].astype(np.int64),
        ep_level=cols[3].astype(np.int64), ep_return=cols[4].astype(np.float32), ep_complete=cols[5],
        extras={"cut_at_end": cut, "terminated": terminated, "truncated": truncated},
    )
    return compute_gae(rollout, gamma, lam, bootstrap=boot)
