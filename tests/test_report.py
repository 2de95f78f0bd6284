"""`evo-ued report` on a real tiny sweep: every file, a table equal to a computation by hand from the
stored metrics, figures of the expected size, and everything logged to the sweep's parent run."""

import csv
import re

import numpy as np
import pytest
from scipy.stats import trim_mean

from conftest import evo_cli
from evo_ued.cli.report import FILES

# Final evaluations logged by hand into three of the four runs (varied numbers, so the statistics
# are checked on spread-out values, not on a barely trained student's zeros); the fourth run, dr
# seed 1, has none and is evaluated by the report from its newest checkpoint.
INJECTED = {("accel", "0"): (0.9, 0.6), ("accel", "1"): (0.7, 0.8), ("dr", "0"): (0.2, 0.5)}
MAZES = ("SixteenRooms", "Maze")


@pytest.fixture(scope="module")
def report(cluster_sweep, tmp_path_factory):
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    tmp, uri, sweep_id, _ = cluster_sweep
    client = MlflowClient(uri)
    for r in client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'"):
        values = INJECTED.get((r.data.tags["preset"], r.data.tags["seed"]))
        if values:
            client.log_batch(r.info.run_id, metrics=[Metric(f"eval/final/{m}/solved_rate", v, 0, 3)
                                                     for m, v in zip(MAZES, values)])
    out = tmp_path_factory.mktemp("report")
    proc = evo_cli(["report", sweep_id, "-o", str(out / "rep"), "--tracking-uri", uri, "--mazes", ",".join(MAZES),
                    "--episodes", "10", "--reps", "300", "--levels", "4"], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-4000:]
    (out / "stderr.txt").write_text(proc.stderr)
    return out / "rep", uri, sweep_id


def test_report_says_what_it_evaluates(report):
    out, _, _ = report
    lines = [ln for ln in (out.parent / "stderr.txt").read_text().splitlines() if ln.startswith("[report]")]
    runs = [ln for ln in lines if re.match(r"\[report\] \d/4 (ACCEL|DR) s[01] \([0-9a-f]{8}\): final scores \.\.\. "
                                          r"\d\.\d{3} mean solved, \d+ s$", ln)]
    assert len(runs) == 4 and lines[-1] == "[report] tables and figures ..."
    # The three injected runs report their logged scores; dr seed 0's mean is (0.2 + 0.5) / 2.
    assert any(ln.startswith("[report]") and " DR s0 " in ln and "0.350 mean solved" in ln for ln in runs)


def _stored_scores(uri, sweep_id):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    kids = client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'")
    by = {}
    for r in sorted(kids, key=lambda r: r.data.params["seed"]):
        by.setdefault(r.data.tags["algorithm"], []).append(
            [r.data.metrics[f"eval/final/{m}/solved_rate"] for m in MAZES])
    return {k: np.array(v) for k, v in by.items()}


def test_report_writes_every_file_and_logs_them_to_the_sweep(report):
    from mlflow.tracking import MlflowClient

    out, uri, sweep_id = report
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    logged = {a.path.split("/")[-1] for a in MlflowClient(uri).list_artifacts(sweep_id, "report")}
    assert set(FILES) <= logged
    md = (out / "report.md").read_text()
    assert "evo-ued sweep --presets accel,dr" in md and (out / "table.md").read_text() in md
    for name in FILES[2:6]:
        assert f"({name})" in md
    assert len(re.findall(r"\| (ACCEL|DR) \| (accel|dr) \| [01] \| `[0-9a-f]{32}` \| FINISHED \| 3 \|", md)) == 4


def test_table_equals_a_computation_by_hand(report):
    out, uri, sweep_id = report
    scores = _stored_scores(uri, sweep_id)
    assert set(scores) == {"ACCEL", "DR"} and all(s.shape == (2, 2) for s in scores.values())
    assert scores["ACCEL"].tolist() == [[0.9, 0.6], [0.7, 0.8]] and scores["DR"][0].tolist() == [0.2, 0.5]
    rows = {(r["method"], r["row"]): r for r in csv.DictReader(open(out / "table.csv"))}
    assert len(rows) == 2 * 5 + 1

    def val(method, row, col="value"):
        return float(rows[(method, row)][col])

    for method, s in scores.items():
        n = len(s)
        for j, maze in enumerate(MAZES):
            assert val(method, maze) == pytest.approx(s[:, j].mean(), abs=1e-6)
            assert val(method, maze, "se") == pytest.approx(s[:, j].std(ddof=1) / np.sqrt(n), abs=1e-6)
        per_run = s.mean(axis=1)
        assert val(method, "mean") == pytest.approx(per_run.mean(), abs=1e-6)
        assert val(method, "mean", "se") == pytest.approx(per_run.std(ddof=1) / np.sqrt(n), abs=1e-6)
        assert val(method, "IQM") == pytest.approx(trim_mean(s.ravel(), 0.25), abs=1e-6)
        assert val(method, "optimality gap") == pytest.approx(1 - np.minimum(s, 1).mean(), abs=1e-6)
        for stat in ("IQM", "optimality gap"):
            assert val(method, stat, "ci_low") <= val(method, stat) + 1e-9 <= val(method, stat, "ci_high") + 2e-9
    a, d = scores["ACCEL"], scores["DR"]
    # P(ACCEL > DR): per maze, the share of (ACCEL run, DR run) pairs where ACCEL is higher (ties count
    # half), averaged over mazes.
    poi = np.mean([np.mean([(x > y) + 0.5 * (x == y) for x in a[:, j] for y in d[:, j]]) for j in range(2)])
    assert val("DR", "P(ACCEL > method)") == pytest.approx(poi, abs=1e-6)
    assert 0 <= val("DR", "P(ACCEL > method)", "ci_low") <= poi + 1e-9 <= val("DR", "P(ACCEL > method)", "ci_high") + 2e-9
    md = (out / "table.md").read_text().splitlines()
    assert md[0] == "| | ACCEL (n=2) | DR (n=2) |"
    maze = next(l for l in md if l.startswith("| Maze |"))
    assert maze == f"| Maze | {a[:, 1].mean():.2f} ± {a[:, 1].std(ddof=1) / np.sqrt(2):.2f} | " \
                   f"{d[:, 1].mean():.2f} ± {d[:, 1].std(ddof=1) / np.sqrt(2):.2f} |"


def test_a_run_without_a_final_evaluation_is_evaluated_from_its_checkpoint(report):
    from mlflow.tracking import MlflowClient

    out, uri, sweep_id = report
    client = MlflowClient(uri)
    kids = client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'")
    for r in kids:
        for m in MAZES:
            hist = client.get_metric_history(r.info.run_id, f"eval/final/{m}/solved_rate")
            assert [h.step for h in hist] == [3]  # injected, or logged back by the report at the last update
            if (r.data.tags["preset"], r.data.tags["seed"]) == ("dr", "1"):
                assert hist[0].value in [k / 10 for k in range(11)]  # 10 episodes


def test_figures_are_nonempty_images_of_the_expected_size(report):
    from PIL import Image

    out, _, _ = report
    expected = {"fig1_solved_rate.png": (800, 450), "fig2_complexity.png": (1500, 420),
                "fig3_per_maze.png": (900, 480), "fig4_levels.png": (160 * 4 + 40, 190 * 2)}
    for name, size in expected.items():
        img = Image.open(out / name)
        assert img.format == "PNG" and img.size == size, (name, img.size)
        px = np.asarray(img.convert("RGB"))
        assert px.std() > 10 and len(np.unique(px.reshape(-1, 3), axis=0)) > 20, name  # drawn, not blank
    # Each method keeps its colour: ACCEL's vermilion is in every curve and bar figure.
    for name in ("fig1_solved_rate.png", "fig2_complexity.png", "fig3_per_maze.png"):
        px = np.asarray(Image.open(out / name).convert("RGB")).reshape(-1, 3)
        assert (np.abs(px.astype(int) - (0xD5, 0x5E, 0x00)).sum(axis=1) < 10).any(), name


def test_report_bad_target_is_one_line(cluster_sweep, tmp_path):
    tmp, uri, _, _ = cluster_sweep
    proc = evo_cli(["report", "no-such-thing", "-o", str(tmp_path / "x"), "--tracking-uri", uri], cwd=tmp)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("evo-ued report: error: 'no-such-thing' is neither")


def test_complexity_follows_the_levels_each_method_trains_on(report):
    # ACCEL replays its population; DR trains on its generated batches only (its curated population
    # is never played), so its curve is levels/new/*, not population/*.
    from mlflow.tracking import MlflowClient

    from evo_ued.experiments import report as R
    from evo_ued.cli.report import complexity

    _, uri, sweep_id = report
    client = MlflowClient(uri)
    kids = client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'")
    for run in kids:
        walls = complexity(client, [R.record(client, run)])["population/walls_mean"][0]
        key = "levels/new/walls" if run.data.tags["preset"] == "dr" else "population/walls_mean"
        assert walls and walls == R.metric_curve(client, run.info.run_id, key), (run.data.tags["preset"], key)
