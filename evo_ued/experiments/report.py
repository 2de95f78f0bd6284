"""The paper's evaluation of a sweep, from the MLflow store alone: runs, final scores, the table.

- Runs: a sweep's child runs, an experiment's runs, or run ids (:func:`collect`).
- Final scores: each run's `eval/final/<maze>/solved_rate` (what `evo-ued eval` logs); a run that has
  none at its last update is evaluated here from its newest checkpoint and the result logged back.
- Table: per method and held-out maze the solved rate's mean and standard error over seeds (as the
  paper's Table 3), the mean over mazes, and rliable's IQM and optimality gap with 95% stratified
  bootstrap CIs and its probability of improvement of the baseline (ACCEL) over each other method.
  rliable draws with numpy's global RNG whatever `random_state` says, so it is seeded globally.
- Against the paper (`--paper`): :func:`paper_rows` puts the paper's published mean ± s.e.
  (:mod:`evo_ued.experiments.paper_numbers`: Table 3 for mazes, Table 2 for lava sets) beside ours, with ours
  minus the paper's, for each method the paper has a column for, and the p-value of Welch's t-test of
  each method against our run of the paper's PLR column, as the paper marks its Table 3.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from evo_ued.common.errors import CheckpointError
from evo_ued.common.paths import PathEscapeError
from evo_ued.config import from_dict
from evo_ued.config.trust import refuse_stored_run
from evo_ued.experiments import paper_numbers as P
from evo_ued.experiments.evaluation import check_checkpoint, load_student, log_back
from evo_ued.experiments.stats import mean_stderr, welch
from evo_ued.experiments.sweep import SWEEP_TAG
from evo_ued.levels.heldout import resolve_maze
from evo_ued.tracking.artifacts import artifact_name, download_artifact, local_artifact_root
from evo_ued.tracking.locate import load_checkpoint

FINAL = "eval/final"


class ReportError(ValueError):
    """Nothing to report on, or a target that is neither a sweep, an experiment nor a run."""


@dataclass
class RunRecord:
    run_id: str
    method: str  # the algorithm, with its generator where runs of one algorithm used several
    preset: str
    seed: int
    status: str
    updates: int
    final: dict[str, float] = field(default_factory=dict)  # maze -> solved rate at `updates`
    generator: str = ""  # which paper column a method matches depends on its levels' generator
    algorithm: str = ""  # the run's algorithm tag (ACCEL, DR, ...)
    variant: str = ""  # what the run is (evo_ued.config.variant; the preset for runs before the tag)
    budget: int = 0  # the updates it was configured for
    tags: dict[str, str] = field(default_factory=dict)
    params: dict[str, str] = field(default_factory=dict)


@dataclass
class Row:
    """One statistic of one method: CSV row and Markdown cell (`se` or a CI, never both)."""

    method: str
    row: str
    value: float
    n_runs: int
    se: float = math.nan
    ci_low: float = math.nan
    ci_high: float = math.nan


# ------------------------------------------------------------------------------------- runs
def collect(client, targets: Sequence[str]) -> tuple[list[Any], Any | None]:
    """(runs, sweep parent run or None) for SWEEP_ID | EXPERIMENT | RUN_ID..."""
    from mlflow.exceptions import MlflowException

    runs: list[Any] = []
    parent = None
    for t in targets:
        try:
            run = client.get_run(t)
        except MlflowException:
            run = None
        if run is not None and run.data.tags.get(SWEEP_TAG) == "true":
            parent = parent or run
            runs += client.search_runs([run.info.experiment_id], f"tags.mlflow.parentRunId = '{t}'", max_results=5000)
        elif run is not None:
            runs.append(run)
        else:
            exp = client.get_experiment_by_name(t)
            if exp is None:
                raise ReportError(f"'{t}' is neither a run id nor an experiment in this store (see --tracking-uri)")
            found = client.search_runs([exp.experiment_id], max_results=5000)
            sweeps = [r for r in found if r.data.tags.get(SWEEP_TAG) == "true"]
            parent = parent or (sweeps[0] if len(sweeps) == 1 else None)
            runs += [r for r in found if r.data.tags.get(SWEEP_TAG) != "true"]
    unique = {r.info.run_id: r for r in runs}
    if not unique:
        raise ReportError(f"no training runs found for {' '.join(targets)}")
    return sorted(unique.values(), key=lambda r: (r.data.tags.get("algorithm", ""), int(r.data.params.get("seed", 0)))), parent


def record(client, run: Any) -> RunRecord:
    p, m = run.data.params, run.data.metrics
    if "perf/updates" in m:
        updates = int(m["perf/updates"])
    else:  # a run from before perf/updates was logged: the step of its last cycle
        updates = max((x.step for x in client.get_metric_history(run.info.run_id, "population/size")), default=0)
    tags = dict(run.data.tags)
    algorithm = tags.get("algorithm", p.get("preset", "?"))
    # The budget as last set: a resume that raised it records the new one as a tag (params are immutable).
    raw = tags.get("resume.updates", p.get("updates", ""))
    budget = int(raw) if str(raw).isdigit() else updates
    return RunRecord(run.info.run_id, algorithm, p.get("preset", "?"), int(p.get("seed", 0)), run.info.status, updates,
                     generator=tags.get("generator", p.get("generator", "")), algorithm=algorithm,
                     variant=tags.get("variant", p.get("preset", "?")), budget=budget, tags=tags, params=dict(p))


def variant_names(records: Sequence[RunRecord]) -> dict[str, str]:
    """How each variant is named in a method: by its sweep cell's grid settings (``dr+ppo.lr=3e-4``, the
    ``sweep.cell`` tag) where those tell the variants apart, else by the variant (a long one is hashed,
    which would hide the swept values)."""
    names: dict[str, set[str]] = {}
    for r in records:
        cell = r.tags.get("sweep.cell")
        names.setdefault(r.variant, set()).add(f"{r.preset}+{cell}" if cell else r.variant)
    out = {v: next(iter(n)) if len(n) == 1 else v for v, n in names.items()}
    return out if len(set(out.values())) == len(out) else {v: v for v in out}


def label_methods(records: Sequence[RunRecord], group_by: str | None = None,
                  labels: dict[str, str] | None = None) -> list[str]:
    """Set each record's ``method``, the column it is averaged in; returns warnings to print.

    By default a method is one variant (:func:`evo_ued.config.variant`), named by its algorithm, plus
    its generator where runs of one algorithm used several (``DR (lava_uniform)``), plus the variant
    where several variants would share that name (``ACCEL [accel+fitness=maxmc]``; a sweep's cells by
    their grid settings, :func:`variant_names`). ``group_by`` a tag
    or param names the methods by its values instead; ``labels`` (run id or its prefix -> name) name
    single runs. Runs of different budgets in one default method are refused (ReportError): an
    average over 3 and 20,000 updates means nothing. A seed twice in a method is a warning."""
    labels = labels or {}
    unknown = [k for k in labels if not any(r.run_id.startswith(k) for r in records)]
    if unknown:
        raise ReportError(f"--label names runs that are not in the report: {', '.join(unknown)}")
    gens: dict[str, set[str]] = {}
    for r in records:
        gens.setdefault(r.algorithm or r.method, set()).add(r.generator)
    base = {}
    for r in records:
        a = r.algorithm or r.method
        base[id(r)] = f"{a} ({r.generator or '?'})" if len(gens[a]) > 1 else a
    variants: dict[str, set[str]] = {}
    for r in records:
        variants.setdefault(base[id(r)], set()).add(r.variant)
    shown = variant_names(records)
    chosen = set()
    for r in records:
        named = next((v for k, v in labels.items() if r.run_id.startswith(k)), None)
        if named is not None:
            r.method = named
            chosen.add(id(r))
        elif group_by:
            r.method = f"{group_by}={r.tags.get(group_by, r.params.get(group_by, '?'))}"
            chosen.add(id(r))
        else:
            b = base[id(r)]
            r.method = f"{b} [{shown[r.variant]}]" if len(variants[b]) > 1 else b
    groups: dict[str, list[RunRecord]] = {}
    for r in records:
        groups.setdefault(r.method, []).append(r)
    out = []
    for method, runs in groups.items():
        budgets = sorted({r.budget for r in runs})
        if len(budgets) > 1 and not any(id(r) in chosen for r in runs):
            raise ReportError(f"the runs of {method} have different budgets ({', '.join(map(str, budgets))} updates); "
                              "report them apart, or say how to group them with --group-by TAG or --label RUN=NAME")
        seeds: dict[int, list[str]] = {}
        for r in runs:
            seeds.setdefault(r.seed, []).append(r.run_id[:8])
        out += [f"{method} has seed {s} {len(ids)} times (runs {', '.join(ids)}): they count as separate seeds"
                for s, ids in sorted(seeds.items()) if len(ids) > 1]
    return out


def logged_final(client, rec: RunRecord, mazes: list[str]) -> dict[str, float] | None:
    """maze -> the solved rate the run logged as final, if logged at (or after) its last update; else None."""
    # A maze is a held-out name or a level file; its metrics are keyed by the maze's name.
    hist = {resolve_maze(k).name: client.get_metric_history(rec.run_id, f"{FINAL}/{resolve_maze(k).name}/solved_rate")
            for k in mazes}
    if all(h and max(x.step for x in h) >= rec.updates for h in hist.values()):
        return {k: max(h, key=lambda x: (x.step, x.timestamp)).value for k, h in hist.items()}
    return None


def checkpoint_to_evaluate(tracking_uri: str, rec: RunRecord, trusted: bool = False,
                           checkpoint_dir: str | None = None) -> dict[str, Any]:
    """The state of the run's newest checkpoint, held to the trust rule (docs/trust.md); ReportError
    when there is none (or it is refused: stored data names a plugin, or a path leaves its folder)."""
    try:
        path, state = load_checkpoint(rec.run_id, tracking_uri, checkpoint_dir)
        check_checkpoint(path, state, trusted)
    except CheckpointError as exc:
        raise ReportError(f"run {rec.run_id} has no final evaluation and no checkpoint to evaluate ({exc})") from None
    except ValueError as exc:  # refused: a plugin not trusted, or a stored path that leaves its folder
        raise ReportError(str(exc)) from None
    return state


LEVELS = "population/levels"


def lineage_rows(client, run_id: str, folder: str | Path) -> list[dict[str, str]] | None:
    """The rows of the run's ``population/lineage.csv`` (downloaded into ``folder``, a temp folder),
    None if it has none; ReportError when a uid, which names its level file, leaves population/levels/."""
    try:
        text = download_artifact(client, run_id, "lineage.csv", folder, "artifact", "population").read_text(encoding="utf-8")
    except PathEscapeError as exc:
        raise ReportError(str(exc)) from None
    except Exception:  # noqa: BLE001 - no lineage (a learned generator's run, an unfinished one)
        return None
    rows = list(csv.DictReader(io.StringIO(text)))
    root = local_artifact_root(client.get_run(run_id).info.artifact_uri)
    for r in rows:
        try:
            artifact_name(f"{r.get('uid')}.txt", folder, f"run {run_id}'s lineage.csv uid", LEVELS, root)
        except PathEscapeError as exc:
            raise ReportError(str(exc)) from None
    return rows


def check_sources(client, tracking_uri: str, records: Sequence[RunRecord], mazes: list[str], trusted: bool = False,
                  checkpoint_dir: str | None = None) -> None:
    """Before any evaluation or write: every run's params and tags, and the checkpoint of every run
    that will be evaluated, pass the trust rule, and every lineage uid names a file of its folder
    (docs/trust.md); else ReportError, one line."""
    for rec in records:
        try:
            refuse_stored_run(rec.params, rec.tags, rec.run_id, trusted=trusted)
        except ValueError as exc:
            raise ReportError(str(exc)) from None
    for rec in records:
        if logged_final(client, rec, mazes) is None:
            checkpoint_to_evaluate(tracking_uri, rec, trusted, checkpoint_dir)
    import tempfile

    for rec in records:  # figure 4 opens the level file each uid names
        with tempfile.TemporaryDirectory() as folder:
            lineage_rows(client, rec.run_id, folder)


def final_scores(client, tracking_uri: str, rec: RunRecord, mazes: list[str], episodes: int,
                 seed: int, trusted: bool = False, checkpoint_dir: str | None = None) -> dict[str, float]:
    """maze -> solved rate of the run's final student: logged ones if they are of its last update,
    else evaluated from its newest checkpoint (as `evo-ued eval`) and logged back into the run."""
    logged = logged_final(client, rec, mazes)
    if logged is not None:
        return logged
    from evo_ued.common.threads import torch_threads
    from evo_ued.student.evaluate import evaluate, results_metrics

    state = checkpoint_to_evaluate(tracking_uri, rec, trusted, checkpoint_dir)
    cfg = from_dict(state["config"])
    with torch_threads(cfg.act_threads):
        results = evaluate(load_student(state), mazes, episodes, seed, reward=cfg.reward)
    rec.updates = int(state["loop"]["counters"]["updates"])
    log_back(tracking_uri, rec.run_id, results_metrics(results, prefix=FINAL), rec.updates)
    return {r.name: r.solved_rate for r in results}


def metric_curve(client, run_id: str, key: str) -> dict[int, float]:
    """step -> value of the last value logged at each step (a resumed run may log a step twice)."""
    out: dict[int, tuple[int, float]] = {}
    for x in client.get_metric_history(run_id, key):
        if x.step not in out or x.timestamp >= out[x.step][0]:
            out[x.step] = (x.timestamp, x.value)
    return {s: v for s, (_, v) in sorted(out.items())}


# ------------------------------------------------------------------------------------ table
def method_order(records: Sequence[RunRecord], baseline: str) -> list[str]:
    methods = sorted({r.method for r in records})
    return sorted(methods, key=lambda m: (m != baseline, m))


def score_matrices(records: Sequence[RunRecord], mazes: Sequence[str]) -> dict[str, np.ndarray]:
    """method -> solved rates [runs, mazes] (rliable's score_dict; solved rates are already in [0, 1])."""
    out: dict[str, list[list[float]]] = {}
    for r in records:
        out.setdefault(r.method, []).append([r.final[m] for m in mazes])
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def _aggregates(x: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(x), metrics.aggregate_optimality_gap(x)])


def table(records: Sequence[RunRecord], mazes: Sequence[str], baseline: str = P.PAPER_METHOD, reps: int = 2000,
          seed: int = 0) -> list[Row]:
    from rliable import library as rly
    from rliable import metrics

    scores = score_matrices(records, mazes)
    methods = method_order(records, baseline)
    rows: list[Row] = []
    for m in methods:
        s = scores[m]
        for j, maze in enumerate(mazes):
            mean, se = mean_stderr(s[:, j])
            rows.append(Row(m, maze, mean, len(s), se=se))
        mean, se = mean_stderr(s.mean(axis=1))
        rows.append(Row(m, "mean", mean, len(s), se=se))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # arch's FutureWarning about random_state, which rliable ignores anyway
        np.random.seed(seed)
        point, ci = rly.get_interval_estimates(scores, _aggregates, reps=reps, confidence_interval_size=0.95)
        for m in methods:
            for k, name in enumerate(("IQM", "optimality gap")):
                rows.append(Row(m, name, float(point[m][k]), len(scores[m]), ci_low=float(ci[m][0, k]),
                                ci_high=float(ci[m][1, k])))
        if baseline in scores:
            for m in methods:
                if m == baseline:
                    continue
                np.random.seed(seed)
                key = f"{baseline},{m}"
                p, c = rly.get_interval_estimates({key: (scores[baseline], scores[m])},
                                                  metrics.probability_of_improvement, reps=reps)
                rows.append(Row(m, f"P({baseline} > method)", float(p[key]), len(scores[m]),
                                ci_low=float(c[key][0, 0]), ci_high=float(c[key][1, 0])))
    return rows


def _num(v: float) -> str:
    return f"{v:.6g}" if math.isfinite(v) else ""


def write_csv(rows: Sequence[Row], path: Path, paper: Sequence[PaperRow] | None = None) -> None:
    """The table; with ``paper`` (``--paper``), the paper's number, its source and ours minus it on
    each row it has one for, and the paper-comparable mean row."""
    cols = ["method", "row", "value", "se", "ci_low", "ci_high", "n_runs"]
    extra = ["paper_table", "paper_column", "paper_value", "paper_se", "ours_minus_paper", "welch_p_vs_plr"]
    by = {(p.method, p.row): p for p in paper or []}
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols + (extra if paper is not None else []))
        extra_rows = [Row(p.method, p.row, p.ours, p.n_runs, se=p.ours_se) for p in paper or []
                      if p.row == PAPER_MEAN]
        for r in [*rows, *extra_rows]:
            line = [r.method, r.row, *(_num(v) for v in (r.value, r.se, r.ci_low, r.ci_high)), r.n_runs]
            if paper is not None:
                p = by.get((r.method, r.row))
                line += ([p.table, p.column, _num(p.paper), _num(p.paper_se), _num(p.diff), _num(p.p_vs_plr)]
                         if p else [""] * 6)
            w.writerow(line)


def markdown(rows: Sequence[Row], methods: Sequence[str]) -> str:
    """The paper's layout: a row per maze (then mean, IQM, optimality gap, P(improvement)), a column per method."""
    cells: dict[tuple[str, str], str] = {}
    order: list[str] = []
    for r in rows:
        if r.row not in order:
            order.append(r.row)
        cells[(r.row, r.method)] = (f"{r.value:.2f} ± {r.se:.2f}" if math.isfinite(r.se)
                                    else f"{r.value:.2f} [{r.ci_low:.2f}, {r.ci_high:.2f}]")
    n = {r.method: r.n_runs for r in rows}
    head = "| | " + " | ".join(f"{m} (n={n[m]})" for m in methods) + " |"
    lines = [head, "|---" * (len(methods) + 1) + "|"]
    for name in order:
        bold = f"**{name}**" if name in ("mean", "IQM", "optimality gap") or name.startswith("P(") else name
        lines.append(f"| {bold} | " + " | ".join(cells.get((name, m), "") for m in methods) + " |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------- the paper
PAPER_MEAN = "mean over the paper's mazes"


@dataclass
class PaperRow:
    """Ours (mean ± s.e. over seeds) beside the paper's published mean ± s.e. for one method and row."""

    method: str
    row: str
    ours: float
    ours_se: float
    n_runs: int
    table: str  # "Table 3" or "Table 2"
    column: str  # the paper's column, e.g. "DR uniform"
    paper: float
    paper_se: float
    p_vs_plr: float = math.nan  # Welch's t-test against the method in the paper's PLR column (NaN: none)
    plr: str = ""  # that method

    @property
    def diff(self) -> float:
        return self.ours - self.paper


def paper_columns(records: Sequence[RunRecord], setting: str) -> dict[str, str | None]:
    """method -> the paper's column for ``setting``, None where the paper has none or the method's
    runs used several generators (no single column fits them)."""
    runs: dict[str, set[tuple[str, str]]] = {}
    for r in records:
        runs.setdefault(r.method, set()).add((r.algorithm or r.method, r.generator))
    return {m: P.column(setting, *next(iter(g))) if len(g) == 1 else None for m, g in runs.items()}


SIGNIFICANCE = 0.05


def plr_method(columns: dict[str, str | None], setting: str) -> str | None:
    """Our method in the paper's PLR column of ``setting`` (``columns``: method -> column), or None."""
    for col in P.PLR_COLUMNS[setting]:  # Table 2's uniform PLR first: its start is nearest the empty rooms'
        for method, c in columns.items():
            if c == col:
                return method
    return None


def row_values(records: Sequence[RunRecord], method: str, row: str) -> list[float]:
    """Each of ``method``'s runs' solved rate on ``row`` (a maze, or PAPER_MEAN: its mean over Table 3's)."""
    runs = [r for r in records if r.method == method]
    if row == PAPER_MEAN:
        return [float(np.mean([r.final[m] for m in P.TABLE3_MAZES])) for r in runs]
    return [r.final[row] for r in runs]


def _p_vs(records: Sequence[RunRecord], method: str, reference: str | None, row: str) -> float:
    if reference is None or method == reference:
        return math.nan
    a, b = row_values(records, method, row), row_values(records, reference, row)
    return welch(a, b)[2] if len(a) >= 2 and len(b) >= 2 else math.nan


def paper_rows(records: Sequence[RunRecord], mazes: Sequence[str], rows: Sequence[Row]) -> list[PaperRow]:
    """The paper's number beside each of ours it has one for (a maze row of the table's mean ± s.e.),
    plus, when every maze of Table 3 was evaluated, our mean over exactly those mazes against its Mean;
    each with Welch's p against our PLR of the paper's column (NaN without one, or under 2 seeds)."""
    cols = {s: paper_columns(records, s) for s in P.SETTINGS}
    plr = {s: plr_method(c, s) for s, c in cols.items()}
    out: list[PaperRow] = []
    for r in rows:
        if r.row not in mazes:
            continue
        setting = P.setting_of(r.row)
        col = cols[setting].get(r.method)
        pub = P.published(setting, col, r.row) if col else None
        if pub is not None:
            out.append(PaperRow(r.method, r.row, r.value, r.se, r.n_runs, P.SETTINGS[setting][0], col, *pub,
                                p_vs_plr=_p_vs(records, r.method, plr[setting], r.row), plr=plr[setting] or ""))
    if set(P.TABLE3_MAZES) <= set(mazes):
        scores = score_matrices(records, mazes)
        idx = [list(mazes).index(m) for m in P.TABLE3_MAZES]
        for m, col in cols["maze"].items():
            if col is None:
                continue
            mean, se = mean_stderr(scores[m][:, idx].mean(axis=1))
            out.append(PaperRow(m, PAPER_MEAN, mean, se, len(scores[m]), "Table 3", col,
                                *P.published("maze", col, P.MEAN), p_vs_plr=_p_vs(records, m, plr["maze"], PAPER_MEAN),
                                plr=plr["maze"] or ""))
    return out


def _within_one_se(cells: Sequence[tuple[float, float]]) -> list[bool]:
    """Which (mean, se) are within one standard error (their own) of the best mean: the paper's bold."""
    best = max(m for m, _ in cells)
    return [m + se >= best - 1e-12 for m, se in cells]


def paper_markdown(paper: Sequence[PaperRow], records: Sequence[RunRecord], methods: Sequence[str]) -> str:
    """Ours, the paper's and ours minus the paper's, a row per maze, three columns per method; bold
    within one s.e. of the row's best (ours among ours, the paper's among its columns shown), * for p < 0.05
    in Welch's t-test against our PLR run of the paper's column."""
    shown = [m for m in methods if any(p.method == m for p in paper)]
    missing = [m for m in methods if m not in shown]
    src = sorted({f"{p.method} = {p.table} {p.column}"
                  + (f" ({P.DESCRIPTIONS[(p.table, p.column)]})" if (p.table, p.column) in P.DESCRIPTIONS else "")
                  for p in paper})
    notes = [f"Paper columns: {'; '.join(src)}." if src else "The paper has no column for these runs."]
    if missing:
        gens = {m: sorted({r.generator for r in records if r.method == m}) for m in missing}
        named = ", ".join(f"{m} (generator {'/'.join(g)})" for m, g in gens.items())
        notes.append(f"No paper column for {named}.")
    if not shown:
        return " ".join(notes) + "\n"
    cells = {(p.row, p.method): p for p in paper}
    order = list(dict.fromkeys(p.row for p in paper))
    lines = ["| | " + " | ".join(f"{m} ours | {m} paper | {m} ours − paper" for m in shown) + " |",
             "|---" * (3 * len(shown) + 1) + "|"]
    for row in order:
        here = [cells[(row, m)] for m in shown if (row, m) in cells]
        ours_bold = dict(zip(map(id, here), _within_one_se([(p.ours, p.ours_se) for p in here])))
        paper_bold = dict(zip(map(id, here), _within_one_se([(p.paper, p.paper_se) for p in here])))
        out = []
        for m in shown:
            p = cells.get((row, m))
            if p is None:
                out += ["", "", ""]
                continue
            ours = f"{p.ours:.2f} ± {p.ours_se:.2f}" + ("\\*" if p.p_vs_plr < SIGNIFICANCE else "")
            theirs = f"{p.paper:.2f} ± {p.paper_se:.2f}"
            out += [f"**{ours}**" if ours_bold[id(p)] else ours, f"**{theirs}**" if paper_bold[id(p)] else theirs,
                    f"{p.diff:+.2f}"]
        lines.append(f"| {f'**{row}**' if row == PAPER_MEAN else row} | " + " | ".join(out) + " |")
    plr = sorted({f"{p.plr} ({p.table} {p.column})" for p in paper if p.plr and p.method == p.plr})
    notes.append("Bold: within one standard error of the row's best mean (ours among ours, the paper's among "
                 "the paper's columns shown here).")
    if any(math.isfinite(p.p_vs_plr) for p in paper):
        notes.append(f"\\*: p < {SIGNIFICANCE} in Welch's two-sided t-test over seeds against PLR, here "
                     f"{', '.join(plr)}.")
    return "\n".join(lines) + "\n\n" + " ".join(notes) + "\n"
