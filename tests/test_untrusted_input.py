"""Reliability 3: store data never imports code, tracking URIs answer fast, every plugin failure is one
line naming the plugin before the MLflow run exists, bounds on user numbers, errors that say what
happened."""

import errno
import importlib.util
import os
import socket
import sys
import time

import numpy as np
import pytest
from conftest import cli_error

from evo_ued.experiments.sweep import SweepSpec, create_parent

# Proves it was imported: importing it touches a file beside it.
EVIL = "from pathlib import Path\nPath(__file__).with_name('imported').touch()\ndef x(rollout, ctx):\n    return 0\n"


@pytest.fixture
def crafted_sweep(tmp_path, monkeypatch):
    """A store whose sweep parent run's spec names a plugin module (as anyone with write access could)."""
    from mlflow.tracking import MlflowClient

    (tmp_path / "rel26evil.py").write_text(EVIL)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    store = f"sqlite:///{tmp_path}/store.db"
    from evo_ued.tracking.store import client_for

    client = client_for(store)

    def parent(run_args: list[str]) -> str:
        spec = SweepSpec(["accel"], [0], run_args, checkpoint_root=str(tmp_path / "ckpt"))
        return create_parent(client, store, "crafted", spec, "evo-ued sweep (crafted)")[1]

    yield tmp_path, store, parent, MlflowClient(store)
    sys.modules.pop("rel26evil", None)


def test_sweep_resume_never_imports_a_plugin_named_in_the_store(crafted_sweep, capsys):
    root, store, parent, _ = crafted_sweep
    for run_args in (["--fitness", "rel26evil:x"], ["--operators", "add,rel26evil:x"], ["--selection", "rel26evil:x"]):
        code, lines, err = cli_error(["sweep", "--resume", parent(run_args), "--tracking-uri", store], capsys)
        assert code == 2 and len(lines) == 1, err
        assert "a sweep's store is not trusted to import code: pass --trust-plugins" in lines[0], lines[0]
        assert "rel26evil:x" in lines[0]
        assert not (root / "imported").exists()
    # A stored --resume would load (and trust) a checkpoint: refused as in a new sweep's options.
    code, lines, _ = cli_error(["sweep", "--resume", parent(["--resume", "x"]), "--tracking-uri", store], capsys)
    assert code == 2 and "--resume is set by the sweep" in lines[0]


def test_sweep_resume_with_trust_plugins_imports_it(crafted_sweep, capsys):
    root, store, parent, _ = crafted_sweep
    # A missing attribute stops the sweep after the import and before Ray: the import is what is tested.
    code, lines, err = cli_error(["sweep", "--resume", parent(["--fitness", "rel26evil:missing"]), "--trust-plugins",
                                  "--tracking-uri", store], capsys)
    assert (root / "imported").exists()
    assert code == 2 and "has no attribute 'missing'" in lines[0], err


def test_a_malformed_sweep_spec_tag_is_one_line(crafted_sweep, capsys):
    _, store, parent, client = crafted_sweep
    pid = parent([])
    client.set_tag(pid, "sweep.spec", '{"presets": ["accel"], "seeds": [0], "evil": 1}')
    code, lines, err = cli_error(["sweep", "--resume", pid, "--tracking-uri", store], capsys)
    assert code == 2 and len(lines) == 1 and "is not a sweep spec" in lines[0], err


# -- tracking URIs: checked before work, in bounded time ----------------------------------------------

@pytest.fixture
def sockets():
    """(a closed port, a listening socket's port that never accepts nor answers) on 127.0.0.1."""
    with socket.socket() as closed:
        closed.bind(("127.0.0.1", 0))
        closed_port = closed.getsockname()[1]
    with socket.socket() as mute:
        mute.bind(("127.0.0.1", 0))
        mute.listen(8)
        yield closed_port, mute.getsockname()[1]


def test_the_connect_timeout_is_10_s_unless_set(monkeypatch):
    from evo_ued.tracking.uris import connect_timeout

    monkeypatch.delenv("EVO_UED_CONNECT_TIMEOUT", raising=False)
    assert connect_timeout() == 10.0
    monkeypatch.setenv("EVO_UED_CONNECT_TIMEOUT", "-1")
    with pytest.raises(ValueError, match="must be a number of seconds > 0"):
        connect_timeout()


@pytest.mark.parametrize("command", [["run", "--updates", "1"], ["sweep", "--presets", "dr", "--seeds", "0"],
                                     ["eval", "a" * 32]])
def test_an_unreachable_tracking_server_is_one_line_in_bounded_time(tmp_path, monkeypatch, capsys, sockets, command):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EVO_UED_CONNECT_TIMEOUT", "1")
    closed, mute = sockets
    for port, fragment in ((closed, "cannot reach a tracking server (connection refused)"),
                           (mute, "no tracking server answered within 1 s")):
        uri = f"http://127.0.0.1:{port}"
        t0 = time.monotonic()
        code, lines, err = cli_error([*command, "--tracking-uri", uri], capsys)
        assert time.monotonic() - t0 < 5
        assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
        assert f"tracking URI '{uri}': {fragment}" in lines[0], lines[0]
    assert not (tmp_path / "runs").exists()


def test_bad_sqlite_and_database_uris_are_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir").mkdir()
    cases = [("sqlite://", "names no database file; use sqlite:///PATH"),
             ("sqlite:///adir", "names a directory, not a database file"),
             ("postgresql+nodriver://h/db", "is not a database URL SQLAlchemy knows")]
    if importlib.util.find_spec("pymysql") is None:
        cases.append(("mysql+pymysql://u:secret@127.0.0.1/db", "driver, which is not installed: pip install 'PyMySQL'"))
    for uri, fragment in cases:
        code, lines, err = cli_error(["run", "--updates", "1", "--tracking-uri", uri], capsys)
        assert code == 2 and len(lines) == 1 and fragment in lines[0], err
        assert "secret" not in lines[0]


# -- bounds -------------------------------------------------------------------------------------------

def test_cell_configs_equal_each_cell_built_alone(tmp_path):
    from evo_ued.experiments.sweep import cell_config, cell_configs

    spec = SweepSpec(["accel", "dr"], [0, 7, 4294967295], ["--num-envs", "4", "--capacity", "8"],
                     checkpoint_root=str(tmp_path))
    uri = f"sqlite:///{tmp_path}/s.db"
    assert cell_configs(spec, uri, "x") == {c: cell_config(spec, c, uri, "x") for c in spec.cells()}


def test_a_grid_past_the_cap_is_refused_with_its_count_at_once():
    from evo_ued.experiments.sweep import MAX_CELLS, SweepError, parse_seeds

    t0 = time.monotonic()
    with pytest.raises(SweepError, match="names at least 4,000,000,002 seeds; a sweep runs at most 10,000"):
        parse_seeds("5,0-4000000000")
    with pytest.raises(SweepError, match=r"2 presets x 6000 seeds = 12,000 runs"):
        SweepSpec(["accel", "dr"], list(range(6000))).cells()
    assert time.monotonic() - t0 < 1
    assert len(parse_seeds(f"0-{MAX_CELLS - 1}")) == MAX_CELLS


def test_a_view_larger_than_the_grid_is_accepted_up_to_the_largest_level():
    from evo_ued.config import ConfigError, apply_overrides, preset_config, validate

    cfg = apply_overrides(preset_config("accel"), {"grid_size": 7, "view_size": 31}, "test")
    assert validate(cfg).view_size == 31  # evaluated on mazes up to 101x101 with the same view
    with pytest.raises(ConfigError, match=r"'view_size' must be <= 511"):
        validate(apply_overrides(cfg, {"view_size": 513}, "test"))


def test_num_edits_has_the_editors_bound():
    from evo_ued.config import ConfigError, apply_overrides, preset_config, validate
    from evo_ued.operators.editors import edit_paper
    from evo_ued.levels.level import Level

    assert validate(apply_overrides(preset_config("accel"), {"num_edits": 0}, "test")).num_edits == 0
    level = Level.empty(9)
    assert edit_paper(level.copy(), np.random.default_rng(0), num_edits=0)[0] == level  # a copy of its parent
    with pytest.raises(ConfigError, match=r"'num_edits' must be >= 0, got -1"):
        validate(apply_overrides(preset_config("accel"), {"num_edits": -1}, "test"))


# -- errors that say what happened --------------------------------------------------------------------

def _failing_save(monkeypatch, exc):
    from evo_ued.algorithms import checkpoint as ckpt

    def save(obj, fh):
        fh.write(b"partial")
        raise exc

    monkeypatch.setattr(ckpt.torch, "save", save)


@pytest.mark.parametrize("exc", [RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 4416 vs 4304"),
                                 RuntimeError("PytorchStreamWriter failed writing file data/0: file write failed"),
                                 OSError(errno.ENOSPC, "No space left on device")])
def test_a_full_disk_says_disk_full(tmp_path, monkeypatch, exc):
    from evo_ued.algorithms import checkpoint as ckpt

    _failing_save(monkeypatch, exc)
    with pytest.raises(ckpt.CheckpointError) as info:
        ckpt.save({"n": 1}, tmp_path / "ckpt-1.pt")
    assert str(info.value) == f"cannot write checkpoint {tmp_path / 'ckpt-1.pt'}: disk full; the previous checkpoint is kept"
    assert list(tmp_path.iterdir()) == []  # the temp file is removed


def test_a_read_only_file_system_says_read_only(tmp_path, monkeypatch):
    from evo_ued.algorithms import checkpoint as ckpt
    from evo_ued.common import errors

    path = tmp_path / "ckpt-1.pt"
    _failing_save(monkeypatch, OSError(errno.EROFS, "Read-only file system"))
    with pytest.raises(ckpt.CheckpointError, match=rf"^cannot write checkpoint {path}: {tmp_path} is on a read-only "
                                                   "file system; the previous checkpoint is kept$"):
        ckpt.save({"n": 1}, path)
    # torch's short write on a file system turned read-only: the folder's own state decides, not the text.
    _failing_save(monkeypatch, RuntimeError("PytorchStreamWriter failed writing file data/0: file write failed"))
    real = os.statvfs(tmp_path)
    monkeypatch.setattr(errors.os, "statvfs", lambda p: os.statvfs_result(
        (*real[:8], real.f_flag | os.ST_RDONLY, real.f_namemax)))
    with pytest.raises(ckpt.CheckpointError, match=rf"{path}: {tmp_path} is on a read-only file system"):
        ckpt.save({"n": 1}, path)


def test_a_binary_toml_file_is_named(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00binary\x80")
    code, lines, err = cli_error(["run", "--config", "bin.toml"], capsys)
    assert code == 2 and lines == ["evo-ued run: error: bin.toml: not valid TOML (not UTF-8 text: byte 0 is 0xff)"], err
