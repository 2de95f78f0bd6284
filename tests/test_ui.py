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
from evo_ued.tracking.uiview import (CURVES, GROUP_BY, IMAGE_KEY, LEVELS_VIEW_TAG, TITLES, VIEW_TAG, ensure_saved_view,
                                     saved_view_tag)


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
    # MLflow's RunsGroupByConfig: the table groups the runs by variant ...
    assert state["groupBy"] == GROUP_BY == {"aggregateFunction": "average",
                                            "groupByKeys": [{"mode": "tag", "groupByData": "variant"}]}
    # ... while the charts draw every run in its own colour: a group's colour is MLflow's hash of its name.
    assert state["useGroupedValuesInCharts"] is False
    # Every run, not MLflow's default first 10, in the charts and in each card.
    assert state["runsHiddenMode"] == "SHOW_ALL" and all(c["runsCountToCompare"] >= 50 for c in lines.values())
    # The table's first columns say which variant and seed, how far it got, and the held-out solved rate.
    assert state["selectedColumns"][:5] == ["tags.`variant`", "params.`seed`", "metrics.`perf/updates`",
                                            "params.`updates`", "metrics.`eval/mean/solved_rate`"]


def _check_levels_view(tag_value: str) -> None:
    """The levels view: the fittest levels' images with the runs ungrouped (grouped, MLflow shows none)."""
    envelope = json.loads(tag_value)
    state = json.loads(envelope["state"])
    assert envelope["name"] == "evo-ued levels"
    [card] = state["compareRunCharts"]
    assert card["type"] == "IMAGE" and card["imageKeys"] == [IMAGE_KEY] and card["step"] == 3
    assert card["runsCountToCompare"] >= 50 and state["runsHiddenMode"] == "SHOW_ALL"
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
            # `evo-ued ui` opens on the experiment with evo-ued's views (not "via-server", which has none).
            from evo_ued.tracking.ui import comparison_experiment

            assert comparison_experiment(MlflowClient(server)) == (exp_id, "maze13-accel")
            with pytest.raises(ValueError, match="--experiment 'nope' is not in this store .*'maze13-accel'"):
                comparison_experiment(MlflowClient(server), "nope")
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
    from evo_ued.algorithms.registry import describe
    from evo_ued.experiments.recorder import Recorder, levels_caption
    from evo_ued.levels.individual import make_individual, set_fitness
    from evo_ued.levels.render import GRID_TILE, render_grid, render_level

    levels = [make_individual(Level.empty(9), uid=i) for i in range(4)]
    for i, ind in enumerate(levels):
        set_fitness(ind, 0.25 * i)
    loop = type("Loop", (), {"updates": 6, "top_levels": lambda self, k: levels[:k]})()
    cfg = dataclasses.replace(preset_config("accel"), image_count=4)
    tracker = _Images()
    rec = Recorder.__new__(Recorder)  # only what drawing the levels reads
    rec.cfg, rec.algo, rec.tracker, rec.desc = cfg, loop, tracker, describe(cfg)
    rec._log_top_levels()
    (grid, key, step), = tracker.series
    assert (key, step, tracker.files) == ("levels/top_fitness", 6, ["levels/top_fitness/step-000006.png"])
    caption = levels_caption(describe(cfg), 6, 4)
    assert "PVL (positive value loss)" in caption and "fittest levels of the population" in caption
    assert "above each level" in caption
    paired = levels_caption(describe(preset_config("paired")), 6, 4)
    assert paired.count("adv. reward") == 1 and "the adversary scored highest" in paired
    assert "not on these" in levels_caption(describe(preset_config("dr")), 6, 4)
    from evo_ued.algorithms.contract import Description

    assert levels_caption(Description("X"), 6, 4) == ("Update 6: its 4 top levels. Number above each level: the score "
                                                      "it is ranked by.")  # an algorithm that names no score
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


def test_every_variant_of_an_experiment_gets_its_own_colour():
    from evo_ued.common.palette import METHOD_COLOURS
    from evo_ued.tracking.uiview import SPARE_COLOURS, base_colour, run_color, variant_colour

    # The order runs of a study arrive in: each method's first variant takes the method's colour.
    arrivals = [("accel", "ACCEL"), ("plr-robust", "PLR-robust"), ("dr", "DR"), ("accel+fitness=maxmc", "ACCEL"),
                ("accel+fitness=oracle_regret", "ACCEL"), ("lava-plr", "PLR-robust"), ("paired", "PAIRED"),
                ("accel", "ACCEL")]  # a second seed of a variant keeps its colour
    taken: dict[str, str] = {}
    for v, algorithm in arrivals:
        c = variant_colour(v, algorithm, taken)
        assert taken.get(v, c) == c
        taken[v] = c
    assert taken["accel"] == METHOD_COLOURS["ACCEL"] and taken["plr-robust"] == METHOD_COLOURS["PLR-robust"]
    assert taken["dr"] == METHOD_COLOURS["DR"] and taken["paired"] == METHOD_COLOURS["PAIRED"]
    assert taken["accel+fitness=maxmc"] == SPARE_COLOURS[0] and taken["lava-plr"] == SPARE_COLOURS[2]
    assert len(set(taken.values())) == len(taken)  # no two variants share a colour
    # Sixteen variants of one method: all distinct; a seed's shade maps back to its variant's colour.
    many: dict[str, str] = {}
    for i in range(16):
        many[f"accel+num_edits={i}"] = variant_colour(f"accel+num_edits={i}", "ACCEL", many)
    assert len(set(many.values())) == 16
    for base in set(many.values()):
        shades = {run_color(base, seed) for seed in range(3)}
        assert len(shades) == 3 and {base_colour(s) for s in shades} == {base}
    assert base_colour("#123456") is None  # a colour a user picked: not one of ours


def test_saved_views_are_upgraded_only_where_nobody_saved_them():
    from evo_ued.tracking.uiview import _ours_unedited, _same_layout

    current = saved_view_tag(image_step=5)
    assert _ours_unedited(current, "evo-ued curves") and _same_layout(current, False, 5)
    old = json.loads(current)
    state = json.loads(old["state"])
    state["useGroupedValuesInCharts"], state["runsHiddenMode"] = True, "FIRST_10_RUNS"  # what evo-ued wrote before
    old["state"] = json.dumps(state)
    assert _ours_unedited(json.dumps(old), "evo-ued curves") and not _same_layout(json.dumps(old), False, 5)
    edited = {**old, "updatedAt": old["createdAt"] + 1}  # MLflow moves updatedAt when a user saves the view
    assert not _ours_unedited(json.dumps(edited), "evo-ued curves")
    # The image card's step is the first run's budget: another budget is the same layout, not a rewrite.
    assert _same_layout(saved_view_tag(image_step=7, levels=True), True, 20000)


def test_ui_prints_and_opens_the_comparison_view(monkeypatch):
    from evo_ued.tracking import ui
    from evo_ued.tracking.uiview import comparison_url

    url = comparison_url("http://127.0.0.1:5000", "7")
    assert url == ("http://127.0.0.1:5000/#/experiments/7/runs?workflowType=machine_learning"
                   "&viewStateShareKey=evo-ued-curves&compareRunsMode=CHART")
    first, levels, hint = ui.ui_lines("http://127.0.0.1:5000", ("7", "evo-ued"), "sqlite:///x.db")
    assert url in first and "evo-ued-levels" in levels and "'Model training'" in hint
    assert "no evo-ued run" in ui.ui_lines("http://127.0.0.1:5000", None, "sqlite:///x.db")[1]
    # No display on Linux: no browser is opened (and a console browser never takes over the terminal).
    opened = []
    monkeypatch.setattr(ui.webbrowser, "open", lambda u, new=0: opened.append(u) or True)
    monkeypatch.setattr(ui.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert ui.open_in_browser(url) is False and opened == []
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(ui.webbrowser, "get", lambda: ui.webbrowser.GenericBrowser("lynx"))
    assert ui.open_in_browser(url) is False and opened == []
    monkeypatch.setattr(ui.webbrowser, "get", lambda: ui.webbrowser.BackgroundBrowser("firefox"))
    assert ui.open_in_browser(url) is True and opened == [url]


def test_image_marks_cover_a_run_shorter_than_the_interval():
    from evo_ued.experiments.recorder import image_marks

    assert image_marks(700, 1000) == {175, 350, 525}  # the README's reproduction: 3 grids and the end
    assert image_marks(20000, 1000) == {5000, 10000, 15000}  # besides every 1000
    assert image_marks(2, 1000) == {1} and image_marks(1, 1000) == set()  # the end is logged by the end
    assert image_marks(700, 0) == set()  # --image-interval 0: no images at all


def test_the_browser_colour_check_sees_a_clash_and_an_undrawn_run():
    # docs/ui_screenshots.py's check of what a browser drew, on a picture made here (no browser needed).
    import io

    from conftest import bench_module
    from PIL import Image

    shots = bench_module("../docs/ui_screenshots.py")
    img = np.full((60, 200, 3), 255, np.uint8)
    img[10:13, 10:190] = (0xD5, 0x5E, 0x00)  # ACCEL's line
    img[30:33, 10:190] = (0x00, 0x72, 0xB2)  # PLR-robust's line
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    png = buf.getvalue()
    headers = ["variant", "seed", "perf/updates", "eval/mean/solved_rate"]
    strokes = ["rgb(213, 94, 0)", "rgb(0, 114, 178)"]
    good = {"accel": {"accel-s0": "#D55E00"}, "plr-robust": {"plr-robust-s0": "#0072B2"}}
    assert shots.check(good, png, strokes, headers) == []
    clash = {"accel": {"accel-s0": "#D55E00"}, "plr-robust": {"plr-robust-s0": "#D55E00"}}
    assert any("share the colour #d55e00" in p for p in shots.check(clash, png, strokes, headers))
    undrawn = {**good, "dr": {"dr-s0": "#009E73"}}
    problems = shots.check(undrawn, png, strokes, headers)
    assert "no chart line has the run colour #009E73" in problems
    assert any("#009E73 covers 0 pixels" in p for p in problems)
    assert shots.check(good, png, strokes, headers[1:]) == ["the runs table has no 'variant' column"]
