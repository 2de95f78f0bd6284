"""The bad inputs `evo-ued` must answer with exit status 2 and one line on stderr, no traceback and no
MLflow run: the table tests/test_bad_inputs.py runs in-process and bench/bad_inputs.py runs as a user
would, one process per input. Needs evo_ued and mlflow only (no pytest), so it runs from an installed
package. Placeholders in a command line: {store} (an existing, empty store), {new} (a store that must
never be made), {sweepstore} and {sweep} (a store holding a crafted sweep whose stored options name a
plugin), {port} (a listening socket that never answers), {closed} (a closed port)."""

from __future__ import annotations

from pathlib import Path

SMALL = ["--num-envs", "4", "--num-steps", "16", "--capacity", "8", "--grid-size", "7", "--max-steps", "20",
         "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0"]
RUN_ID = "b" * 32

PLUGINS = '''
import numpy as np

from evo_ued import Level

def op_42(ind, rng, **kw):
    return 42

def op_none(ind, rng, **kw):
    return None

def op_wall_on_agent(ind, rng, **kw):
    x, y = ind.agent
    ind.walls[y, x] = True
    return (ind,)

def op_goal_on_agent(ind, rng, **kw):
    ind.goal = ind.agent
    return (ind,)

def op_no_rng(ind):
    return (ind,)

def gen_no_size(rng):
    return Level.empty(7)

def gen_text(rng, size=15, **kw):
    return "#####"

def gen_wrong_size(rng, size=15, **kw):
    return Level.empty(size + 2)

def fit_none(rollout, ctx):
    return None

def fit_one_arg(rollout):
    return None

def fit_nan(rollout, ctx):
    return np.full(len(rollout.levels), np.nan)

def fit_inf(rollout, ctx):
    return np.full(len(rollout.levels), np.inf)

def sel_foreign(population, k, rng):
    return [Level.empty(7) for _ in range(k)]

def par_foreign(played, scores, rollout, k):
    return [Level.empty(7) for _ in range(k)]
'''

# A module that proves it was imported; a checkpoint or a store naming it must not import it.
EVIL = "from pathlib import Path\nPath(__file__).with_name('imported').touch()\ndef x(rollout, ctx):\n    return 0\n"


def make_world(root: Path) -> dict[str, str]:
    """Plugins, stores, checkpoints and files the cases use, in ``root``; the placeholders but the ports."""
    from mlflow.tracking import MlflowClient

    from evo_ued.config import apply_overrides, preset_config, to_dict
    from evo_ued.tracking.store import client_for
    from evo_ued.experiments.sweep import SweepSpec, create_parent

    (root / "rel14plug.py").write_text(PLUGINS)
    (root / "rel14evil.py").write_text(EVIL)
    (root / "rel14syntax.py").write_text("def x(rollout, ctx:\n    return 0\n")
    (root / "rel14raise.py").write_text("raise RuntimeError('no config found')\n")
    store = f"sqlite:///{root}/store.db"
    MlflowClient(store).search_experiments()  # creates and migrates it once
    # As a run of this version records it: the experiment resolved (runs from before hold None).
    base = apply_overrides(preset_config("accel"), {"num_envs": 4, "capacity": 8, "grid_size": 7,
                                                    "experiment": "evo-ued"}, "test")
    _checkpoint(root, RUN_ID, to_dict(base))
    _checkpoint(root, "e" * 32, {**to_dict(base), "fitness": "rel14evil:x"})
    (root / "runs" / "checkpoints" / ("c" * 32)).mkdir(parents=True)
    (root / "runs" / "checkpoints" / ("c" * 32) / "ckpt-1.pt").write_bytes(b"")
    (root / "empty.pt").write_bytes(b"")
    (root / "garbage.pt").write_bytes(b"\x80\x02garbage" * 50)
    (root / "long.txt").write_text("max_steps: 99999999999\n####\n#A.#\n#.G#\n####\n")
    (root / "bin.toml").write_bytes(b"\xff\xfe\x00binary\x80" * 20)
    (root / "adir").mkdir()
    sweepstore = f"sqlite:///{root}/sweep.db"
    spec = SweepSpec(["accel"], [0], ["--fitness", "rel14evil:x"], checkpoint_root=str(root / "sweep-ckpt"))
    _, sweep = create_parent(client_for(sweepstore), sweepstore, "crafted", spec, "evo-ued sweep (crafted)")
    return {"store": store, "new": f"sqlite:///{root / 'new' / 'never.db'}", "sweepstore": sweepstore, "sweep": sweep}


def case_args(args: list[str], places: dict[str, str | int]) -> list[str]:
    """A case's command line with its placeholders filled; run and sweep commands default to the empty store."""
    args = [a.format(**places) for a in args]
    if args[0] in ("run", "sweep") and "--tracking-uri" not in args:
        args += ["--tracking-uri", str(places["store"])]
    return args


def _checkpoint(root: Path, run_id: str, config: dict) -> None:
    from evo_ued.algorithms import checkpoint as ckpt

    ckpt.save({"config": config, "run_id": run_id, "loop": {}}, root / "runs" / "checkpoints" / run_id / "ckpt-1.pt")


CASES = [
    # (command line with the placeholders of the module docstring, fragment of the one-line message)
    (["run", "--ppo.max-grad-norm", "0"], "'ppo.max_grad_norm' must be > 0"),
    (["run", "--pre", "dr"], "unrecognized arguments: --pre dr"),        # no abbreviated flags
    (["sweep", "--pre", "accel", "--seeds", "0", "--tracking-uri", "{store}"], "give --presets and --seeds"),
    (["run", "--precision", "fp16"], "argument --precision: invalid choice: 'fp16'"),
    (["run", "--editor", "learnt"], "unknown editor 'learnt'; allowed: flip, original, paper, random_ops, learned"),
    (["run", "--editor", "learned", "--num-edits", "0"], "'num_edits' must be >= 1 with --editor learned"),
    (["run", "--backend", "reference", "--precision", "bf16", "--device", "cpu"],
     "--precision bf16 with --backend reference needs a CPU with native bf16"),
    (["run", "--ppo.value-clip", "0"], "'ppo.value_clip' must be > 0"),
    (["run", "--ppo.adam-eps", "0"], "'ppo.adam_eps' must be > 0"),
    (["run", "--ppo.adam-eps", "-1"], "'ppo.adam_eps' must be > 0"),
    (["run", "--ppo.entropy-coef", "-1"], "'ppo.entropy_coef' must be >= 0"),
    (["run", "--ppo.clip", "inf"], "'ppo.clip' must be a finite number"),
    (["run", "--ppo.lr", "nan"], "'ppo.lr' must be a finite number"),
    (["run", "--seed", "-1"], "'seed' must be in [0, 4294967295]"),
    (["run", "--grid-size", "300"], "'grid_size' must be in [4, 256]"),
    (["run", "--capacity", "1"], "'capacity' (1) must be >= 'num_envs' (32)"),
    (["run", "--grid-size", "5"], "generator 'empty' makes only 288 on a 5x5 grid"),
    (["run", "--max-steps", "99999999999"], "'max_steps' must be <= 100000"),
    (["run", "--preset", "dr", "--no-train-on-new"], "never trains the student"),
    (["run", *SMALL, "--tracking-uri", "sqlite:////proc/evo-ued-ro/m.db"], "cannot create its folder"),
    (["run", "--resume", RUN_ID, "--tracking-uri", "{store}"], "no such run in"),
    (["run", "--resume", RUN_ID, "--tracking-uri", "{new}"], "does not exist; give the store"),
    (["run", "--resume", RUN_ID, "--experiment", "X"], "config differs from the checkpoint's in experiment"),
    (["run", "--resume", "e" * 32, "--tracking-uri", "{store}"], "a checkpoint is not trusted to import code"),
    (["run", "--resume", "c" * 32], "no readable checkpoint in"),
    (["run", *SMALL, "--operators", "rel14plug:op_42"], "operator 'rel14plug:op_42' returned int 42; it must edit"),
    (["run", *SMALL, "--operators", "add,rel14plug:op_none"], "operator 'rel14plug:op_none' returned NoneType None"),
    # One edit per child from five operators: the dry run calls each operator, not only those drawn.
    (["run", *SMALL, "--num-edits", "1", "--operators", "add,remove,move_goal,move_agent,rel14plug:op_42"],
     "operator 'rel14plug:op_42' returned int 42"),
    (["run", *SMALL, "--operators", "rel14plug:op_wall_on_agent"], "left an invalid level: agent on a wall"),
    (["run", *SMALL, "--operators", "rel14plug:op_goal_on_agent"], "left an invalid level: agent and goal on the same"),
    (["run", *SMALL, "--operators", "rel14plug:op_no_rng"], "operator 'rel14plug:op_no_rng' raised TypeError"),
    (["run", *SMALL, "--generator", "rel14plug:gen_no_size"], "generator 'rel14plug:gen_no_size' raised TypeError"),
    (["run", *SMALL, "--generator", "rel14plug:gen_text"], "generator 'rel14plug:gen_text' returned str"),
    (["run", *SMALL, "--generator", "rel14plug:gen_wrong_size"], "returned a 9x9 level; --grid-size asks for 7x7"),
    (["run", *SMALL, "--fitness", "rel14plug:fit_none"], "fitness 'rel14plug:fit_none' returned shape ()"),
    (["run", *SMALL, "--fitness", "rel14plug:fit_one_arg"], "fitness 'rel14plug:fit_one_arg' raised TypeError"),
    (["eval", "x", "--mazes", "long.txt"], "max_steps header 99999999999 is out of range; allowed: 1 to 100000"),
    (["eval", "empty.pt"], "empty.pt is not a readable evo-ued checkpoint (empty file)"),
    (["eval", "garbage.pt"], "garbage.pt is not a readable evo-ued checkpoint (garbage, torn"),
    (["ui", "--port", "{port}"], "pick another --port"),
    (["ui", "--port", "70000"], "port must be in 1..65535"),
    # Reliability 3: store data, tracking URIs, plugins at import and in selection, bounds, wording.
    (["sweep", "--resume", "{sweep}", "--tracking-uri", "{sweepstore}"],
     "a sweep's store is not trusted to import code: pass --trust-plugins"),
    (["run", *SMALL, "--operators", "rel14syntax:x"], "operator 'rel14syntax:x': importing module 'rel14syntax' raised SyntaxError"),
    (["run", *SMALL, "--fitness", "rel14raise:x"], "fitness 'rel14raise:x': importing module 'rel14raise' raised RuntimeError"),
    (["run", *SMALL, "--fitness", "rel14plug:fit_nan"], "fitness 'rel14plug:fit_nan' returned NaN or +inf"),
    (["run", *SMALL, "--fitness", "rel14plug:fit_inf"], "fitness 'rel14plug:fit_inf' returned NaN or +inf"),
    (["run", *SMALL, "--selection", "rel14plug:sel_foreign"], "selection 'rel14plug:sel_foreign' returned an individual that is not in"),
    (["run", *SMALL, "--preset", "plr-robust", "--selection", "rel14plug:sel_foreign"], "returned an individual that is not in the population"),
    (["run", *SMALL, "--parents", "rel14plug:par_foreign"], "parents 'rel14plug:par_foreign' returned an individual that is not among"),
    (["run", "--tracking-uri", "postgresql://u:pw@127.0.0.1:{closed}/db"], "tracking URI 'postgresql://u:***@127.0.0.1:"),
    (["run", "--tracking-uri", "sqlite://"], "tracking URI 'sqlite://' names no database file"),
    (["run", "--tracking-uri", "sqlite:///adir"], "names a directory, not a database file"),
    (["run", "--tracking-uri", "http://127.0.0.1:{closed}"], "cannot reach a tracking server (connection refused)"),
    (["run", "--tracking-uri", "http://127.0.0.1:{port}"], "no tracking server answered within"),
    (["sweep", "--presets", "dr", "--seeds", "0", "--tracking-uri", "http://127.0.0.1:{port}"], "no tracking server answered within"),
    (["eval", RUN_ID, "--tracking-uri", "http://127.0.0.1:{port}"], "no tracking server answered within"),
    (["sweep", "--presets", "accel", "--seeds", "0-100000"], "--seeds '0-100000' names at least 100,001 seeds"),
    (["sweep", "--presets", "accel,dr", "--seeds", "0-5999"], "2 presets x 6000 seeds = 12,000 runs; a sweep runs at most 10,000"),
    (["run", "--updates", "99999999999999999999999"], "'updates' must be <= 10,000,000"),
    (["run", "--status-every", "-1"], "'status_every' must be >= 0, got -1"),
    (["run", "--eval-mazes", ""], "'eval_mazes' is empty while 'eval_interval' > 0"),
    (["eval", RUN_ID, "--mazes", ""], "--mazes '' names no maze"),
    (["run", "--view-size", "513"], "'view_size' must be <= 511"),
    (["run", "--config", "bin.toml"], "bin.toml: not valid TOML (not UTF-8 text"),
    # UI (helper ui): an experiment the store lacks, named before any server starts.
    (["ui", "--tracking-uri", "{store}", "--port", "{closed}", "--experiment", "nope"],
     "--experiment 'nope' is not in this store (its experiments: 'Default')"),
]
