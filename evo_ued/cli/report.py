"""`evo-ued report SWEEP_ID|EXPERIMENT|RUN_ID... -o DIR`: table, figures and report.md, from MLflow.

Writes ``table.md``, ``table.csv``, the four figures ``fig1_solved_rate``, ``fig2_complexity``,
``fig3_per_maze``, ``fig4_levels`` each as ``.pdf`` and ``.png``, and ``report.md`` to DIR, and logs them
as artifacts ``report/`` of the sweep's parent run (when the runs come from a sweep). ``--paper``
adds the paper's published numbers to the table (and prints that comparison) and to figure 3.
"""

from __future__ import annotations

import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from evo_ued.common.paths import PathEscapeError
from evo_ued.config import MAX_SEED
from evo_ued.config.limits import count_problem
from evo_ued.experiments import report as R
from evo_ued.experiments import report_figures as F
from evo_ued.experiments.evaluation import check_episodes, maze_list
from evo_ued.experiments.run_args import Parser, add_trust_flags
from evo_ued.experiments.stats import MIN_CI_RUNS
from evo_ued.experiments.sweep import machine_description
from evo_ued.levels.heldout import resolve_maze
from evo_ued.levels.level import Level, LevelError
from evo_ued.tracking.artifacts import download_artifact
from evo_ued.tracking.store import read_client
from evo_ued.tracking.uris import resolve_tracking_uri

FIGURES = ("fig1_solved_rate", "fig2_complexity", "fig3_per_maze", "fig4_levels")
FILES = ("table.md", "table.csv", *(f"{f}.{ext}" for f in FIGURES for ext in ("pdf", "png")), "report.md")


def _parser():
    p = Parser(prog="evo-ued report", allow_abbrev=False, description=(
        "The paper's evaluation of a sweep (its parent run id), an experiment or runs: solved rate per held-out "
        "maze (mean ± s.e. over seeds, as the paper's Table 3), rliable's IQM and optimality gap with 95% "
        "stratified bootstrap CIs, the probability of improvement of the baseline over each method, and four "
        "figures (PDF and 300-dpi PNG; mean over seeds with a 95% bootstrap CI from 3 seeds on, each seed "
        "below). Runs without a final evaluation are evaluated from their newest checkpoint (as evo-ued eval) "
        "and it is logged back."))
    p.add_argument("targets", nargs="+", metavar="SWEEP_ID|EXPERIMENT|RUN_ID")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--tracking-uri", default=None, help="MLflow store (default: MLFLOW_TRACKING_URI, else the nearest runs/mlflow.db at or above the current folder)")
    p.add_argument("--mazes", default="all", help="all, or comma-separated held-out maze names (default: all)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per maze for a final evaluation (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="evaluation and bootstrap seed (default: 0)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replicates (default: 2000)")
    p.add_argument("--baseline", default="ACCEL", help="method whose probability of improvement is reported (default: ACCEL)")
    p.add_argument("--levels", type=int, default=8, help="fittest levels shown per method (default: 8)")
    p.add_argument("--group-by", default=None, metavar="TAG",
                   help="average runs by this tag's (or param's) value instead of by variant, e.g. preset")
    p.add_argument("--label", action="append", default=[], metavar="RUN=NAME",
                   help="put run RUN (an id or its prefix) in the method NAME (repeatable)")
    p.add_argument("--paper", action="store_true",
                   help="put the ACCEL paper's published solved rates (Table 3 for mazes, Table 2 for lava sets) "
                        "beside ours in the table, with ours minus the paper's, and as markers in figure 3")
    add_trust_flags(p, "the runs' params, tags or checkpoints name", "the runs'")
    return p


# Bootstrap replicates beyond a million change no printed digit; a figure shows at most a few levels.
MAX_REPS = 1_000_000
MAX_LEVELS = 1024


def labels(pairs: Sequence[str]) -> dict[str, str]:
    """``RUN=NAME`` pairs as a dict; ValueError naming a malformed one."""
    out = {}
    for pair in pairs:
        run, sep, name = pair.partition("=")
        if not sep or not run.strip() or not name.strip():
            raise ValueError(f"--label {pair!r} is not RUN=NAME (a run id or its prefix, then the method's name)")
        out[run.strip()] = name.strip()
    return out


def main(argv: Sequence[str]) -> int:
    import os

    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # one bar per downloaded level file
    ns = _parser().parse_args(list(argv))
    try:
        for flag, value, low, high in (("--reps", ns.reps, 1, MAX_REPS), ("--levels", ns.levels, 0, MAX_LEVELS),
                                       ("--seed", ns.seed, 0, MAX_SEED)):
            problem = count_problem(flag, value, low, high)
            if problem:
                raise ValueError(problem)
        labels(ns.label)  # a malformed --label before any work
        mazes = maze_list(ns.mazes)
        check_episodes(ns.episodes, mazes)
        uri = resolve_tracking_uri(ns.tracking_uri)
        client = read_client(uri)  # reads (and logs back into) an existing store: never makes one
        runs, parent = R.collect(client, ns.targets)
        # Before any evaluation or write: stored data names no untrusted plugin and no path outside its folder.
        R.check_sources(client, uri, [R.record(client, run) for run in runs], mazes, ns.trust_plugins,
                        ns.checkpoint_dir)
    except (R.ReportError, LevelError, ValueError) as exc:
        print(f"evo-ued report: error: {exc}", file=sys.stderr)
        return 2
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        build(client, uri, runs, parent, mazes, ns, out, argv)
    except (R.ReportError, OSError) as exc:
        print(f"evo-ued report: error: {exc}", file=sys.stderr)
        return 1
    if parent is not None:
        client.log_artifacts(parent.info.run_id, str(out), "report")
    print(f"report of {len(runs)} runs in {out}/report.md" +
          (f"; logged to sweep {parent.info.run_id} as artifacts report/" if parent is not None else ""))
    return 0


def build(client, uri: str, runs: Sequence[Any], parent: Any, mazes: list[str], ns, out: Path,
          argv: Sequence[str]) -> tuple[list[R.RunRecord], dict[str, Any]]:
    """Evaluate what needs it, write every file of FILES; (records, figure name -> saved Figure)."""
    records = []
    for i, run in enumerate(runs, 1):
        rec = R.record(client, run)
        t0 = time.perf_counter()
        # A run without a final evaluation is evaluated here (minutes each): say what is happening.
        print(f"[report] {i}/{len(runs)} {rec.method} s{rec.seed} ({rec.run_id[:8]}): final scores ...",
              file=sys.stderr, flush=True, end="")
        rec.final = R.final_scores(client, uri, rec, mazes, ns.episodes, ns.seed, getattr(ns, "trust_plugins", False),
                                   getattr(ns, "checkpoint_dir", None))
        print(f" {sum(rec.final.values()) / max(len(rec.final), 1):.3f} mean solved, {time.perf_counter() - t0:.0f} s",
              file=sys.stderr, flush=True)
        records.append(rec)
    for warning in R.label_methods(records, ns.group_by, labels(ns.label)):
        print(f"evo-ued report: warning: {warning}", file=sys.stderr, flush=True)
    print("[report] tables and figures ...", file=sys.stderr, flush=True)

    mazes = [resolve_maze(m).name for m in mazes]
    methods = R.method_order(records, ns.baseline)
    rows = R.table(records, mazes, ns.baseline, reps=ns.reps, seed=ns.seed)
    paper = R.paper_rows(records, mazes, rows) if getattr(ns, "paper", False) else None
    R.write_csv(rows, out / "table.csv", paper)
    md_table = R.markdown(rows, methods)
    if paper is not None:
        versus = R.paper_markdown(paper, records, methods)
        print("Ours (mean ± s.e. over seeds) against the paper's published numbers:\n\n" + versus, flush=True)
        learned = [m for m in ("PAIRED", "Minimax") if m in methods]
        md_table += ("\n**Against the paper** (`--paper`): ours, the paper's mean ± s.e. (5 seeds, 20k updates"
                     + (f"; {' and '.join(learned)} 30k" if learned else "") + ") and ours minus the paper's.\n\n"
                     + versus)
    (out / "table.md").write_text(md_table, encoding="utf-8")
    figures = draw(client, records, methods, mazes, paper, ns, out)
    (out / "report.md").write_text(report_md(records, parent, md_table, ns, argv), encoding="utf-8")
    return records, figures


def draw(client, records: Sequence[R.RunRecord], methods: Sequence[str], mazes: Sequence[str],
         paper: Sequence[R.PaperRow] | None, ns, out: Path) -> dict[str, Any]:
    """The four figures (each as PDF and PNG); figure name -> the saved matplotlib Figure."""
    by_method = {m: [r for r in records if r.method == m] for m in methods}
    runs = {r.run_id: client.get_run(r.run_id) for r in records}
    never = {m for m, rs in by_method.items() if all(never_replays(runs[r.run_id]) for r in rs)}
    learned = {m for m, rs in by_method.items() if all(is_learned_generator(runs[r.run_id]) for r in rs)}
    figs = {}
    figs["fig1_solved_rate"] = F.learning_curves(
        {m: [R.metric_curve(client, r.run_id, "eval/mean/solved_rate") for r in rs] for m, rs in by_method.items()},
        out / "fig1_solved_rate", reps=ns.reps, seed=ns.seed)
    figs["fig2_complexity"] = F.complexity_curves({m: complexity(client, rs) for m, rs in by_method.items()},
                                                  out / "fig2_complexity", generated=never, reps=ns.reps, seed=ns.seed)
    scores = R.score_matrices(records, mazes)
    marks: dict[str, dict[str, float]] = {}
    for p in paper or []:
        if p.row in mazes:
            marks.setdefault(p.method, {})[p.row] = p.paper
    tables = " and ".join(sorted({p.table for p in paper or [] if p.row in mazes}))
    figs["fig3_per_maze"] = F.per_maze_bars({m: scores[m] for m in methods}, mazes, out / "fig3_per_maze",
                                            paper=marks, paper_label=f"paper's {tables} mean (5 seeds)",
                                            reps=ns.reps, seed=ns.seed)
    score_of = {m: "adversary" if m in learned else runs[rs[0].run_id].data.tags.get("fitness", "score")
                for m, rs in by_method.items()}
    figs["fig4_levels"] = F.level_grid({m: fittest_levels(client, rs[0].run_id, ns.levels, out)
                                        for m, rs in by_method.items()}, out / "fig4_levels",
                                       scores=score_of, generated=learned)
    return figs


def never_replays(run: Any) -> bool:
    """DR, PAIRED and Minimax train on generated levels only (a replay probability of 0)."""
    return float(run.data.params.get("replay_prob", "1")) == 0


def is_learned_generator(run: Any) -> bool:
    return run.data.params.get("adversary", "none") not in ("none", "")


def complexity(client, records: Sequence[R.RunRecord]) -> dict[str, list[dict[int, float]]]:
    """Per COMPLEXITY metric, each run's curve of the levels it trains on (``levels/train/*``: the
    replayed levels of ACCEL and PLR, the generated ones of DR, PAIRED and Minimax). A run recorded
    without those metrics reads its population's curve, or its generated levels' if it never replays
    (DR's population is curated but never played)."""
    out: dict[str, list[dict[int, float]]] = {}
    for key, pop, new, *_ in F.COMPLEXITY:
        out[key] = []
        for r in records:
            curve = R.metric_curve(client, r.run_id, key)
            if not curve:
                curve = R.metric_curve(client, r.run_id, new if never_replays(client.get_run(r.run_id)) else pop)
            out[key].append(curve)
    return out


def fittest_levels(client, run_id: str, k: int, tmp: Path) -> list[tuple[Any, float]]:
    """The k highest-scored levels of the run's final population (its lineage table + level files);
    for a learned generator, of its last generated batch, scored by the adversary's reward."""
    import tempfile

    with tempfile.TemporaryDirectory(dir=tmp) as d:
        lineage = R.lineage_rows(client, run_id, d)  # every uid checked to name a file of population/levels/
        if lineage is None:
            return generated_levels(client, run_id, k, d)
        rows = [r for r in lineage if r["score"] not in ("", "nan", "-inf")]
        rows.sort(key=lambda r: -float(r["score"]))
        out = []
        for r in rows[:k]:
            try:
                path = download_artifact(client, run_id, f"{r['uid']}.txt", d, f"run {run_id}'s lineage.csv uid",
                                         R.LEVELS)
            except PathEscapeError as exc:
                raise R.ReportError(str(exc)) from None
            out.append((Level.from_file(path), float(r["score"])))
    return out


def generated_levels(client, run_id: str, k: int, folder: str) -> list[tuple[Any, float]]:
    """The first k levels of a PAIRED / Minimax run's ``generated_levels.txt`` (written best first);
    none for a run without one (unfinished, or a population run that never finished)."""
    try:
        text = download_artifact(client, run_id, "generated_levels.txt", folder, "artifact").read_text(encoding="utf-8")
    except PathEscapeError as exc:
        raise R.ReportError(str(exc)) from None
    except Exception:
        return []
    levels = [Level.from_text(block) for block in text.split("\n\n") if block.strip()]
    return [(lv, float(lv.meta.get("score", "nan"))) for lv in levels[:k]]


def report_md(records: Sequence[R.RunRecord], parent: Any, md_table: str, ns, argv: Sequence[str]) -> str:
    tags = parent.data.tags if parent is not None else {}
    lines = ["# evo-ued report", ""]
    if parent is not None:
        lines += [f"Sweep `{parent.info.run_id}` (experiment id {parent.info.experiment_id}), status "
                  f"{parent.info.status}.", "", "Sweep command:", "", "```", tags.get("sweep.command", "?"), "```", ""]
    lines += ["Report command:", "", "```", "evo-ued report " + " ".join(shlex.quote(a) for a in argv), "```", "",
              f"Training machine: {tags.get('sweep.machine', 'unknown (not a sweep)')}  ",
              f"Report machine: {machine_description()}  ",
              f"Generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, Python {platform.python_version()}.", "",
              "## Runs", "", "| method | preset | seed | run | status | updates |", "|---|---|---|---|---|---|"]
    lines += [f"| {r.method} | {r.preset} | {r.seed} | `{r.run_id}` | {r.status} | {r.updates} |" for r in records]
    spread = (f"the mean over seeds with a 95% percentile bootstrap CI of that mean ({ns.reps} replicates, seeds "
              f"resampled) where a method has at least {MIN_CI_RUNS} seeds, else each seed's own values; n is on "
              "every figure")
    lines += ["", "## Zero-shot transfer", "",
              f"Solved rate per held-out maze, {ns.episodes} episodes per maze for evaluations made by this report "
              "(the runs' own `eval/final/*` otherwise): mean ± standard error over seeds, as the paper's Table 3 "
              "(so that `--paper` compares like with like). IQM and optimality gap "
              f"(over runs x mazes) and P({ns.baseline} > method) come from rliable with 95% stratified bootstrap "
              f"CIs ({ns.reps} replicates, seed {ns.seed}); with few seeds these CIs are coarse.", "", md_table,
              f"Every figure is here as PDF (vector) and PNG (300 dpi). Their one spread measure: {spread}.", "",
              "![held-out solved rate during training](fig1_solved_rate.png)", "",
              "Figure 1 ([PDF](fig1_solved_rate.pdf)): held-out mean solved rate (the training-time "
              "`eval/mean/solved_rate`, its own maze list and episode count) vs student updates.", "",
              "![per-maze solved rate](fig3_per_maze.png)", "",
              "Figure 3 ([PDF](fig3_per_maze.pdf)): final solved rate per held-out maze (the paper's Figure 6)"
              + ("; diamonds: the paper's published means." if getattr(ns, "paper", False) else "."), "",
              "## Complexity of the training levels", "", "![complexity](fig2_complexity.png)", "",
              "Figure 2 ([PDF](fig2_complexity.pdf)): mean walls, mean shortest path and fraction solvable of the "
              "levels each method trains on vs updates: its population for a method that replays, its generated "
              "levels for one that never does (the paper's Figure 5a).", "",
              "![fittest levels](fig4_levels.png)", "",
              "Figure 4 ([PDF](fig4_levels.pdf)): the fittest levels of each method's final population (first "
              "seed), by the score named on each tile; for a learned generator, its last generated batch by the "
              "adversary's reward.", ""]
    return "\n".join(lines)
