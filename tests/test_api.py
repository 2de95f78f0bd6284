"""The notebook API (evo_ued's lazy exports, evo_ued/api.py) and examples/api_tour.ipynb."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "examples" / "api_tour.ipynb"
HEAVY = ("torch", "mlflow", "numba", "scipy", "pandas", "numpy")


def test_import_is_lazy_and_every_export_resolves():
    probe = ("import sys, time\nt = time.perf_counter()\nimport evo_ued\ndt = time.perf_counter() - t\n"
             f"print(sorted(m for m in {HEAVY!r} if m in sys.modules), dt)")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    loaded, seconds = proc.stdout.split("] ")
    assert loaded == "[" and float(seconds) < 2.0  # ~0.05 s; was ~0.5 s when Level (numpy) was imported eagerly
    import evo_ued

    assert set(evo_ued.__all__) == set(evo_ued._EXPORTS) | {"__version__"}
    for name in evo_ued.__all__:
        assert getattr(evo_ued, name) is not None and name in dir(evo_ued)
        if callable(getattr(evo_ued, name)):
            assert getattr(evo_ued, name).__doc__, f"{name} has no docstring"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        evo_ued.nope  # noqa: B018


def test_make_config_is_the_run_flags_and_fails_in_one_line():
    from evo_ued import ConfigError, make_config

    cfg = make_config("dr", updates=3, ppo={"lr": 1e-4}, eval_mazes=["Maze", "SixteenRooms"])
    assert (cfg.preset, cfg.updates, cfg.ppo.lr, cfg.eval_mazes, cfg.replay_prob) == ("dr", 3, 1e-4, "Maze,SixteenRooms", 0.0)
    with pytest.raises(ConfigError, match="unknown config key 'num_env'; allowed: preset, updates"):
        make_config("accel", num_env=4)
    with pytest.raises(ConfigError, match="unknown preset 'poet'; allowed: accel"):
        make_config("poet")


def test_load_metrics_refuses_a_missing_store_and_bad_ids(tmp_path):
    from evo_ued import load_metrics

    with pytest.raises(ValueError, match="does not exist; give the runs' store"):
        load_metrics("0" * 32, tracking_uri=f"sqlite:///{tmp_path}/none.db")
    with pytest.raises(ValueError, match="is not an MLflow run id"):
        load_metrics(["nope"], tracking_uri=f"sqlite:///{tmp_path}/none.db")
    assert not (tmp_path / "none.db").exists()  # reading creates no store


def notebook_code(path: Path) -> str:
    """The notebook's code cells as one script (nbclient and a kernel are not dependencies)."""
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    return "\n\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")


@pytest.mark.slow  # two tiny tracked runs, an evaluation, GIFs: ~37 s alone on a busy 2-core machine (~21 s after
# other tests imported torch and mlflow), too much for a default suite near its budget
def test_the_api_tour_notebook_runs(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient
    from PIL import Image

    from evo_ued import load_metrics

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    ns: dict = {"__name__": "__main__"}
    t0 = time.perf_counter()
    exec(compile(notebook_code(NOTEBOOK), str(NOTEBOOK), "exec"), ns)
    assert time.perf_counter() - t0 < 120
    df, folder, uri, runs = ns["df"], ns["folder"], ns["uri"], ns["runs"]
    assert set(df.run_id) == set(runs.values()) and set(df.key) == {"student/entropy", "eval/mean/solved_rate"}
    assert list(ns["entropy"].columns) == ["accel-s0", "dr-s0"] and list(ns["entropy"].index) == [1, 2]
    assert (folder / "entropy.png").is_file()
    with Image.open(folder / "maze.gif") as im:
        assert im.n_frames == ns["episode"].steps + 1
    client = MlflowClient(uri)
    assert [a.path for a in client.list_artifacts(runs["dr"], "episodes")] == ["episodes/update-000001",
                                                                               "episodes/update-000002"]
    assert [a.path for a in client.list_artifacts(runs["accel"], "episodes")] == ["episodes/update-000002"]
    with pytest.raises(ValueError, match=f"no run {'0' * 32} in"):
        load_metrics([runs["dr"], "0" * 32], tracking_uri=uri)
    with pytest.raises(ValueError, match="logged the metric 'eval/mean/solved'; logged: "):
        load_metrics(runs["dr"], tracking_uri=uri, keys="eval/mean/solved")
    assert not (tmp_path / "runs").exists() and os.listdir(tmp_path) == []  # the tour writes only to its folder
