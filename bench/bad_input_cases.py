"""The bad inputs `evo-ued` must answer with exit status 2 and one line on stderr, no traceback and no
MLflow run: the table tests/test_bad_inputs.py runs in-process and bench/bad_inputs.py runs as a user
would, one process per input. Needs evo_ued and mlflow only (no pytest), so it runs from an installed
package. Placeholders in a command line: {store} (an existing, empty store), {new} (a store that must
never be made), {sweepstore} and {sweep} (a store holding a crafted sweep whose stored options name a
plugin), {rootsweep} (a crafted sweep in it whose stored checkpoint root only the store names),
{truststore} and its runs {pluginrun}, {cfgrun}, {outrun}, {uidrun} (crafted stored data, see
_trust_world), {port} (a listening socket that never answers), {closed} (a closed port), and the stores of
:func:`_store_world`: {dangling}, {busy}, {held}, {lockstore} with {lockedrun}, {web}."""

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
    _inputs_world(root)
    sweepstore = f"sqlite:///{root}/sweep.db"
    spec = SweepSpec(["accel"], [0], ["--fitness", "rel14evil:x"], checkpoint_root=str(root / "sweep-ckpt"))
    _, sweep = create_parent(client_for(sweepstore), sweepstore, "crafted", spec, "evo-ued sweep (crafted)")
    # A sweep whose stored checkpoint root is a folder only the store names (no plugin: that check passes).
    elsewhere = SweepSpec(["dr"], [0], checkpoint_root=str(root / "not-mine"))
    _, rootsweep = create_parent(client_for(sweepstore), sweepstore, "crafted-root", elsewhere, "evo-ued sweep (crafted)")
    places = {"store": store, "new": f"sqlite:///{root / 'new' / 'never.db'}", "sweepstore": sweepstore, "sweep": sweep,
              "rootsweep": rootsweep, **_trust_world(root, to_dict(base))}
    places.update(_store_world(root, base))
    return places


def _trust_world(root: Path, config: dict) -> dict[str, str]:
    """Crafted stored data for the trust model: checkpoint files and a store {truststore} whose runs name a
    plugin in their params ({pluginrun}) or their checkpoint ({cfgrun}), log a checkpoint_dir outside
    the store's checkpoint folder ({outrun}), or a lineage uid outside population/levels ({uidrun})."""
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms import checkpoint as ckpt

    ckpt.save({"config": {**config, "algorithm": "this:x"}, "run_id": RUN_ID, "loop": {}}, root / "thisalgo.pt")
    ckpt.save({"config": {**config, "checkpoint_dir": str(root / "victim")}, "run_id": RUN_ID, "loop": {}},
              root / "victim.pt")
    store = f"sqlite:///{root}/trust.db"
    client = MlflowClient(store)
    exp = client.create_experiment("crafted")
    ids = {}
    for name in ("pluginrun", "cfgrun", "outrun", "uidrun"):
        ids[name] = client.create_run(exp, run_name=name).info.run_id
        client.set_terminated(ids[name])
    client.log_param(ids["pluginrun"], "fitness", "rel14evil:x")
    client.log_param(ids["cfgrun"], "checkpoint_dir", str(root / "checkpoints"))
    ckpt.save({"config": {**config, "fitness": "rel14evil:x"}, "run_id": ids["cfgrun"], "loop": {}},
              root / "checkpoints" / ids["cfgrun"] / "ckpt-1.pt")
    client.log_param(ids["outrun"], "checkpoint_dir", str(root / "elsewhere"))
    ckpt.save({"config": config, "run_id": ids["outrun"], "loop": {}}, root / "elsewhere" / ids["outrun"] / "ckpt-1.pt")
    client.log_metric(ids["uidrun"], "eval/final/SixteenRooms/solved_rate", 0.5, step=0)
    client.log_text(ids["uidrun"], "uid,score\n../../../../../../../../../../../../../../../../../../etc/passwd,1\n",
                    "population/lineage.csv")
    return {"truststore": store, **ids}


# -- stores and writers: busy and broken stores, run locks, another run's checkpoints -------------------------
_HELD: list = []   # locks and servers the cases below need held while the table runs
OTHER_RUN = "a" * 32    # its checkpoint folder holds only another run's checkpoint
LOCKED_RUN = "d" * 32   # a run of {lockstore} whose run lock a live process (pid 1) holds


def _store_world(root: Path, base) -> dict[str, str]:
    """A dangling-symlink store, a store held busy, a store whose first-use lock is held, a run being
    written by another live process, a folder holding another run's checkpoint, a non-MLflow web server."""
    import http.server
    import json
    import shutil
    import sqlite3
    import threading
    import time

    import filelock
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms import checkpoint as ckpt
    from evo_ued.config import to_dict
    from evo_ued.tracking.runlock import LOCK_NAME
    from evo_ued.tracking.store import process_identity

    (root / "dangling.db").symlink_to(root / "gone" / "target.db")
    for name in ("busy", "held", "lockstore"):   # copies of the empty store: a migration takes seconds
        shutil.copyfile(root / "store.db", root / f"{name}.db")
    busy = sqlite3.connect(str(root / "busy.db"), timeout=0, isolation_level=None, check_same_thread=False)
    busy.execute("BEGIN EXCLUSIVE")   # as another program writing it would
    held = filelock.FileLock(str(root / "held.db.lock"))
    held.acquire()
    lockstore = f"sqlite:///{root / 'lockstore.db'}"
    client = MlflowClient(lockstore)
    exp = client.create_experiment("evo-ued")
    run_id = client.create_run(exp).info.run_id
    client.set_terminated(run_id, "KILLED")
    folder = root / "checkpoints" / run_id
    ckpt.save({"config": to_dict(base), "run_id": run_id, "loop": {}}, folder / "ckpt-1.pt")
    (folder / LOCK_NAME).write_text(json.dumps({"run_id": run_id, "process": process_identity(1), "pid": 1,
                                                "host": process_identity(1).split(":")[0], "heartbeat": time.time()}))
    ckpt.save({"config": to_dict(base), "run_id": "f" * 32, "loop": {}},
              root / "runs" / "checkpoints" / OTHER_RUN / "ckpt-7.pt")

    class NotMlflow(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            body = b"<html><body>a web page</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    web = http.server.ThreadingHTTPServer(("127.0.0.1", 0), NotMlflow)
    threading.Thread(target=web.serve_forever, daemon=True).start()
    _HELD.extend([busy, held, web])
    return {"dangling": f"sqlite:///{root / 'dangling.db'}", "busy": f"sqlite:///{root / 'busy.db'}",
            "held": f"sqlite:///{root / 'held.db'}", "lockstore": lockstore, "lockedrun": run_id,
            "web": f"http://127.0.0.1:{web.server_address[1]}"}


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
    (["run", "--ppo.adam-eps", "0"], "'ppo.adam_eps' must be in (0, 1]"),
    (["run", "--ppo.adam-eps", "-1"], "'ppo.adam_eps' must be in (0, 1]"),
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
    # The trust model (docs/trust.md): stored data imports no plugin and names no path
    # outside its folder, in every command.
    (["eval", "e" * 32, "--tracking-uri", "{store}"], "a checkpoint is not trusted to import code: pass --trust-plugins"),
    (["eval", f"runs/checkpoints/{'e' * 32}/ckpt-1.pt", "--no-log"], "names the plugin fitness='rel14evil:x'"),
    (["eval", "thisalgo.pt", "--no-log"], "names the plugin algorithm='this:x'; a checkpoint is not trusted"),
    # Trusted, the algorithm is imported before any evaluation (this checkpoint holds no student to evaluate).
    (["eval", "thisalgo.pt", "--no-log", "--trust-plugins"], "algorithm 'this:x': module 'this' has no attribute 'x'"),
    (["eval", "{cfgrun}", "--tracking-uri", "{truststore}"], "names the plugin fitness='rel14evil:x'"),
    (["eval", "{outrun}", "--tracking-uri", "{truststore}"], "/elsewhere' is outside the store's checkpoint folder"),
    (["eval", "{outrun}", "--tracking-uri", "{truststore}", "--checkpoint-dir", "adir"], "is outside the store's"),
    (["show", "SixteenRooms", "--run", "e" * 32], "a checkpoint is not trusted to import code: pass --trust-plugins"),
    (["show", "SixteenRooms", "--run", "thisalgo.pt"], "names the plugin algorithm='this:x'"),
    (["show", "SixteenRooms", "--run", "{outrun}", "--tracking-uri", "{truststore}"], "is outside the store's checkpoint"),
    (["show", "SixteenRooms", "--trust-plugins"], "--trust-plugins applies to an episode: give --run"),
    (["report", "{pluginrun}", "-o", "out", "--tracking-uri", "{truststore}"],
     "params names the plugin fitness='rel14evil:x'; a store is not trusted to import code: pass --trust-plugins"),
    (["report", "{cfgrun}", "-o", "out", "--tracking-uri", "{truststore}"], "names the plugin fitness='rel14evil:x'"),
    (["report", "{outrun}", "-o", "out", "--tracking-uri", "{truststore}"], "is outside the store's checkpoint folder"),
    (["report", "{uidrun}", "-o", "out", "--mazes", "SixteenRooms", "--tracking-uri", "{truststore}"],
     "lineage.csv uid '../../"),
    (["run", "--resume", "thisalgo.pt"], "give --algorithm this:x on the command line (or --trust-plugins)"),
    (["run", "--resume", "victim.pt"], "/victim', not the folder it was read from"),
    # Stores named precisely, one writer per run, finding runs (docs/stores.md).
    (["run", *SMALL, "--tracking-uri", "databricks"], "scheme 'databricks' is not supported by evo-ued"),
    (["eval", RUN_ID, "--tracking-uri", "databricks://profile"], "scheme 'databricks' is not supported"),
    (["run", *SMALL, "--tracking-uri", "sqlite:///~/evo-ued-never/m.db"], "'~' is not expanded in a URI"),
    (["run", *SMALL, "--tracking-uri", "sqlite:///new/never.db?mode=ro"], "has a query string ('?mode=ro')"),
    (["run", *SMALL, "--experiment", ""], "experiment name '' is empty"),
    (["run", *SMALL, "--experiment", "  "], "is empty; give a name, or leave --experiment out"),
    (["run", *SMALL, "--tracking-uri", "{dangling}"], "is a symbolic link to"),
    (["runs", "--tracking-uri", "{dangling}"], "is a symbolic link to"),
    (["run", *SMALL, "--tracking-uri", "{web}"], "answers, but it is not an MLflow tracking server"),
    (["runs", "--tracking-uri", "{web}"], "not an MLflow tracking server (GET /api/2.0/mlflow/experiments/search"),
    (["runs", "--tracking-uri", "{busy}"], "is busy (locked by another process"),
    (["report", RUN_ID, "-o", "rep", "--tracking-uri", "{busy}"], "is busy (locked by another process"),
    (["run", *SMALL, "--tracking-uri", "{held}"], "is busy (locked by another process"),
    (["report", RUN_ID, "-o", "rep", "--tracking-uri", "{new}"], "does not exist (a command that reads creates none)"),
    (["runs", "--tracking-uri", "{new}"], "does not exist (a command that reads creates none)"),
    (["eval", "9" * 32, "--no-log", "--tracking-uri", "{new}"], "does not exist"),
    (["sweep", "--presets", "dr", "--seeds", "0", "--tracking-uri", "sqlite:///new/sub/never.db?x=1"], "has a query string"),
    (["runs", "--state", "done", "--tracking-uri", "{store}"], "state 'done' is not a run state; allowed: running"),
    (["runs", "--sweep", "nothex", "--tracking-uri", "{store}"], "'nothex' is not a sweep id"),
    (["runs", "--sweep", RUN_ID, "--tracking-uri", "{store}"], "no sweep 'bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb' in"),
    (["runs", "--experiment", "nope", "--tracking-uri", "{store}"], "no experiment 'nope' in"),
    (["runs", "--exp", "x", "--tracking-uri", "{store}"], "unrecognized arguments: --exp x"),
    (["run", "--resume", "{lockedrun}", "--tracking-uri", "{lockstore}"], "is being written by pid 1"),
    (["run", "--resume", OTHER_RUN], "belong to run ffffffffffffffffffffffffffffffff; resume that run by its own id"),
    (["eval", OTHER_RUN], "belong to run ffffffffffffffffffffffffffffffff"),
    # Sweeps: the grid, owned and abbreviated flags, where a resume writes (helper sweep).
    (["sweep", "--presets", "dr", "--seeds", "0", "--pre", "accel"], "unrecognized arguments: --pre accel"),
    (["sweep", "--presets", "dr", "--seeds", "0", "--checkpoint-dir", "x"],
     "--checkpoint-dir is set by the sweep (give `evo-ued sweep` --checkpoint-root)"),
    (["sweep", "--presets", "dr", "--seeds", "0", "--run-name", "x"], "--run-name is set by the sweep"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "nope=1,2"], "--grid nope: unknown field 'nope'; allowed: "),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "updates=1,2"], "updates does not make another variant"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "seed=1,2"], "--grid seed: use --seeds"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob=x"],
     "--grid replay_prob=x: argument --replay-prob: invalid float value: 'x'"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob=0.8,0.8"], "--grid replay_prob names a value twice"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob=0.8,0.80"], "are the same run (accel)"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob=1.5"],
     "--grid replay_prob=1.5: 'replay_prob' must be in [0, 1], got 1.5"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "ppo.lr=-1"], "--grid ppo.lr=-1: 'ppo.lr' must be in (0, 1]"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "editor=nope"], "cell accel+editor=nope: unknown editor 'nope'"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "fitness=--resume=x"], "unknown fitness"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "edit_levels=maybe"], "edit_levels is a switch, give true or false"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob"], "--grid 'replay_prob': give KEY=V1,V2"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob=0.8,"], "--grid replay_prob: a value is empty"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "fitness=pvl", "--grid", "fitness=l1"], "--grid fitness is given twice"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid", "replay_prob=0.9", "--replay-prob", "0.5"],
     "--grid replay_prob and the run flag --replay-prob both set replay_prob"),
    (["sweep", "--presets", "accel", "--seeds", "0-99", "--grid", "num_edits=" + ",".join(map(str, range(101)))],
     "x 101 num_edits x 100 seeds = 10,100 runs; a sweep runs at most 10,000"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--grid-file", "bin.toml"], "bin.toml: not valid TOML"),
    (["sweep", "--presets", "accel", "--seeds", "0", "--accept-stored-root"], "--accept-stored-root goes with --resume"),
    (["sweep", "--resume", "{rootsweep}", "--tracking-uri", "{sweepstore}", "--grid", "replay_prob=0.9"], "--resume takes only"),
    (["sweep", "--resume", "{rootsweep}", "--tracking-uri", "{sweepstore}"],
     "stored checkpoint root"),
    # UI (helper ui): an experiment the store lacks, named before any server starts.
    (["ui", "--tracking-uri", "{store}", "--port", "{closed}", "--experiment", "nope"],
     "--experiment 'nope' is not in this store (its experiments: 'Default')"),
    # Inputs checked before work (docs/inputs.md): files, ranges, unread flags, plugin results.
    (["run", "--config", "fifo.toml"], "fifo.toml: cannot read config file: it is a FIFO (named pipe)"),
    (["run", "--config", "/dev/zero"], "/dev/zero: cannot read config file: it is a device"),
    (["run", "--config", "adir"], "adir: cannot read config file: it is a directory"),
    (["run", "--config", "huge.toml"], "huge.toml: config file is 3,000,000,000 bytes; at most 1,048,576 are read"),
    (["show", "fifo.txt"], "fifo.txt: cannot read level file: it is a FIFO"),
    (["show", "/dev/zero"], "/dev/zero: cannot read level file: it is a device"),
    (["eval", "x", "--mazes", "fifo.txt"], "fifo.txt: cannot read level file: it is a FIFO"),
    (["eval", "x", "--mazes", "huge.txt"], "huge.txt: level file is 3,000,000,000 bytes; at most 1,048,576"),
    (["report", "x", "-o", "out", "--mazes", "fifo.txt"], "fifo.txt: cannot read level file: it is a FIFO"),
    (["run", "--ppo.lr", "1e300"], "'ppo.lr' must be in (0, 1], got 1e+300"),
    (["run", "--ppo.clip", "1e30"], "'ppo.clip' must be > 0 and <= 100, got 1e+30"),
    (["run", "--ppo.max-grad-norm", "1e300"], "'ppo.max_grad_norm' must be > 0 and <= 1e+09"),
    (["run", "--rank-temperature", "1e9"], "'rank_temperature' must be > 0 and <= 1000"),
    (["run", "--preset", "paired", "--adversary-blocks", "2147483647"], "'adversary_blocks' must be <= 169 (the 13x13"),
    (["run", "--num-envs", "4096", "--num-steps", "100000"], "steps and its PPO update would need about"),
    (["eval", "x", "--episodes", "99999999999"], "--episodes must be in [1, 100,000], got 99,999,999,999"),
    (["eval", "x", "--seed", "-1"], "--seed must be in [0, 4,294,967,295], got -1"),
    (["report", "x", "-o", "out", "--episodes", "99999999999"], "--episodes must be in [1, 100,000]"),
    (["report", "x", "-o", "out", "--reps", "0"], "--reps must be in [1, 1,000,000], got 0"),
    (["eval", "x", "--episode", "3"], "unrecognized arguments: --episode"),
    (["show", "Maze", "--ou", "x.png"], "unrecognized arguments: --ou"),
    (["ui", "--por", "5001"], "unrecognized arguments: --por"),
    (["report", "x", "-o", "out", "--episode", "3"], "unrecognized arguments: --episode"),
    (["run", "--preset", "paired", "--algorithm", "population"], "--algorithm population ignores --adversary paired"),
    (["run", "--algorithm", "learned_generator"], "--algorithm learned_generator needs --adversary paired or minimax"),
    (["run", "--preset", "dr", "--num-edits", "3"], "--num-edits is not read by preset dr without --edit-levels"),
    (["run", "--preset", "paired", "--fitness", "maxmc"], "--fitness is not read by the learned generator"),
    (["run", "--adversary-blocks", "10"], "--adversary-blocks is not read by the population loop"),
    (["run", "--editor", "paper", "--operators", "add"], "--operators is not read by --editor paper"),
    (["run", "--preset", "dr", "--selection", "rel14plug:sel_foreign"], "--selection is not read by preset dr with --replay-prob 0"),
    (["run", "--keep-checkpoints", "-1"], "'keep_checkpoints' must be >= 0, got -1"),
    (["run", "--keep-checkpoints", "alll"], "argument --keep-checkpoints: invalid value 'alll': give a count or all"),
    (["run", "--archive-every", "-5"], "'archive_every' must be >= 0, got -5"),
    (["run", *SMALL, "--operators", "inplug:op_goal_float"], "operator 'inplug:op_goal_float' left an invalid level: goal must be a tuple (x, y) of two ints"),
    (["run", *SMALL, "--operators", "inplug:op_goal_str"], "left an invalid level: goal must be a tuple (x, y) of two ints, got str"),
    (["run", *SMALL, "--operators", "inplug:op_walls_int"], "left an invalid level: walls must be a bool array [y, x], got an array of int64"),
    (["run", *SMALL, "--generator", "inplug:gen_goal_float"], "generator 'inplug:gen_goal_float' returned an invalid level: goal must be"),
    (["run", *SMALL, "--generator", "inplug:gen_walls_int"], "returned an invalid level: walls must be a bool array"),
    (["run", *SMALL, "--fitness", "inplug:fit_complex"], "fitness 'inplug:fit_complex' returned complex scores"),
    (["run", *SMALL, "--parents", "inplug:par_corrupt"], "parents 'inplug:par_corrupt' changed a replayed level"),
    (["run", *SMALL, "--selection", "inplug:sel_corrupt"], "selection 'inplug:sel_corrupt' changed a stored level"),
    (["run", *SMALL, "--operators", "inplug:op_exit"], "operator 'inplug:op_exit' raised SystemExit(0) in the dry run"),
    (["run", *SMALL, "--algorithm", "inplug:not_a_class"], "algorithm 'inplug:not_a_class' is a function, not a class"),
    (["run", *SMALL, "--algorithm", "inplug:Half"], "algorithm 'inplug:Half' has no display_name, dry_run, cycle"),
    (["run", *SMALL, "--algorithm", "inplug:Exits"], "algorithm 'inplug:Exits' raised SystemExit(3) in its dry run"),
    (["run", *SMALL, "--fitness", "./nope.py:fn"], "fitness './nope.py:fn': cannot read"),
    (["run", *SMALL, "--fitness", "fifo.py:fn"], "fifo.py is not a .py file"),
]


# Plugins that break their result contracts, and files that are not regular or too large (sparse, so free).
INPUTS_PLUGINS = """
import numpy as np

from evo_ued import Level


def op_goal_float(ind, rng, **kw):
    ind.goal = (2.5, 1.0)
    return (ind,)


def op_goal_str(ind, rng, **kw):
    ind.goal = "ab"
    return (ind,)


def op_walls_int(ind, rng, **kw):
    ind.walls = ind.walls.astype(np.int64)
    return (ind,)


def gen_goal_float(rng, size=15, **kw):
    lv = Level.empty(size)
    lv.goal = (2.0, 3.0)
    return lv


def gen_walls_int(rng, size=15, **kw):
    lv = Level.empty(size)
    lv.walls = lv.walls.astype(np.int32)
    return lv


def fit_complex(rollout, ctx):
    return np.ones(len(rollout.levels)) * (1 + 2j)


def par_corrupt(played, scores, rollout, k):
    for p in played:
        x, y = p.agent
        p.walls[y, x] = True
    return [played[i % len(played)] for i in range(k)]


def sel_corrupt(population, k, rng):
    members = list(population.members)
    for p in members:
        x, y = p.agent
        p.walls[y, x] = True
    return [members[i % len(members)] for i in range(k)]


def op_exit(ind, rng, **kw):
    raise SystemExit(0)


def not_a_class(cfg):
    return None


class Half:
    pass


class Exits:
    def __init__(self, cfg): ...
    def cycle(self): ...
    def state_dict(self): ...
    def load_state_dict(self, state): ...
    def top_levels(self, k): ...
    def final_artifacts(self): ...

    @classmethod
    def display_name(cls, cfg):
        return "Exits"

    @classmethod
    def dry_run(cls, cfg):
        raise SystemExit(3)
"""


def _inputs_world(root: Path) -> None:
    import os

    (root / "inplug.py").write_text(INPUTS_PLUGINS)
    for name in ("fifo.toml", "fifo.txt", "fifo.py"):
        os.mkfifo(root / name)
    for name in ("huge.toml", "huge.txt"):
        with open(root / name, "wb") as fh:
            fh.truncate(3_000_000_000)
