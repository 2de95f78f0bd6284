"""Runs written by an older evo-ued still work: a run recorded at commit 16a9ead (before the run got its
recorder and the configuration its algorithm settings) resumes from its checkpoint, is listed and
loads through the API, and reports; today's flag names and TOML keys still parse to the same
configuration. The recording and how it was made: tests/data/compat-16a9ead.md."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import tarfile
from pathlib import Path

import pytest

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.algorithms.registry import make_algorithm
from evo_ued.api import list_runs, load_metrics
from evo_ued.cli import main
from evo_ued.config import SECTIONS, RunConfig, from_dict, to_dict
from evo_ued.experiments.run_args import parse_run_args

FIXTURE = Path(__file__).parent / "data" / "compat-16a9ead.tar.gz"
RECORDED_ROOT = "/tmp/fx"   # where the fixture's store was written (its paths are rewritten below)
RUN_ID = "48c675b969aa43a381f810ccb1c4fb03"


def _unpack(tmp: Path) -> str:
    """The fixture's store under ``tmp``, its recorded paths pointed there, its checkpoint given back a
    student and optimizer of the run's own shape; returns the store's URI."""
    with tarfile.open(FIXTURE) as tar:
        tar.extractall(tmp, filter="data")
    db = tmp / "runs" / "mlflow.db"
    con = sqlite3.connect(db)
    with con:
        for table, column in (("runs", "artifact_uri"), ("experiments", "artifact_location"), ("params", "value")):
            con.execute(f"UPDATE {table} SET {column} = replace({column}, ?, ?)", (RECORDED_ROOT, str(tmp)))
    con.close()
    path = tmp / "runs" / "checkpoints" / RUN_ID / "ckpt-4.pt"
    payload = ckpt.load(path)
    fresh = make_algorithm(from_dict(payload["config"])).state_dict()
    payload["loop"]["student"], payload["loop"]["optimizer"] = fresh["student"], fresh["optimizer"]
    ckpt.save(payload, path)
    return f"sqlite:///{db}"


def test_an_old_run_resumes_lists_and_reports(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    uri = _unpack(tmp_path)
    # A store moved since it was written: the resume is told where its checkpoints are now.
    assert main(["run", "--resume", RUN_ID, "--tracking-uri", uri, "--checkpoint-dir", str(tmp_path / "runs" / "checkpoints"),
                 "--updates", "6", "--status-every", "0"]) == 0
    assert (tmp_path / "runs" / "checkpoints" / RUN_ID / "ckpt-6.pt").is_file()

    (row,) = list_runs(tracking_uri=uri)
    assert row["run_id"] == RUN_ID and row["state"] == "FINISHED" and row["variant"].startswith("accel")
    curves = load_metrics(RUN_ID, tracking_uri=uri)
    updates = curves[curves.key == "perf/updates"]
    assert updates.value.max() == 6 and sorted(updates.step) == [1, 2, 3, 4, 5, 6]  # nothing lost or twice
    assert (curves.key == "eval/mean/solved_rate").sum() == 3  # at updates 2, 4 (recorded) and 6 (resumed)

    capsys.readouterr()
    out = tmp_path / "report"
    assert main(["report", RUN_ID, "--tracking-uri", uri, "-o", str(out), "--episodes", "1",
                 "--mazes", "SixteenRooms", "--reps", "20", "--levels", "2"]) == 0
    assert (out / "table.md").read_text(encoding="utf-8").count("ACCEL") >= 1


def test_todays_flags_and_toml_keys_parse_as_before(tmp_path):
    toml = tmp_path / "old.toml"
    toml.write_text('preset = "accel"\nnum_envs = 8\ncapacity = 64\noperators = ["add", "remove"]\n'
                    '[ppo]\nlr = 0.0003\nminibatches = 2\n', encoding="utf-8")
    from_file, _, _ = parse_run_args(["--config", str(toml), "--updates", "10"])
    from_flags, _, _ = parse_run_args(["--preset", "accel", "--num-envs", "8", "--capacity", "64",
                                       "--operators", "add,remove", "--ppo.lr", "0.0003", "--ppo.minibatches", "2",
                                       "--updates", "10"])
    assert to_dict(from_file) == to_dict(from_flags)
    assert from_file.num_envs == 8 and from_file.ppo.lr == 0.0003 and from_file.editor == "random_ops"


def test_an_old_runs_stored_config_reads(tmp_path):
    _unpack(tmp_path)
    stored = json.loads(next((tmp_path / "runs" / "artifacts").rglob("config.json")).read_text(encoding="utf-8"))
    assert from_dict(stored).num_envs == 4


def test_every_setting_is_in_one_section_of_help(capsys):
    placed = [k for keys in SECTIONS.values() for k in keys]
    assert sorted(placed) == sorted(f.name for f in dataclasses.fields(RunConfig) if f.name != "algo")
    with pytest.raises(SystemExit):
        parse_run_args(["--help"])
    out = capsys.readouterr().out
    at = [out.index(f"settings of {title}:") for title in SECTIONS]
    assert at == sorted(at)
    assert at[1] < out.index("  --capacity N", at[0]) < at[2] and at[-3] < out.index("  --ppo.lr X", at[0]) < at[-2]
