"""`evo-ued report` on a real tiny sweep: every file, a table equal to a computation by hand from the
stored metrics, publication figures (PDF and 300-dpi PNG, labelled axes, a legend each, n on them),
the paper's numbers under `--paper`, and everything logged to the sweep's parent run."""

import csv
import math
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
                    "--episodes", "10", "--reps", "300", "--levels", "4", "--paper"], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-4000:]
    (out / "stderr.txt").write_text(proc.stderr)
    (out / "stdout.txt").write_text(proc.stdout)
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
    for name in FILES[2:-1]:  # each figure's PNG is shown and its PDF linked
        assert f"({name})" in md
    assert len(re.findall(r"\| (ACCEL|DR) \| (accel|dr) \| [01] \| `[0-9a-f]{32}` \| FINISHED \| 3 \|", md)) == 4


def test_table_equals_a_computation_by_hand(report):
    out, uri, sweep_id = report
    scores = _stored_scores(uri, sweep_id)
    assert set(scores) == {"ACCEL", "DR"} and all(s.shape == (2, 2) for s in scores.values())
    assert scores["ACCEL"].tolist() == [[0.9, 0.6], [0.7, 0.8]] and scores["DR"][0].tolist() == [0.2, 0.5]
    rows = {(r["method"], r["row"]): r for r in csv.DictReader(open(out / "table.csv"))}
    assert len(rows) == 2 * 5 + 1  # 2 of Table 3's 12 mazes: no row of the mean over the paper's mazes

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


def test_figures_are_pdf_and_300_dpi_png_of_the_expected_size(report):
    from PIL import Image

    out, _, _ = report
    # Inches x 300 dpi: fig3 is 9 in wide for 2 mazes, fig4 7.5 in for 4 levels a row, 1.9 in a method.
    expected = {"fig1_solved_rate": (2400, 1350), "fig2_complexity": (4500, 1320),
                "fig3_per_maze": (2700, 1440), "fig4_levels": (2250, 1500)}
    for name, size in expected.items():
        img = Image.open(out / f"{name}.png")
        assert img.format == "PNG" and img.size == size, (name, img.size)
        assert all(d >= 299.5 for d in img.info["dpi"]), (name, img.info.get("dpi"))
        px = np.asarray(img.convert("RGB"))
        # Drawn, not blank (colours counted on every 4th pixel a side: np.unique over 6M pixels takes seconds).
        assert px.std() > 10 and len(np.unique(px[::4, ::4].reshape(-1, 3), axis=0)) > 20, name
        pdf = (out / f"{name}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF-") and b"/CreationDate" not in pdf, name
        if name != "fig4_levels":  # curves and bars are vector: no raster image in the PDF
            assert b"/Subtype /Image" not in pdf, name
    # Each method keeps its colour: ACCEL's vermilion is in every curve and bar figure.
    for name in ("fig1_solved_rate", "fig2_complexity", "fig3_per_maze"):
        px = np.asarray(Image.open(out / f"{name}.png").convert("RGB")).reshape(-1, 3)
        assert (np.abs(px.astype(int) - (0xD5, 0x5E, 0x00)).sum(axis=1) < 10).any(), name


@pytest.fixture(scope="module")
def built(report, tmp_path_factory):
    """The same report built in-process without --paper: the saved Figure objects, to read back."""
    from argparse import Namespace

    from mlflow.tracking import MlflowClient

    from evo_ued.experiments import report as R
    from evo_ued.cli.report import build

    _, uri, sweep_id = report
    client = MlflowClient(uri)
    runs, parent = R.collect(client, [sweep_id])
    out = tmp_path_factory.mktemp("built")
    ns = Namespace(episodes=10, seed=0, reps=300, baseline="ACCEL", levels=4, paper=False, group_by=None, label=[])
    _, figs = build(client, uri, runs, parent, list(MAZES), ns, out, ["report", sweep_id])
    return out, figs


def _legend_texts(fig):
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()] + list(fig.legends)
    return [t.get_text() for lg in legends for t in lg.get_texts()]


def test_every_figure_has_labelled_axes_with_units_and_a_legend(built):
    out, figs = built
    assert sorted(figs) == ["fig1_solved_rate", "fig2_complexity", "fig3_per_maze", "fig4_levels"]
    for name in ("fig1_solved_rate", "fig2_complexity", "fig3_per_maze"):
        for ax in figs[name].axes:
            # a unit in parentheses on both axes: "student updates (PPO updates)", "... (fraction of episodes)"
            assert re.search(r"\(.+\)$", ax.get_xlabel()) or ax.get_xlabel() == "held-out maze", (name, ax.get_xlabel())
            assert re.search(r"\(.+\)$", ax.get_ylabel()), (name, ax.get_ylabel())
    f1, f2, f3 = (figs[k].axes for k in ("fig1_solved_rate", "fig2_complexity", "fig3_per_maze"))
    assert (f1[0].get_xlabel(), f1[0].get_ylabel()) == ("student updates (PPO updates)",
                                                        "held-out mean solved rate (fraction of episodes)")
    assert [a.get_ylabel() for a in f2] == ["interior walls (cells)", "shortest path to the goal (moves)",
                                            "solvable levels (fraction)"]
    assert f3[0].get_ylabel() == "final solved rate (fraction of episodes)"
    for name, fig in figs.items():
        texts = _legend_texts(fig)
        assert {"ACCEL", "DR"} <= {t.split(" (")[0] for t in texts}, (name, texts)
        assert (out / f"{name}.pdf").exists() and (out / f"{name}.png").exists()


def test_figures_write_n_and_claim_no_ci_from_two_seeds(built):
    _, figs = built
    for name in ("fig1_solved_rate", "fig2_complexity", "fig3_per_maze"):
        fig = figs[name]
        texts = _legend_texts(fig)
        assert "ACCEL (n=2 seeds)" in texts and "DR (n=2 seeds)" in texts and "each seed" in texts, (name, texts)
        titles = " ".join([fig._suptitle.get_text() if fig._suptitle else ""] + [a.get_title() for a in fig.axes])
        assert "fewer than 3 seeds: no CI" in titles and "bootstrap CI of" not in titles, (name, titles)
        assert not any("CI" in t for t in texts), (name, texts)
    # Update ticks are whole numbers (a 3-update run once showed 1.5, 2.5).
    for name in ("fig1_solved_rate", "fig2_complexity"):
        for ax in figs[name].axes:
            lo, hi = ax.get_xlim()
            ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
            assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks), (name, ticks)


def test_level_tiles_say_their_score_and_the_title_names_only_what_ran(built):
    _, figs = built
    fig = figs["fig4_levels"]
    tiles = [a.get_title() for a in fig.axes if a.get_title()]
    assert tiles and all(re.fullmatch(r"PVL -?\d+\.\d{3}", t) for t in tiles), tiles  # accel and dr rank by PVL
    title = fig._suptitle.get_text()
    assert "PVL = positive value loss" in title
    assert "PAIRED" not in title and "Minimax" not in title, title


def test_paper_numbers_beside_ours_only_under_paper(report, built):
    out, uri, sweep_id = report
    scores = _stored_scores(uri, sweep_id)
    # The paper's Table 3 (Parker-Holder et al. 2022), typed here independently of evo_ued.experiments.paper_numbers.
    paper = {("ACCEL", "SixteenRooms"): (1.0, 0.0), ("ACCEL", "Maze"): (0.52, 0.26),
             ("DR", "SixteenRooms"): (0.87, 0.06), ("DR", "Maze"): (0.43, 0.23)}
    rows = {(r["method"], r["row"]): r for r in csv.DictReader(open(out / "table.csv"))}
    for (method, maze), (mean, se) in paper.items():
        r = rows[(method, maze)]
        ours = scores[method][:, MAZES.index(maze)].mean()
        assert (r["paper_table"], r["paper_column"]) == ("Table 3", method)
        assert float(r["paper_value"]) == pytest.approx(mean) and float(r["paper_se"]) == pytest.approx(se)
        assert float(r["ours_minus_paper"]) == pytest.approx(ours - mean, abs=1e-6)
    assert rows[("ACCEL", "IQM")]["paper_value"] == ""  # the paper has no IQM
    md = (out / "table.md").read_text()
    a = scores["ACCEL"][:, 1]
    line = next(l for l in md.splitlines() if l.startswith("| Maze |") and "0.52 ± 0.26" in l)
    cells = [c.replace("**", "").replace("\\*", "") for c in line.split(" | ")[1:4]]
    assert cells == [f"{a.mean():.2f} ± {a.std(ddof=1) / np.sqrt(2):.2f}", "0.52 ± 0.26", f"{a.mean() - 0.52:+.2f}"]
    # The paper's bold: within one s.e. of the row's best mean (DR's 0.43 + 0.23 reaches ACCEL's 0.52).
    assert "**0.52 ± 0.26**" in line and "**0.43 ± 0.23**" in line
    assert "ACCEL = Table 3 ACCEL (from empty rooms)" in md and "DR = Table 3 DR (0-60 blocks)" in md
    assert "PAIRED" not in md and "Minimax" not in md  # neither ran
    assert line in (out.parent / "stdout.txt").read_text()  # printed too
    # Without --paper: no paper columns, no comparison.
    plain, figs = built
    with open(plain / "table.csv") as fh:
        assert "paper_value" not in next(csv.reader(fh))
    assert "paper" not in (plain / "table.md").read_text()
    assert not any("paper" in t for t in _legend_texts(figs["fig3_per_maze"]))


def test_paper_markers_in_figure_3(tmp_path):
    from evo_ued.experiments import report_figures as F

    s = {"ACCEL": np.array([[0.1, 0.2], [0.3, 0.0]]), "DR": np.array([[0.2, 0.1], [0.0, 0.1]])}
    fig = F.per_maze_bars(s, MAZES, tmp_path / "f3", paper={"ACCEL": {"SixteenRooms": 1.0, "Maze": 0.52}},
                          paper_label="paper's Table 3 mean (5 seeds)")
    ax = fig.axes[0]
    assert "paper's Table 3 mean (5 seeds)" in _legend_texts(fig)
    marks = [c for c in ax.collections if c.get_label() == "paper's Table 3 mean (5 seeds)"]
    assert len(marks) == 1 and sorted(marks[0].get_offsets()[:, 1].tolist()) == [0.52, 1.0]
    assert ax.get_ylim()[1] >= 1.0  # the markers are on the axis


def test_level_grid_names_a_learned_generator_and_its_score_when_it_ran(tmp_path):
    from evo_ued.experiments import report_figures as F
    from evo_ued.levels.level import Level

    lv = Level.from_text("#####\n#A..#\n#...#\n#..G#\n#####")
    fig = F.level_grid({"ACCEL": [(lv, 0.5)], "PAIRED": [(lv, 1.25)]}, tmp_path / "f4",
                       scores={"ACCEL": "maxmc", "PAIRED": "adversary"}, generated={"PAIRED"})
    assert [a.get_title() for a in fig.axes if a.get_title()] == ["MaxMC 0.500", "adv. reward 1.250"]
    title = fig._suptitle.get_text().replace("\n", " ")
    assert "PAIRED: the last generated" in title and "Minimax" not in title
    assert "adv. reward = the adversary's reward" in title and "MaxMC = maximum Monte Carlo regret" in title
    assert _legend_texts(fig) == ["ACCEL", "PAIRED"]


def _records(method, generator, finals):
    from evo_ued.experiments import report as R

    return [R.RunRecord(f"{method}{i}", method, "x", i, "FINISHED", 10, dict(f), generator=generator)
            for i, f in enumerate(finals)]


def test_paper_rows_mean_over_table3_mazes_lava_columns_and_no_column():
    from evo_ued.levels import heldout
    from evo_ued.experiments import report as R

    mazes = heldout.names()  # all 14: Table 3's 12 plus PerfectMazeLarge and PerfectMazeXL
    rng = np.random.default_rng(0)
    recs = _records("ACCEL", "empty", [{m: float(rng.uniform()) for m in mazes} for _ in range(2)])
    recs += _records("PLR", "dr", [{m: 0.5 for m in mazes} for _ in range(2)])
    rows = R.table(recs, mazes, reps=20)
    paper = R.paper_rows(recs, mazes, rows)
    assert {p.method for p in paper} == {"ACCEL"}  # Table 3 has no non-robust PLR
    mean = next(p for p in paper if p.row == R.PAPER_MEAN)
    twelve = [m for m in mazes if m not in ("PerfectMazeLarge", "PerfectMazeXL")]
    per_run = [np.mean([r.final[m] for m in twelve]) for r in recs[:2]]
    assert (mean.paper, mean.paper_se) == (0.88, 0.04) and mean.ours == pytest.approx(np.mean(per_run))
    assert not any(p.row in ("PerfectMazeLarge", "PerfectMazeXL") for p in paper)
    md = R.paper_markdown(paper, recs, ["ACCEL", "PLR"])
    assert "No paper column for PLR (generator dr)." in md
    row = f"| **{R.PAPER_MEAN}** | **{mean.ours:.2f} ± {mean.ours_se:.2f}** | **0.88 ± 0.04** | {mean.ours - 0.88:+.2f} |"
    assert row in md
    # Lava runs read Table 2, the column chosen by the generator.
    lava = heldout.names("lava")
    recs = _records("DR", "lava_uniform", [{m: 0.5 for m in lava}] * 2)
    recs += _records("PLR-robust", "lava_binomial", [{m: 0.25 for m in lava}] * 2)
    paper = {(p.method, p.row): p for p in R.paper_rows(recs, lava, R.table(recs, lava, reps=20))}
    assert (paper[("DR", "LavaEmpty")].column, paper[("DR", "LavaEmpty")].paper) == ("DR uniform", 0.89)
    plr = paper[("PLR-robust", "Lava10Tiles")]
    assert (plr.column, plr.paper, plr.table) == ("PLR binomial", 0.35, "Table 2")
    assert paper[("DR", "Lava20Tiles")].diff == pytest.approx(0.5 - 0.23)
    # Welch's test against the PLR of the paper's columns (here the Binomial one): constant 0.5 vs 0.25.
    assert paper[("DR", "LavaEmpty")].p_vs_plr == 0.0 and paper[("DR", "LavaEmpty")].plr == "PLR-robust"
    assert math.isnan(plr.p_vs_plr)
    md = R.paper_markdown(list(paper.values()), recs, ["DR", "PLR-robust"])
    assert "| LavaEmpty | **0.50 ± 0.00\\*** |" in md and "against PLR, here PLR-robust (Table 2 PLR binomial)" in md


def test_one_algorithm_on_two_generators_is_two_methods_with_their_own_paper_columns():
    # lava-dr and lava-dr-uniform are both DR; averaged together they would match no paper column.
    from evo_ued.levels import heldout
    from evo_ued.experiments import report as R

    lava = heldout.names("lava")
    recs = _records("DR", "lava_binomial", [{m: 0.25 for m in lava}] * 2)
    recs += _records("DR", "lava_uniform", [{m: 0.75 for m in lava}] * 2)
    recs += _records("ACCEL", "lava_empty", [{m: 0.5 for m in lava}] * 2)
    for r in recs:
        r.algorithm = r.method
    assert R.label_methods(recs) == []
    assert [r.method for r in recs[::2]] == ["DR (lava_binomial)", "DR (lava_uniform)", "ACCEL"]
    rows = R.table(recs, lava, reps=20)
    means = {r.method: r.value for r in rows if r.row == "LavaEmpty"}
    assert means == {"DR (lava_binomial)": 0.25, "DR (lava_uniform)": 0.75, "ACCEL": 0.5}
    paper = {(p.method, p.row): p for p in R.paper_rows(recs, lava, rows)}
    assert paper[("DR (lava_binomial)", "LavaEmpty")].column == "DR binomial"
    assert paper[("DR (lava_uniform)", "LavaEmpty")].column == "DR uniform"
    assert paper[("ACCEL", "LavaEmpty")].column == "ACCEL"


def test_solved_rate_axis_shows_small_rates():
    from evo_ued.experiments.report_figures import solved_ylim

    # 0.04 on a 0-1 axis is a flat line; the axis ends near the data instead, and at 1 once it is large.
    assert 0.045 < solved_ylim([0.0, 0.04])[1] <= 0.1
    assert solved_ylim([0.3])[1] == pytest.approx(0.35 * 1.02)
    assert solved_ylim([0.7])[1] == pytest.approx(1.02)
    assert solved_ylim([])[1] == pytest.approx(1.02)


def test_help_says_percent_once():
    from evo_ued.cli.report import _parser

    text = _parser().format_help()
    assert "95%" in text and "%%" not in text and "--paper" in text


def test_report_bad_target_is_one_line(cluster_sweep, tmp_path):
    tmp, uri, _, _ = cluster_sweep
    proc = evo_cli(["report", "no-such-thing", "-o", str(tmp_path / "x"), "--tracking-uri", uri], cwd=tmp)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("evo-ued report: error: 'no-such-thing' is neither")


def test_complexity_follows_the_levels_each_method_trains_on(report):
    # ACCEL trains on replayed levels, DR on its generated batches only (its curated population is
    # never played): each curve is levels/train/*, which is levels/new/* for DR.
    from mlflow.tracking import MlflowClient

    from evo_ued.experiments import report as R
    from evo_ued.cli.report import complexity

    _, uri, sweep_id = report
    client = MlflowClient(uri)
    kids = client.search_runs([client.get_run(sweep_id).info.experiment_id], f"tags.mlflow.parentRunId = '{sweep_id}'")
    for run in kids:
        walls = complexity(client, [R.record(client, run)])["levels/train/walls"][0]
        assert walls and walls == R.metric_curve(client, run.info.run_id, "levels/train/walls")
        if run.data.tags["preset"] == "dr":
            assert walls == R.metric_curve(client, run.info.run_id, "levels/new/walls")


def _variant_records(variants_seeds_budgets):
    from evo_ued.experiments import report as R

    return [R.RunRecord(f"run{i:02d}abcdef", "ACCEL", "accel", seed, "FINISHED", budget, {}, generator="empty",
                        algorithm="ACCEL", variant=variant, budget=budget, tags={"variant": variant, "fitness": variant[6:]})
            for i, (variant, seed, budget) in enumerate(variants_seeds_budgets)]


def test_variants_of_one_algorithm_are_separate_methods_and_a_repeated_seed_is_named():
    from evo_ued.experiments import report as R

    recs = _variant_records([("accel", 0, 100), ("accel+fitness=maxmc", 0, 100), ("accel+fitness=oracle_regret", 0, 100),
                             ("accel+fitness=maxmc", 0, 100)])
    warnings = R.label_methods(recs)
    assert [r.method for r in recs] == ["ACCEL [accel]", "ACCEL [accel+fitness=maxmc]",
                                        "ACCEL [accel+fitness=oracle_regret]", "ACCEL [accel+fitness=maxmc]"]
    assert len({r.method for r in recs}) == 3
    assert warnings == ["ACCEL [accel+fitness=maxmc] has seed 0 2 times (runs run01abc, run03abc): they count as "
                        "separate seeds"]
    # One variant alone keeps the plain name (and so its paper column).
    solo = _variant_records([("accel", 0, 100), ("accel", 1, 100)])
    assert R.label_methods(solo) == [] and {r.method for r in solo} == {"ACCEL"}


def test_runs_of_different_budgets_are_not_averaged_unless_grouped_on_purpose():
    from evo_ued.experiments import report as R

    recs = _variant_records([("accel", 0, 20000), ("accel", 1, 3)])
    with pytest.raises(R.ReportError, match=r"^the runs of ACCEL have different budgets \(3, 20000 updates\); report "
                                            r"them apart, or say how to group them with --group-by TAG or --label RUN=NAME$"):
        R.label_methods(recs)
    R.label_methods(recs, labels={"run00": "ACCEL 20k", "run01": "ACCEL smoke"})
    assert [r.method for r in recs] == ["ACCEL 20k", "ACCEL smoke"]
    mixed = _variant_records([("accel+fitness=maxmc", 0, 100), ("accel+fitness=l1", 0, 100)])
    R.label_methods(mixed, group_by="variant")
    assert [r.method for r in mixed] == ["variant=accel+fitness=maxmc", "variant=accel+fitness=l1"]
    with pytest.raises(R.ReportError, match="--label names runs that are not in the report: nope"):
        R.label_methods(mixed, labels={"nope": "x"})
