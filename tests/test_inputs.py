"""Inputs checked before work (beyond the CLI table of bench/bad_input_cases.py): user files, stated
ranges and memory estimates, the API's and the gymnasium env's arguments, plugin paths and results, a
plugin's SystemExit mid-run, checkpoint keeping, third-party log noise and the status line's measure."""

import dataclasses
import os
import sys
import threading

import numpy as np
import pytest
from conftest import cli_error

from evo_ued import config as C
from evo_ued.common.files import UserFileError, read_user_file, read_user_text
from evo_ued.config import limits
from evo_ued.config.ppo import PPOConfig
from evo_ued.levels.level import Level, LevelError

SMALL = ["--num-envs", "4", "--num-steps", "16", "--capacity", "8", "--grid-size", "7", "--max-steps", "20",
         "--threads", "1", "--act-threads", "1", "--eval-interval", "0", "--image-interval", "0", "--no-progress",
         "--episode-gifs", "off", "--status-every", "0"]


# ----------------------------------------------------------------------------- user files
def test_a_fifo_is_refused_at_once_not_waited_on(tmp_path):
    fifo = tmp_path / "level.txt"
    os.mkfifo(fifo)
    out: list = []
    reader = threading.Thread(target=lambda: out.append(_error(lambda: read_user_file(fifo, "level file"))),
                              daemon=True)
    reader.start()
    reader.join(10)  # open() without O_NONBLOCK would wait here for a writer forever
    assert not reader.is_alive() and "it is a FIFO (named pipe); give a regular file" in out[0]


def test_devices_folders_and_oversized_files_are_refused_before_reading(tmp_path):
    assert "it is a device" in _error(lambda: read_user_file("/dev/zero", "config file"))
    assert "it is a directory" in _error(lambda: read_user_file(tmp_path, "config file"))
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(10**10)  # sparse: 10 GB that a whole read would try to allocate
    assert _error(lambda: read_user_file(big, "config file", 1000)) == \
        f"{big}: config file is 10,000,000,000 bytes; at most 1,000 are read"
    ok = tmp_path / "ok.txt"
    ok.write_bytes(b"abc\xff")
    assert read_user_file(ok, "x", 4) == b"abc\xff"
    assert "not UTF-8 text (byte 3 is 0xff)" in _error(lambda: read_user_text(ok, "x"))
    assert "No such file or directory" in _error(lambda: read_user_file(tmp_path / "missing", "x"))


def test_level_and_config_files_are_read_through_the_bounded_reader(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    with pytest.raises(LevelError, match="pipe: cannot read level file: it is a FIFO"):
        Level.from_file(str(tmp_path / "pipe"))
    with pytest.raises(C.ConfigError, match="pipe: cannot read config file: it is a FIFO"):
        C.load_toml(str(tmp_path / "pipe"))


def _error(fn) -> str:
    try:
        fn()
    except (UserFileError, ValueError) as exc:
        return str(exc)
    raise AssertionError("no error")


# ----------------------------------------------------------------------------- ranges and memory
def test_every_float_setting_has_a_stated_range():
    def floats(cls):
        return {f.name for f in dataclasses.fields(cls) if f.type in ("float", float)}

    assert floats(C.RunConfig) == set(limits.FLOAT_RANGES)
    assert floats(PPOConfig) == set(limits.PPO_FLOAT_RANGES)


@pytest.mark.parametrize("values, message", [
    ({"ppo": {"lr": 1e300}}, "'ppo.lr' must be in (0, 1], got 1e+300"),
    ({"ppo": {"gamma": 0.0}}, "'ppo.gamma' must be in (0, 1], got 0"),
    ({"ppo": {"value_coef": -1.0}}, "'ppo.value_coef' must be >= 0 and <= 1e+06, got -1"),
    ({"min_fill": float("nan")}, "'min_fill' must be a finite number in [0, 1], got nan"),
    ({"adversary": "paired", "adversary_blocks": 2**31 - 1}, "'adversary_blocks' must be <= 169"),
])
def test_values_out_of_their_range_are_refused(values, message):
    cfg = C.apply_overrides(C.preset_config("accel"), values, "test")
    with pytest.raises(C.ConfigError) as err:
        C.check_values(cfg)
    assert str(err.value).startswith(message)


def test_memory_sized_requests_are_refused_with_the_estimate(monkeypatch):
    from evo_ued.experiments.evaluation import check_episodes

    monkeypatch.setattr(limits, "physical_memory", lambda: 10**9)  # a 1 GB machine
    cfg = C.apply_overrides(C.preset_config("accel"), {"num_envs": 256, "num_steps": 1024}, "test")
    with pytest.raises(C.ConfigError, match=r"--num-envs 256 x --num-steps 1,024 steps and its PPO update would need "
                                            r"about 4\.1 GB of memory; this machine has 1\.0 GB"):
        C.check_values(cfg)
    C.check_values(C.preset_config("accel"))  # the paper's 32 x 256: ~130 MB
    with pytest.raises(ValueError, match=r"--episodes 100,000 played at once on PerfectMazeXL \(10,201 cells\) "
                                         r"would need about 6\.7 GB of memory; this machine has 1\.0 GB; lower --episodes"):
        check_episodes(100_000, ["SixteenRooms", "PerfectMazeXL"])
    check_episodes(100, ["SixteenRooms", "PerfectMazeXL"])


def test_unread_settings_are_errors_in_the_api_too():
    from evo_ued import make_config

    with pytest.raises(ValueError, match="--num-edits is not read by preset dr without --edit-levels"):
        make_config("dr", num_edits=3)
    with pytest.raises(ValueError, match="--capacity is not read by the learned generator"):
        make_config("minimax", capacity=100)
    make_config("accel", num_edits=3, operators="add")  # read: ACCEL edits, and --operators picks random_ops


# ----------------------------------------------------------------------------- API and gymnasium
@pytest.mark.parametrize("call, message", [
    (lambda E: E.Level.empty(1), "width must be an int in [4, 256] (outer wall included), got 1"),
    (lambda E: E.Level.empty(7.0), "width must be an int in [4, 256]"),
    (lambda E: E.Level.empty(7, goal=(2.5, 1)), "goal must be a tuple (x, y) of two ints, got tuple (2.5, 1)"),
    (lambda E: E.Level.empty(7, agent=(5, 5)), "agent and goal on the same cell"),
    (lambda E: E.Level(np.ones((7, 7)), "ab", (1, 1)), "goal must be a tuple (x, y) of two ints, got str 'ab'"),
    (lambda E: E.make_config(3), "preset must be a preset name (str), got int"),
    (lambda E: E.train("accel"), "config must be a RunConfig (make_config(...)), got str 'accel'"),
    (lambda E: E.load_run(5), "run must be a run id or checkpoint path, got int 5"),
    (lambda E: E.evaluate_run("x", episodes=99999999999), "episodes must be in [1, 100,000], got 99,999,999,999"),
    (lambda E: E.evaluate_run("x", mazes=5), "mazes must be all, comma-separated held-out names or level files"),
    (lambda E: E.evaluate_run("x", seed="a"), "seed must be an integer, got 'a'"),
    (lambda E: E.load_metrics(["a" * 32, 3]), "runs must be a str or a list of str, got int 3"),
    (lambda E: E.episode_gif(3, "x"), "maze must be a held-out maze name or a level file, got int 3"),
    (lambda E: E.episode_gif("Maze", "x", tile_size=0), "tile_size must be an int in [2, 256], got 0"),
])
def test_the_api_names_a_wrong_argument_in_one_line(call, message):
    import evo_ued

    with pytest.raises(ValueError) as err:
        call(evo_ued)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("kwargs, message", [
    (dict(level="Maze", view_size=4), "view_size must be an odd int in [3, 511], got 4"),
    (dict(level="Maze", view_size="5"), "view_size must be an odd int in [3, 511], got '5'"),
    (dict(level="Maze", max_steps=2.5), "max_steps must be None or an int in [1, 100000], got 2.5"),
    (dict(level="Maze", render_mode="rgb"), "render_mode must be one of None, human, rgb_array, got 'rgb'"),
    (dict(level="Maze", see_through_walls="yes"), "see_through_walls must be None, True or False"),
    (dict(level="Maze", colour=1), "unknown argument 'colour'; allowed: level, view_size"),
    (dict(level=3), "level must be an evo_ued.levels.level.Level, a held-out maze name or a level file, got int"),
    (dict(level="/dev/zero"), "/dev/zero: cannot read level file: it is a device"),
])
def test_the_gymnasium_env_names_a_wrong_argument_in_one_line(kwargs, message):
    import gymnasium

    import evo_ued.envs  # noqa: F401 - registers the id

    with pytest.raises(ValueError) as err:
        gymnasium.make("EvoUED-Level-v0", **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


# ----------------------------------------------------------------------------- plugins
FIT = "import numpy as np\n\ndef fn(rollout, ctx):\n    return np.zeros(len(rollout.levels))\n"


def test_a_plugin_may_be_a_file_path_and_the_current_folder_is_importable(tmp_path, monkeypatch):
    from evo_ued.fitness import get_fitness

    (tmp_path / "sub").mkdir()
    (tmp_path / "inputs_cwd_fit.py").write_text(FIT)
    (tmp_path / "sub" / "other.py").write_text(FIT)
    monkeypatch.chdir(tmp_path)
    # As the `evo-ued` script starts: the current folder is not on sys.path.
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.delitem(sys.modules, "inputs_cwd_fit", raising=False)
    assert get_fitness("inputs_cwd_fit:fn").__module__ == "inputs_cwd_fit"
    first = get_fitness("./sub/other.py:fn")
    assert get_fitness(f"{tmp_path}/sub/other.py:fn") is first  # one module per file, however named
    with pytest.raises(ValueError, match=r"fitness './nope.py:fn': cannot read .*nope.py \(No such file"):
        get_fitness("./nope.py:fn")
    with pytest.raises(ValueError, match=r"fitness 'sub/other.py:nofn': module 'sub/other.py' has no attribute 'nofn'"):
        get_fitness("sub/other.py:nofn")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match=r"notes.txt is not a .py file; give path/to/file.py:function"):
        get_fitness("./notes.txt:fn")


def test_a_selection_that_edits_a_stored_level_is_named_as_itself():
    from evo_ued.evolution.population import Population
    from evo_ued.levels.plugin_checks import PluginError, checked_selection

    pop = Population(capacity=4)
    levels = [Level.empty(7, goal=(5, i)) for i in range(1, 5)]
    pop.curate(levels, np.arange(4.0), now=0)
    assert checked_selection(lambda p, k, rng: list(p.members)[:k], "m:ok")(pop, 2, None) == list(pop.members)[:2]

    def moves_goal(population, k, rng):
        picks = list(population.members)[:k]
        picks[0].goal = (4, 4)  # still valid, but no longer the level the population stored
        return picks

    with pytest.raises(PluginError, match="selection 'm:moves_goal' changed a stored level"):
        checked_selection(moves_goal, "m:moves_goal")(pop, 2, np.random.default_rng(0))


STOPPER = """
import numpy as np

CALLS = [0]


def fit(rollout, ctx):
    CALLS[0] += 1
    if CALLS[0] == 6:  # past the dry run's call and the first checkpoints
        raise SystemExit(0)
    return np.zeros(len(rollout.levels))
"""


def test_a_plugin_raising_system_exit_mid_run_ends_it_as_an_interruption(tmp_path, monkeypatch, capsys):
    from mlflow.tracking import MlflowClient

    (tmp_path / "inputs_stopper.py").write_text(STOPPER)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    uri = f"sqlite:///{tmp_path}/m.db"
    code, lines, err = cli_error(["run", *SMALL, "--preset", "dr", "--updates", "10", "--checkpoint-interval", "2",
                                  "--fitness", "inputs_stopper:fit", "--tracking-uri", uri], capsys)
    assert code == 130, err
    assert "Traceback" not in err
    stop = [ln for ln in lines if ln.startswith("stopped at update")]
    assert len(stop) == 1 and "fitness 'inputs_stopper:fit' raised SystemExit(0); the cycle it cut is not " \
                              "checkpointed" in stop[0], err
    (run,) = MlflowClient(uri).search_runs([e.experiment_id for e in MlflowClient(uri).search_experiments()])
    assert run.info.status == "KILLED" and "by plugin code: fitness" in run.data.tags["mlflow.note.content"]
    assert sorted(p.name for p in (tmp_path / "checkpoints" / run.info.run_id).iterdir())  # the last good one kept


# ----------------------------------------------------------------------------- checkpoints kept
def test_rotation_keeps_the_newest_n_all_and_the_archived_ones(tmp_path):
    from evo_ued.algorithms import checkpoint as ckpt

    def names():
        return [p.name for p in ckpt.checkpoints(tmp_path)]

    for u in (3, 6, 8, 9, 10):
        (tmp_path / f"ckpt-{u}.pt").write_bytes(b"x")
    assert ckpt.rotate(tmp_path, 0, 0) == [] and len(names()) == 5  # 0 (all): every one kept
    removed = ckpt.rotate(tmp_path, 1, 3)
    assert [p.name for p in removed] == ["ckpt-8.pt"] and names() == ["ckpt-3.pt", "ckpt-6.pt", "ckpt-9.pt", "ckpt-10.pt"]
    assert [p.name for p in ckpt.rotate(tmp_path, 1, 0)] == ["ckpt-3.pt", "ckpt-6.pt", "ckpt-9.pt"]


def test_keeping_and_archiving_are_resumable_and_not_part_of_the_variant():
    from evo_ued.experiments.run_args import parse_run_args

    cfg, _, _ = parse_run_args(["--keep-checkpoints", "all", "--archive-every", "5000"])
    assert (cfg.keep_checkpoints, cfg.archive_every) == (0, 5000)
    assert {"keep_checkpoints", "archive_every"} <= C.RESUMABLE_KEYS
    assert C.variant(cfg) == "accel"
    assert C.apply_overrides(C.preset_config("dr"), {"keep_checkpoints": "all"}, "toml").keep_checkpoints == 0


# ----------------------------------------------------------------------------- friction
def test_third_party_info_logs_are_off_unless_verbose(monkeypatch, capsys):
    import logging

    from evo_ued.common.logs import THIRD_PARTY, quiet_third_party

    for var in ("MLFLOW_LOGGING_LEVEL", "RAY_LOGGER_LEVEL"):
        monkeypatch.delenv(var, raising=False)
    for name in THIRD_PARTY:
        monkeypatch.setattr(logging.getLogger(name), "level", logging.INFO)
    quiet_third_party(verbose=True)
    assert "MLFLOW_LOGGING_LEVEL" not in os.environ and logging.getLogger("alembic").level == logging.INFO
    quiet_third_party()
    assert (os.environ["MLFLOW_LOGGING_LEVEL"], os.environ["RAY_LOGGER_LEVEL"]) == ("WARNING", "warning")
    assert all(logging.getLogger(n).level == logging.WARNING for n in THIRD_PARTY)
    code, _, err = cli_error(["ui", "--verbose", "--port", "0"], capsys)  # --verbose is taken, not an unknown flag
    assert code == 2 and "port must be in 1..65535" in err


def test_the_status_line_shows_lava_tiles_on_lava():
    import io

    from evo_ued.experiments.status import Status

    m = {"levels/train/walls": 0.0, "levels/train/lava": 7.5, "levels/train/shortest_path": 3.0}
    for obstacle, shown in (("lava", "lava 7.5"), ("wall", "walls 0.0")):
        st = Status(total=10, initial=0, mode="lines", every=0, stream=io.StringIO(), obstacle=obstacle)
        st.update(1, m)
        assert shown in st.line() and f"{'walls' if obstacle == 'lava' else 'lava'} " not in st.line()
