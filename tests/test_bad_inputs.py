"""Every bad input of bench/bad_input_cases.py, in-process: exit status 2, one line on stderr, no
traceback, and no MLflow run created (an existing store stays empty, a new one is never made)."""

import socket
import sys
from pathlib import Path

import pytest
from conftest import cli_error

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bad_input_cases import CASES, SMALL, case_args, make_world  # noqa: E402


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    places = make_world(root)
    sys.path.insert(0, str(root))
    with socket.socket() as closed:
        closed.bind(("127.0.0.1", 0))
        places["closed"] = closed.getsockname()[1]
    with socket.socket() as mute:  # listens, never accepts nor answers
        mute.bind(("127.0.0.1", 0))
        mute.listen(1)
        places["port"] = mute.getsockname()[1]
        yield root, places
    sys.path.remove(str(root))


@pytest.mark.parametrize("args, fragment", CASES, ids=[" ".join(a).replace(" ".join(SMALL), "SMALL")[:80] for a, _ in CASES])
def test_bad_input_is_one_clean_line_and_creates_no_run(world, monkeypatch, capsys, args, fragment):
    from mlflow.tracking import MlflowClient

    root, places = world
    store = places["store"]
    new = root / "new" / "never.db"
    args = case_args(args, places)
    monkeypatch.chdir(root)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("EVO_UED_CONNECT_TIMEOUT", "1")  # the default 10 s, shortened for the suite
    monkeypatch.setenv("EVO_UED_STORE_WAIT", "1")       # the default 60 s for a busy store, likewise
    code, lines, err = cli_error(args, capsys)
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"evo-ued {args[0]}: error: ") and fragment in lines[0], lines[0]
    assert "weights_only" not in err  # never torch's advice to load unsafely
    assert MlflowClient(store).search_runs([e.experiment_id for e in MlflowClient(store).search_experiments()]) == []
    assert not new.exists() and not (root / "new").exists()
    assert not (root / "imported").exists()  # the checkpoint's or the store's plugin was not imported
