"""The generational loop: which cycles train, how updates count, editing lineage, reproducibility,
exact continuation from a checkpoint."""

import numpy as np
import pytest
import torch

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.config import apply_overrides, preset_config
from evo_ued.algorithms.loop import Loop

SMALL = dict(num_envs=4, num_steps=48, capacity=8, grid_size=7, max_steps=20, threads=1, act_threads=1,
             eval_interval=0, image_interval=0)


def small(preset: str, **kw) -> Loop:
    return Loop(apply_overrides(preset_config(preset), {**SMALL, **kw}, "test"))


def run_cycles(loop: Loop, n: int) -> list:
    return [loop.cycle() for _ in range(n)]


@pytest.mark.parametrize("preset", ["accel", "plr-robust", "plr", "dr"])
def test_each_algorithm_runs_and_counts_updates(preset):
    loop = small(preset)
    before = [p.detach().clone() for p in loop.student.parameters()]
    stats = []
    for _ in range(10):
        u0 = loop.updates
        st = loop.cycle()
        # Exactly one gradient update on a training cycle, none otherwise.
        assert loop.updates - u0 == int(st.trained)
        stats.append(st)
    kinds = [s.kind for s in stats]
    trained = [s.trained for s in stats]
    if preset == "dr":
        assert kinds == ["new"] * 10 and all(trained)
    elif preset == "plr":
        assert all(trained)  # new and replay cycles both train
    else:  # accel, plr-robust: only replay cycles train
        assert trained == [k == "replay" for k in kinds]
    # No replay before the population is min_fill (half) full: the first cycle fills 4 of 8.
    assert kinds[0] == "new"
    if preset != "dr":
        assert "replay" in kinds
    changed = any(not torch.equal(a, b) for a, b in zip(before, loop.student.parameters()))
    assert changed == (loop.updates > 0)
    assert loop.env_steps == loop.cfg.num_envs * loop.cfg.num_steps * (
        len(kinds) + (sum(k == "replay" for k in kinds) if preset == "accel" else 0))
    assert 0 < len(loop.population) <= 8
    assert len(loop.logbook) == 10
    # The levels the student trained on, whatever the method: replayed, or new (DR, PLR's new cycles).
    for st in stats:
        m = st.metrics
        if not st.trained:
            assert not any(k.startswith("levels/train/") for k in m)
            continue
        chapter = "replay" if st.kind == "replay" else "new"
        for k in ("walls", "shortest_path", "solvable"):
            np.testing.assert_equal(m[f"levels/train/{k}"], m[f"levels/{chapter}/{k}"])  # NaN: none solvable


def test_dr_progress_shows_the_walls_of_its_generated_levels():
    from evo_ued.experiments.status import Status
    from evo_ued.tracking.uiview import CURVES, TABLE_COLUMNS

    loop = small("dr", grid_size=15, num_envs=16, num_steps=16, max_steps=250)
    m = loop.cycle().metrics
    generated = np.mean([lv.num_walls() for lv in loop.env.levels])  # the 16 levels it just trained on
    assert m["levels/train/walls"] == pytest.approx(generated) and 10 < generated < 45
    status = Status(total=1, initial=0, mode="lines", every=0)
    status.update(1, m)
    assert f"walls {generated:.1f}" in status.line()
    assert "levels/train/walls" in CURVES and ("metrics", "levels/train/walls") in TABLE_COLUMNS


def test_accel_children_lineage_and_parents():
    loop = small("accel", capacity=8)
    seen_edit = False
    for _ in range(12):
        st = loop.cycle()
        if st.kind == "replay":
            seen_edit = True
            assert "levels/edited/walls" in st.metrics
    assert seen_edit
    pop = loop.population
    inds = [pop.individuals[s] for s in pop.filled_slots()]
    uids = {ind.uid for ind in inds}
    assert len(uids) == len(inds)
    children = [ind for ind in inds if ind.parent is not None]
    assert children, "no edited level entered the population"
    for c in children:
        assert c.generation >= 1 and c.parent < c.uid
        assert not c.walls[c.agent[1], c.agent[0]] and not c.walls[c.goal[1], c.goal[0]]


def test_easy_parents_are_highest_return_minus_score():
    loop = small("accel")
    run_cycles(loop, 2)
    batch = loop.toolbox.select(loop.population, loop.cfg.num_envs)
    rollout, owners = loop.play(batch, loop.replay_refill())
    scores = np.linspace(0.1, 0.9, len(owners))
    ret = rollout.level_returns()
    parents = loop.toolbox.select_parents(owners, scores, rollout, loop.cfg.num_envs)
    ok = np.isfinite(ret)
    expect = sorted(np.flatnonzero(ok), key=lambda i: -(ret[i] - scores[i]))[:4]
    assert len(parents) == loop.cfg.num_envs
    assert [id(p) for p in parents[:len(expect)]] == [id(owners[i]) for i in expect]
    # Tiled to the batch.
    assert all(parents[i] is parents[i % len(expect)] for i in range(len(parents)))


def test_original_parents_are_lowest_return_minus_l1():
    loop = small("accel", parents="original")
    run_cycles(loop, 2)
    batch = loop.toolbox.select(loop.population, loop.cfg.num_envs)
    rollout, owners = loop.play(batch, loop.replay_refill())
    parents = loop.toolbox.select_parents(owners, np.zeros(len(owners)), rollout, loop.cfg.num_envs)
    # By hand: per complete episode, mean |advantage| over its steps; per level, the mean of those.
    per_level = {}
    for row in rollout.complete_episodes():
        t, env = rollout.episode_steps(row)
        per_level.setdefault(int(rollout.ep_level[row]), []).append(
            (np.abs(rollout.advantages[t, env]).mean(), rollout.ep_return[row]))
    key = {i: np.mean([r for _, r in v]) - min(np.mean([a for a, _ in v]), 1.0) for i, v in per_level.items()}
    expect = sorted(key, key=lambda i: (key[i], i))[:4]
    assert [id(p) for p in parents[:len(expect)]] == [id(owners[i]) for i in expect]
    assert all(parents[i] is parents[i % len(expect)] for i in range(len(parents)))


def _metric_trace(loop: Loop, n: int) -> list:
    out = []
    for _ in range(n):
        m = loop.cycle().metrics
        out.append({k: v for k, v in m.items() if not k.startswith("perf/")})
    return out


def _same(a: list, b: list) -> bool:
    return all(x.keys() == y.keys() and all((np.isnan(x[k]) and np.isnan(y[k])) or x[k] == y[k] for k in x)
               for x, y in zip(a, b))


def test_same_seed_same_metrics_bit_for_bit():
    a = _metric_trace(small("accel", seed=3), 6)
    b = _metric_trace(small("accel", seed=3), 6)
    c = _metric_trace(small("accel", seed=4), 6)
    assert _same(a, b)
    assert not _same(a, c)


def test_resume_from_checkpoint_continues_exactly(tmp_path):
    ref = small("accel", seed=5)
    run_cycles(ref, 4)
    path = ckpt.save({"loop": ref.state_dict()}, tmp_path / "ckpt-x.pt")
    tail_ref = _metric_trace(ref, 5)

    resumed = small("accel", seed=999)  # a different seed: everything must come from the checkpoint
    resumed.load_state_dict(ckpt.load(path)["loop"])
    tail = _metric_trace(resumed, 5)
    assert _same(tail_ref, tail)
    for p, q in zip(ref.student.parameters(), resumed.student.parameters()):
        assert torch.equal(p, q)
    assert np.array_equal(ref.population.scores, resumed.population.scores)
    assert [i.key() if i is not None else None for i in ref.population.individuals] == \
           [i.key() if i is not None else None for i in resumed.population.individuals]


def test_nonfinite_loss_stops_with_clear_error():
    loop = small("dr")
    with torch.no_grad():
        loop.student.actor_out.bias.fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="non-finite PPO"):
        loop.cycle()


def _replay_rollout(refill: str):
    loop = small("accel", replay_refill=refill)
    run_cycles(loop, 2)
    batch = loop.toolbox.select(loop.population, loop.cfg.num_envs)
    return loop, batch, *loop.play(batch, loop.replay_refill())


def test_replay_refill_same_replays_each_level_for_the_whole_rollout():
    # The horizon (20 steps) is shorter than the rollout (48): every env finishes episodes mid-rollout.
    loop, batch, rollout, played = _replay_rollout("same")
    n = loop.cfg.num_envs
    assert len(rollout.levels) == n and played == batch
    np.testing.assert_array_equal(rollout.level_idx, np.broadcast_to(np.arange(n), rollout.level_idx.shape))
    assert all((rollout.ep_env == e).sum() >= 2 for e in range(n))
    # With draw, each finished episode brings a fresh replay level into its env.
    loop, batch, rollout, played = _replay_rollout("draw")
    finished_mid = int(rollout.ep_complete.sum())
    assert len(rollout.levels) == n + finished_mid and played[:n] == batch
    assert all(len(set(rollout.level_idx[:, e].tolist())) >= 2 for e in range(n))


def _new_rollout(refill: str):
    loop = small("dr", new_refill=refill)
    batch = [loop.individual() for _ in range(loop.cfg.num_envs)]
    return loop, batch, *loop.play(batch, loop.new_refill())


def test_new_refill_draw_gives_every_episode_a_fresh_generator_level():
    # JaxUED's DR: each finished episode brings a new level from the generator into its env.
    loop, batch, rollout, played = _new_rollout("draw")
    n = loop.cfg.num_envs
    finished_mid = int(rollout.ep_complete.sum())
    assert finished_mid > 0 and len(rollout.levels) == n + finished_mid and played[:n] == batch
    fresh = played[n:]
    assert all(lv.parent is None for lv in fresh)
    assert len({lv.uid for lv in played}) == len(played)  # each a new individual
    # Every episode is played on its own level, once.
    assert sorted(rollout.ep_level.tolist()) == list(range(len(played)))
    # The default replays each new level until the rollout ends, and edited children never refill.
    loop, batch, rollout, played = _new_rollout("same")
    assert len(rollout.levels) == n and played == batch
    assert all((rollout.ep_env == e).sum() >= 2 for e in range(n))
    loop = small("dr", new_refill="draw")
    rollout, played = loop.play([loop.individual() for _ in range(n)])
    assert len(rollout.levels) == n


def test_jaxued_dr_draws_a_level_per_episode_and_the_paper_presets_do_not():
    assert preset_config("jaxued-dr").new_refill == "draw"
    assert {preset_config(p).new_refill for p in ("dr", "accel", "plr", "plr-robust", "jaxued-accel")} == {"same"}


@pytest.mark.parametrize("refill", ["same", "draw"])
def test_start_direction_keep_plays_each_level_facing_its_own_direction(refill):
    loop = small("accel", replay_refill=refill, start_direction="keep")
    run_cycles(loop, 2)
    batch = loop.toolbox.select(loop.population, loop.cfg.num_envs)
    rollout, played = loop.play(batch, loop.replay_refill())
    starts = [(int(e), int(t)) for e, t in zip(rollout.ep_env, rollout.ep_start)]
    # Every episode, first or refilled, starts facing its level's own direction.
    for (e, t), lv in zip(starts, rollout.ep_level):
        assert rollout.directions[t, e] == played[int(lv)].agent_dir
    assert len(starts) > loop.cfg.num_envs  # episodes after the first were checked too


def test_start_direction_redraw_draws_at_each_load():
    # The default: over 16 loads the level's own direction cannot survive every draw (4^-16).
    loop = small("accel")
    run_cycles(loop, 2)
    level = loop.population.members[0]
    assert {loop._play_copy(level).agent_dir for _ in range(16)} != {level.agent_dir}


def test_published_parents_are_env_zeros_first_level():
    loop = small("accel", parents="published")
    _, batch, rollout, played = _replay_rollout("draw")
    parents = loop.toolbox.select_parents(played, np.linspace(0, 1, len(played)), rollout, 6)
    assert parents == [played[0]] * 6 and played[0] is batch[0]


def test_per_level_yardsticks_by_hand():
    from evo_ued.evolution.records import level_record
    _, _, rollout, played = _replay_rollout("same")
    rec = level_record(rollout, played, np.zeros(len(played)))
    won = {int(lv) for lv, ok, ret in zip(rollout.ep_level, rollout.ep_complete, rollout.ep_return) if ok and ret > 0}
    first = [bool(ok and ret > 0) for s, ok, ret in zip(rollout.ep_start, rollout.ep_complete, rollout.ep_return)
             if s == 0]
    assert len(first) == rollout.num_envs
    assert rec["levels_solved"] == len(won) / len(played)
    assert rec["first_solved"] == np.mean(first)
    assert 0 < rec["levels_solved"] < 1  # the small student solves some levels, not all


def test_progress_leaves_the_warm_up_out_of_the_rate_and_shows_it(monkeypatch):
    """A scripted clock: 300 s of warm-up without an update, then 10 s per update. The rate, and so the
    ETA, is the 10 s; the line shows the warm-up's levels and cycles until the first update."""
    import io

    from evo_ued.experiments import status as S

    now = [1000.0]
    monkeypatch.setattr(S.time, "perf_counter", lambda: now[0])
    out = io.StringIO()
    st = S.Status(total=100, initial=0, mode="lines", every=0, stream=out, warmup=2000)
    for cycle in range(1, 31):       # warm-up: 30 cycles of new levels, 10 s each
        now[0] += 10.0
        st.update(0, {"population/size": 40.0 * cycle, "loop/cycles": float(cycle)})
    assert "warm-up: 1200/2000 levels, 30 cycles" in st.line() and "ETA" not in st.line()
    for u in range(1, 4):            # then one update every 10 s
        now[0] += 10.0
        st.update(u, {"population/size": 2000.0, "loop/cycles": 30.0 + u})
    assert st.seconds_per_update() == pytest.approx(10.0)
    assert "10.00 s/update" in st.line() and "ETA 16m10s" in st.line() and "warm-up" not in st.line()
    resumed = S.Status(total=100, initial=50, mode="lines", every=0, stream=out, warmup=2000)
    assert resumed.warmup_text() is None   # a resumed run's population is already full


def test_the_summary_gives_the_true_reason_for_no_held_out_score():
    from evo_ued.experiments.status import summary

    never = summary("r1", "FINISHED", 3, 10.0, None, None, "sqlite:///x.db", "1", eval_interval=0)
    assert "not measured (--eval-interval 0)" in never
    early = summary("r1", "FINISHED", 3, 10.0, None, None, "sqlite:///x.db", "1", eval_interval=250)
    assert "not measured (--eval-interval 250: the run stopped at update 3, before the first evaluation)" in early
