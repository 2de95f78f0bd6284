"""evo_ued.tracking.ui: a real `mlflow server` over a temporary SQLite store, started and fully stopped."""

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from evo_ued.tracking.ui import _group_members, start_ui, stop_ui, ui_command, ui_env
from evo_ued.tracking.uiview import CURVES, GROUP_BY, IMAGE_KEY, LEVELS_VIEW_TAG, TITLES, VIEW_TAG, ensure_saved_view


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _experiments(port: int) -> list[str]:
    url = f"http://127.0.0.1:{port}/api/2.0/mlflow/experiments/search?max_results=100"
    with urllib.request.urlopen(url, timeout=10) as r:
        return [e["name"] for e in json.load(r)["experiments"]]


def _server_pids(port: int) -> list[int]:
    """Live processes whose command line is an mlflow server on `port`."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if b"mlflow" in b" ".join(cmd) and str(port).encode() in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def _listen_addresses(port: int) -> list[str]:
    """Hex IPv4 addresses listening on `port` (from /proc/net/tcp, state 0A = LISTEN)."""
    rows = [ln.split() for ln in Path("/proc/net/tcp").read_text().splitlines()[1:]]
    return sorted({r[1].split(":")[0] for r in rows if r[3] == "0A" and r[1].endswith(f":{port:04X}")})


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    # The server creates and migrates the db itself: no second migration in the test process.
    root = tmp_path_factory.mktemp("ui")
    return f"sqlite:///{root}/mlflow.db", root


def _post(port: int, endpoint: str, body: dict) -> dict:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}/api/2.0/mlflow/{endpoint}",
        data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}, method="POST",
    )
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.load(r)


def test_command_and_env_for_a_local_store(tmp_path):
    cmd = ui_command(f"sqlite:///{tmp_path}/m.db", port=5123)
    assert cmd[1:4] == ["-m", "mlflow", "server"]
    assert cmd[cmd.index("--host") + 1] == "127.0.0.1" and cmd[cmd.index("--port") + 1] == "5123"
    assert cmd[cmd.index("--default-artifact-root") + 1] == (tmp_path / "artifacts").as_uri()
    assert ui_env()["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] == "false"


def test_busy_port_is_a_clear_error(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ValueError, match=f"cannot serve the UI on 127.0.0.1:{port}"):
            start_ui(f"sqlite:///{tmp_path}/m.db", port=port)
    with pytest.raises(ValueError, match="port must be"):
        start_ui(f"sqlite:///{tmp_path}/m.db", port=70000)


def _check_view(tag_value: str) -> None:
    """The saved view as MLflow's page reads it: titled cards, solved rate on [0, 1], runs grouped by algorithm."""
    state = json.loads(json.loads(tag_value)["state"])
    lines = {c["metricKey"]: c for c in state["compareRunCharts"] if c["type"] == "LINE"}
    assert list(lines) == list(CURVES)
    assert lines["eval/mean/solved_rate"]["displayName"] == "Held-out solved rate"
    assert lines["levels/train/walls"]["displayName"] == "Training levels: walls"
    assert all(len(c["displayName"]) <= 30 for c in lines.values())  # what a card shows of its title
    assert all(c["displayName"] == TITLES[k] != k for k, c in lines.items())  # no raw metric key as a title
    # The one card field that makes MLflow 3.18 title a one-metric chart by its displayName; its type
    # must not be the system-metric charts' own ("node", "gpu"), or they would claim the card.
    assert all(c["nodeLevelSystemMetricConfiguration"] == {"metric": k, "type": "evo-ued"} for k, c in lines.items())
    assert lines["eval/mean/solved_rate"]["range"] == {"yMin": 0, "yMax": 1.05}
    assert lines["eval/mean/return"]["range"] == {"yMin": 0, "yMax": 1.05}  # a return is in [0, 1] too
    assert lines["levels/train/walls"]["range"] == {}  # counts autorange
    # MLflow's RunsGroupByConfig: the mean over each variant's seeds (the chart adds the min-max band).
    assert state["groupBy"] == GROUP_BY == {"aggregateFunction": "average",
                                            "groupByKeys": [{"mode": "tag", "groupByData": "variant"}]}
    assert state["useGroupedValuesInCharts"] is True


def _check_levels_view(tag_value: str) -> None:
    """The levels view: the fittest levels' images with the runs ungrouped (grouped, MLflow shows none)."""
    envelope = json.loads(tag_value)
    state = json.loads(envelope["state"])
    assert envelope["name"] == "evo-ued levels"
    [card] = state["compareRunCharts"]
    assert card["type"] == "IMAGE" and card["imageKeys"] == [IMAGE_KEY] and card["step"] == 3
    assert state["groupBy"] is None
    assert state["compareRunSections"][0]["columns"] == 1  # the grid across the page, not a third of it


def test_start_serve_and_stop_leaves_no_process(store, tmp_path):
    uri, root = store
    port = _free_port()
    with open(tmp_path / "server.log", "wb") as log:
        proc = start_ui(uri, port=port, output=log)
        pgid = os.getpgid(proc.pid)
        try:
            assert pgid == proc.pid != os.getpgid(0)  # its own group, not ours
            exp_id = _post(port, "experiments/create", {"name": "maze13-accel"})["experiment_id"]
            assert sorted(_experiments(port)) == ["Default", "maze13-accel"]  # before the tracker adds one
            with urllib.request.urlopen(
                f"http://127.0.0.1:{port}/api/2.0/mlflow/experiments/get?experiment_id={exp_id}", timeout=10
            ) as r:
                exp = json.load(r)["experiment"]
            # --default-artifact-root: UI-created experiments keep artifacts beside the db.
            assert exp["artifact_location"] == f"{(root / 'artifacts').as_uri()}/{exp_id}"
            assert _listen_addresses(port) == ["0100007F"]  # 127.0.0.1 only, not 0.0.0.0
            # A tracking server URI works like the local store.
            from evo_ued.tracking.tracker import Tracker

            server = f"http://127.0.0.1:{port}"
            tr = Tracker.start(server, "via-server", params={"ppo": {"lr": 1e-4}}, tags={"algorithm": "ACCEL"})
            tr.log_metrics({"student/return": 0.5}, step=3)
            tr.finish("FINISHED")
            from mlflow.tracking import MlflowClient

            run = MlflowClient(server).get_run(tr.run_id)
            assert run.data.params["ppo.lr"] == "0.0001" and run.data.metrics["student/return"] == 0.5
            assert run.info.status == "FINISHED"
            # The saved view, written through the server and read back as the UI reads it (REST).
            assert ensure_saved_view(MlflowClient(server), exp_id, image_step=3)
            with urllib.request.urlopen(
                f"http://127.0.0.1:{port}/api/2.0/mlflow/experiments/get?experiment_id={exp_id}", timeout=10
            ) as r:
                tags = {t["key"]: t["value"] for t in json.load(r)["experiment"]["tags"]}
            _check_view(tags[VIEW_TAG])
            _check_levels_view(tags[LEVELS_VIEW_TAG])
        finally:
            stop_ui(proc)
    assert proc.returncode is not None
    assert _group_members(pgid) == []
    with pytest.raises(ProcessLookupError):
        os.killpg(pgid, 0)
    assert _server_pids(port) == []


SERVE = "import sys; from evo_ued.tracking.ui import serve_ui; sys.exit(serve_ui(sys.argv[1], port=int(sys.argv[2])))"


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_serve_ui_stops_everything_on_signal(store, sig):
    uri, _ = store
    port = _free_port()
    p = subprocess.Popen(
        [sys.executable, "-c", SERVE, uri, str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
        # As a shell starts a background job (`evo-ued ui &`): SIGINT ignored, which the child inherits.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        line = p.stdout.readline()  # printed once the server answers
        assert f"http://127.0.0.1:{port}" in line
        assert "Default" in _experiments(port)
        assert _server_pids(port)
        p.send_signal(sig)
        assert p.wait(timeout=60) == 0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while _server_pids(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _server_pids(port) == []


class _Images:
    """A Tracker stand-in that keeps the logged images."""

    def __init__(self) -> None:
        self.series: list[tuple[np.ndarray, str, int]] = []
        self.files: list[str] = []

    def log_image(self, rgb: np.ndarray, key: str, step: int) -> None:
        self.series.append((rgb, key, step))

    def log_image_file(self, rgb: np.ndarray, artifact_file: str) -> None:
        self.files.append(artifact_file)


def test_level_grid_cells_and_caption():
    from evo_ued import Level
    from evo_ued.config import preset_config
    from evo_ued.experiments.run import _log_top_levels, top_levels_caption
    from evo_ued.levels.individual import make_individual, set_fitness
    from evo_ued.levels.render import GRID_TILE, render_grid, render_level

    levels = [make_individual(Level.empty(9), uid=i) for i in range(4)]
    for i, ind in enumerate(levels):
        set_fitness(ind, 0.25 * i)
    loop = type("Loop", (), {"updates": 6, "top_levels": lambda self, k: levels[:k]})()
    cfg = dataclasses.replace(preset_config("accel"), image_count=4)
    tracker = _Images()
    _log_top_levels(tracker, loop, cfg)  # type: ignore[arg-type]
    (grid, key, step), = tracker.series
    assert (key, step, tracker.files) == ("levels/top_fitness", 6, ["levels/top_fitness/step-000006.png"])
    caption = top_levels_caption("ACCEL", "pvl", 6, 4)
    assert "PVL (positive value loss)" in caption and "above each level" in caption
    assert top_levels_caption("PAIRED", "pvl", 6, 4).count("adv. reward") == 1
    # >= 16 px a cell: the level's own drawing sits in the grid at GRID_TILE px a cell.
    assert GRID_TILE >= 16
    tile = render_level(levels[0], GRID_TILE)
    assert tile.shape[:2] == (9 * GRID_TILE, 9 * GRID_TILE)
    # The caption is a text band on top of the plain labelled grid (its text drawn: dark pixels).
    plain = render_grid(levels, labels=["0.000", "0.250", "0.500", "0.750"])
    band = grid.shape[0] - plain.shape[0]
    assert band >= 24 and np.array_equal(grid[band:], plain) and (grid[:band] < 128).any()
    gap, label_h = GRID_TILE // 2, 12
    y0 = band + gap + label_h
    assert np.array_equal(grid[y0:y0 + tile.shape[0], gap:gap + tile.shape[1]], tile)
