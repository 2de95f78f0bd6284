"""Every bad input of issue 14, table-driven: exit status 2, one line on stderr, no traceback, and no
MLflow run created (an existing store stays empty, a new one is never made)."""

import socket
import sys
from pathlib import Path

import pytest
from conftest import cli_error

from evo_ued import checkpoint as ckpt
from evo_ued.config import apply_overrides, preset_config, to_dict

SMALL = ["--num-envs", "4", "--num-steps", "16", "--capacity", "8", "--grid-size", "7", "--max-steps", "20",
         "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0"]
RUN_ID = "b" * 32

PLUGINS = '''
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
'''

# A module that proves it was imported; a checkpoint naming it must not import it.
EVIL = "from pathlib import Path\nPath(__file__).with_name('imported').touch()\ndef x(rollout, ctx):\n    return 0\n"


def make_world(root: Path) -> str:
    """Plugins, an existing (empty) store, checkpoints and files the cases use, in ``root``; the store URI."""
    (root / "rel14plug.py").write_text(PLUGINS)
    (root / "rel14evil.py").write_text(EVIL)
    from mlflow.tracking import MlflowClient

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
    return store


def case_args(args: list[str], root: Path, store: str, port: int) -> list[str]:
    """A case's command line with its placeholders filled; run commands default to the empty store."""
    args = [a.format(store=store, new=f"sqlite:///{root / 'new' / 'never.db'}", port=port) for a in args]
    if args[0] == "run" and "--tracking-uri" not in args:
        args += ["--tracking-uri", store]
    return args


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    store = make_world(root)
    sys.path.insert(0, str(root))
    yield root, store
    sys.path.remove(str(root))


def _checkpoint(root: Path, run_id: str, config: dict) -> None:
    ckpt.save({"config": config, "run_id": run_id, "loop": {}}, root / "runs" / "checkpoints" / run_id / "ckpt-1.pt")


@pytest.fixture(scope="module")
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        yield s.getsockname()[1]


CASES = [
    # (command line with {store} / {new} / {port} placeholders, fragment of the one-line message)
    (["run", "--ppo.max-grad-norm", "0"], "'ppo.max_grad_norm' must be > 0"),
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
]


@pytest.mark.parametrize("args, fragment", CASES, ids=[" ".join(a).replace(" ".join(SMALL), "SMALL")[:80] for a, _ in CASES])
def test_bad_input_is_one_clean_line_and_creates_no_run(world, busy_port, monkeypatch, capsys, args, fragment):
    from mlflow.tracking import MlflowClient

    root, store = world
    new = root / "new" / "never.db"
    args = case_args(args, root, store, busy_port)
    monkeypatch.chdir(root)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    code, lines, err = cli_error(args, capsys)
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"evo-ued {args[0]}: error: ") and fragment in lines[0], lines[0]
    assert "weights_only" not in err  # never torch's advice to load unsafely
    assert MlflowClient(store).search_runs([e.experiment_id for e in MlflowClient(store).search_experiments()]) == []
    assert not new.exists() and not (root / "new").exists()
    assert not (root / "imported").exists()  # the checkpoint's plugin was not imported
