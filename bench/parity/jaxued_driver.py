"""Run one of JaxUED's maze examples (``maze_plr.py`` or ``maze_dr.py``) unchanged, recording what it
does per update into a JSON-lines file that ``bench/parity/compare.py`` reads next to evo-ued's runs.

Runs inside JaxUED's own virtual environment (``setup_jaxued.sh``); imports nothing of evo-ued.
The example's source is executed as it is; two things are added at run time, both recording only:

- its rollout function is wrapped so that, after each rollout, a host callback writes the branch
  (``new``, ``replay``, ``mutate`` for maze_plr; ``dr`` for maze_dr), whether the branch takes a
  gradient step, the per-env episode outcomes and the levels played;
- ``wandb`` is replaced by a recorder of the numbers the example logs at each evaluation (held-out
  solve rates, returns, sps), so no account, network or video encoder is needed.

Usage (the example's own flags after ``--``)::

    python jaxued_driver.py --jaxued PATH --script maze_plr --out run.jsonl -- --use_accel --seed 0 ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import types

import numpy as np


def _wandb_recorder(sink) -> types.ModuleType:
    """A module with the few wandb calls the examples make; ``log`` writes the scalars to ``sink``."""
    mod = types.ModuleType("wandb")

    def init(config=None, **kw):
        mod.config = dict(config or {})
        return types.SimpleNamespace(config=mod.config)

    def log(values, **kw):
        row = {"kind": "eval", "t": time.time()}
        for k, v in values.items():
            arr = np.asarray(v) if not isinstance(v, (list, tuple)) else None
            if arr is not None and arr.dtype.kind in "biuf" and arr.size == 1:
                row[k] = float(arr)
        sink(row)

    mod.init, mod.log, mod.config = init, log, {}
    mod.define_metric = lambda *a, **k: None
    mod.Image = mod.Video = lambda *a, **k: None
    return mod


def _find(tree, name: str):
    """The first attribute ``name`` found by walking dataclass-like fields (the wrappers nest states)."""
    if hasattr(tree, name):
        return getattr(tree, name)
    for field in getattr(tree, "__dataclass_fields__", {}):
        found = _find(getattr(tree, field), name)
        if found is not None:
            return found
    return None


def _episodes(rewards: np.ndarray, dones: np.ndarray) -> dict:
    """Per-env episode outcomes of one [T, N] rollout: complete episodes, solved ones, and whether each
    env's first episode (the one starting at step 0) completed with the goal reached."""
    T, N = rewards.shape
    done_eps = solved_eps = 0
    ret_sum = 0.0
    any_solved = np.zeros(N, dtype=bool)
    first_solved = np.zeros(N, dtype=bool)
    for n in range(N):
        ends = np.flatnonzero(dones[:, n])
        start = 0
        for i, e in enumerate(ends):
            r = float(rewards[start:e + 1, n].sum())
            done_eps += 1
            ret_sum += r
            solved_eps += r > 0
            any_solved[n] |= r > 0
            if i == 0:
                first_solved[n] = r > 0
            start = e + 1
    return {"episodes": done_eps, "solved_episodes": int(solved_eps), "return_sum": ret_sum,
            "env_any_solved": any_solved.astype(int).tolist(), "env_first_solved": first_solved.astype(int).tolist()}


def _levels(walls: np.ndarray, goal: np.ndarray, agent: np.ndarray) -> list[str]:
    """Each level as 'hexbits|gx,gy|ax,ay' (the 13x13 interior wall map, row-major)."""
    out = []
    for w, g, a in zip(walls, goal, agent):
        bits = np.packbits(np.asarray(w, dtype=bool).ravel()).tobytes().hex()
        out.append(f"{bits}|{int(g[0])},{int(g[1])}|{int(a[0])},{int(a[1])}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jaxued", required=True, help="a JaxUED checkout (the folder holding examples/)")
    ap.add_argument("--script", choices=["maze_plr", "maze_dr"], required=True)
    ap.add_argument("--out", required=True, help="JSON-lines file to write")
    ap.add_argument("rest", nargs=argparse.REMAINDER, help="-- then the example's own flags")
    args = ap.parse_args()
    rest = args.rest[1:] if args.rest[:1] == ["--"] else args.rest

    out = open(args.out, "w", buffering=1)

    def sink(row: dict) -> None:
        out.write(json.dumps(row) + "\n")

    sys.modules["wandb"] = _wandb_recorder(sink)
    import jax

    path = os.path.join(args.jaxued, "examples", f"{args.script}.py")
    source = open(path).read()
    head, sep, tail = source.partition('if __name__=="__main__":')
    if not sep:
        raise SystemExit(f"{path}: no main block found; this driver knows JaxUED at 0f8f128")
    module = types.ModuleType(args.script)
    module.__file__ = path
    sys.modules[args.script] = module  # dataclasses look their module up by name
    ns = module.__dict__
    exec(compile(head, path, "exec"), ns)

    # lax.switch traces its branches in list order, once each: the trace count names the branch.
    branches = ["new", "replay", "mutate"] if args.script == "maze_plr" else ["dr"]
    original = ns["sample_trajectories_rnn"]
    traced = [0]
    grads = {"new": None, "replay": True, "mutate": None, "dr": True}
    steps = [0]

    def recorded(rng, env, env_params, train_state, init_hstate, init_obs, init_env_state, num_envs, length):
        result = original(rng, env, env_params, train_state, init_hstate, init_obs, init_env_state, num_envs, length)
        branch = branches[traced[0] % len(branches)]
        traced[0] += 1
        rewards, dones = result[1][2], result[1][3]
        walls = _find(init_env_state, "wall_map")
        goal = _find(init_env_state, "goal_pos")
        agent = _find(init_env_state, "agent_pos")

        def write(rewards, dones, walls, goal, agent):
            row = {"kind": "rollout", "step": steps[0], "branch": branch, "t": time.time()}
            steps[0] += 1
            row.update(_episodes(np.asarray(rewards), np.asarray(dones)))
            row["levels"] = _levels(np.asarray(walls), np.asarray(goal), np.asarray(agent))
            sink(row)

        jax.debug.callback(write, rewards, dones, walls, goal, agent, ordered=True)
        return result

    ns["sample_trajectories_rnn"] = recorded
    sink({"kind": "meta", "script": args.script, "argv": rest, "jax": jax.__version__,
          "exploratory_grad_updates": "--exploratory_grad_updates" in rest, "grads": grads})
    sys.argv = [path] + rest
    ns["__name__"] = "__main__"
    exec(compile(sep + tail, path, "exec"), ns)
    out.close()


if __name__ == "__main__":
    main()
