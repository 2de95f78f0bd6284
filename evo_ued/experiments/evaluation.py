"""`evo-ued eval`: evaluate runs or checkpoints, log `eval/final/*` back into each run, print a table."""

from __future__ import annotations

import dataclasses
import os
from collections import Counter, defaultdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from evo_ued.config import MAX_SEED, MAXIMA, from_dict, variant
from evo_ued.config.limits import count_problem, episodes_bytes, memory_problem
from evo_ued.config.trust import TRUST_FLAG, refuse_stored_plugins
from evo_ued.levels import heldout
from evo_ued.levels.heldout import resolve_maze
from evo_ued.tracking.locate import load_checkpoint, store_uri
from evo_ued.tracking.store import open_store
from evo_ued.tracking.uris import check_tracking_uri, resolve_tracking_uri, sqlite_path

if TYPE_CHECKING:
    from evo_ued.student import Student
    from evo_ued.student.evaluate import MazeResult

# torch, scipy and the algorithms are imported where they are used: a bad name, file or run id is
# answered without them (they take ~10 s to import on a busy 2-core machine).


def maze_list(spec: str, setting: str = "maze") -> list[str]:
    """``all`` is the whole suite of the run's setting (mazes, or the lava sets for full-view students)."""
    mazes = heldout.eval_mazes(spec, "view" if setting == "maze" else "full")
    if not mazes:
        raise ValueError(f"--mazes {spec!r} names no maze; give all, held-out names (e.g. SixteenRooms,Maze) "
                         "or level files")
    if spec.strip().lower() == "all":
        return mazes
    for m in mazes:
        resolve_maze(m)  # fail before any work on a bad name or file
    return mazes


def check_episodes(episodes: object, mazes: list[str], flag: str = "--episodes") -> None:
    """ValueError (one line) unless ``episodes`` is a count in [1, the training config's eval_episodes
    maximum] whose episodes, played at once on the largest of ``mazes``, fit this machine's memory."""
    problem = count_problem(flag, episodes, 1, MAXIMA["eval_episodes"])  # type: ignore[arg-type]
    if problem:
        raise ValueError(problem)
    sizes = {m: _cells(resolve_maze(m)) for m in mazes}
    if sizes:
        big = max(sizes, key=sizes.__getitem__)
        problem = memory_problem(episodes_bytes(episodes, sizes[big]),  # type: ignore[arg-type]
                                 f"{flag} {episodes:,} played at once on {big} ({sizes[big]:,} cells)",
                                 f"lower {flag}")
        if problem:
            raise ValueError(problem)


def check_seed(seed: object, flag: str = "--seed") -> None:
    """ValueError unless ``seed`` is an int every random stream takes ([0, MAX_SEED], as a run's)."""
    problem = count_problem(flag, seed, 0, MAX_SEED)  # type: ignore[arg-type]
    if problem:
        raise ValueError(problem)


def _cells(maze: "heldout.HeldoutMaze | heldout.FileMaze") -> int:
    if isinstance(maze, heldout.FileMaze):
        return maze.level.width * maze.level.height
    return maze.size ** 2


def load_student(state: dict) -> "Student":
    """The checkpoint's student on this machine's device (``auto``), wherever it was trained."""
    from evo_ued.algorithms.learner import make_student

    cfg = dataclasses.replace(from_dict(state["config"]), device="auto", backend="auto")
    student = make_student(cfg)
    student.load_state_dict(state["loop"]["student"])
    student.eval()
    return student


def check_checkpoint(path: str | os.PathLike, state: dict, trusted: bool, opt_in: str = TRUST_FLAG) -> None:
    """A checkpoint's config is stored data: the trust rule (docs/trust.md) before anything uses it."""
    refuse_stored_plugins(from_dict(state["config"]), f"checkpoint {path}'s config", what="a checkpoint",
                          trusted=trusted, opt_in=opt_in)


EVAL_DIR = Path("runs") / "eval"


def run_eval(targets: list[str], mazes_spec: str, episodes: int, seed: int, tracking_uri: str | None,
             log: bool = True, trust_plugins: bool = False,
             checkpoint_dir: str | None = None) -> tuple[str, str | None]:
    """(the results table, None or why logging back failed). Results are never lost: when a log-back
    fails, the table is also written to a file under runs/eval/ and the message names it.

    Every checkpoint is read and held to the trust rule (:func:`check_checkpoint`) before the first
    evaluation; ``checkpoint_dir`` is a folder the user names (``--checkpoint-dir``)."""
    check_episodes(episodes, maze_list(mazes_spec))  # a bad count, name or file before any checkpoint is read
    check_seed(seed)
    if not tracking_uri:  # the default store, looked up once for every target and the log-back
        tracking_uri = store_uri(None)
    if log:  # a dead server or a missing driver before the evaluation, not after it
        check_tracking_uri(tracking_uri)
    loaded = []
    for t in targets:
        path, state = load_checkpoint(t, tracking_uri, checkpoint_dir)
        check_checkpoint(path, state, trust_plugins)
        loaded.append((t, path, state))
    from evo_ued.algorithms.registry import algorithm_name
    from evo_ued.common.threads import torch_threads
    from evo_ued.experiments.stats import iqm_ci, mean_stderr
    from evo_ued.student.evaluate import evaluate, results_metrics

    failures: list[str] = []
    done = []   # (algorithm, variant, seed, run id, path, updates, results)
    # Each method's name before any evaluation: a trusted plugin algorithm that cannot be imported fails
    # here, not after minutes of evaluation whose results it would lose.
    names = [algorithm_name(from_dict(state["config"])) for _, _, state in loaded]
    for (target, path, state), name in zip(loaded, names):
        cfg = from_dict(state["config"])
        mazes = maze_list(mazes_spec, "maze" if cfg.observation == "view" else "lava")
        with torch_threads(cfg.act_threads):
            results = evaluate(load_student(state), mazes, episodes, seed, reward=cfg.reward)
        updates = int(state["loop"]["counters"]["updates"])
        if log and state.get("run_id"):
            try:
                log_back(tracking_uri, state["run_id"], results_metrics(results, prefix="eval/final"), updates)
            except Exception as exc:  # noqa: BLE001 - any store failure; the results must survive it
                failures.append(f"run {state['run_id']}: {' '.join(str(exc).split())[:300]}")
        done.append((name, variant(cfg), cfg.seed, state.get("run_id", "?"), path, updates, results))
    # A method is a variant: named by its algorithm, and by the variant where one algorithm has several.
    variants: dict[str, set[str]] = defaultdict(set)
    for algo, var, *_ in done:
        variants[algo].add(var)
    by_method: dict[str, list[list[MazeResult]]] = defaultdict(list)
    seeds: dict[str, list[tuple[int, str]]] = defaultdict(list)
    lines = []
    for algo, var, run_seed, run_id, path, updates, results in done:
        method = f"{algo} [{var}]" if len(variants[algo]) > 1 else algo
        by_method[method].append(results)
        seeds[method].append((run_seed, run_id))
        lines.append(f"{method} run {run_id} ({path}, {updates} updates)")
        lines.append(f"  {'maze':<22} {'solved':>7} {'return':>7}")
        for r in results:
            lines.append(f"  {r.name:<22} {r.solved_rate:>7.2f} {r.mean_return:>7.3f}")
        lines.append(f"  {'mean':<22} {np.mean([r.solved_rate for r in results]):>7.2f} "
                     f"{np.mean([r.mean_return for r in results]):>7.3f}")
    for method, pairs in seeds.items():
        for s_, n in sorted(Counter(s_ for s_, _ in pairs).items()):
            if n > 1:
                ids = ", ".join(rid[:8] for x, rid in pairs if x == s_)
                lines.append(f"warning: {method} has seed {s_} {n} times (runs {ids}): they count as separate runs")
    # Statistics over runs only where a method has several: one run has no standard error.
    several = {method: runs for method, runs in by_method.items() if len(runs) > 1}
    if several:
        lines.append("")
        lines.append("per method: solved rate mean ± standard error over runs; IQM over runs x mazes [95% bootstrap CI]")
        for method, runs in several.items():
            solved = np.array([[r.solved_rate for r in res] for res in runs])  # [runs, mazes]
            lines.append(f"{method} ({len(runs)} runs)")
            for j, name in enumerate(r.name for r in runs[0]):
                m, se = mean_stderr(solved[:, j])
                lines.append(f"  {name:<22} {m:.2f} ± {se:.2f}")
            m, se = mean_stderr(solved.mean(axis=1))
            iqm, lo, hi = iqm_ci(solved, seed=seed)
            lines.append(f"  {'mean':<22} {m:.2f} ± {se:.2f}   IQM {iqm:.2f} [{lo:.2f}, {hi:.2f}]")
    table = "\n".join(lines)
    if not failures:
        return table, None
    return table, f"could not log the results back ({'; '.join(failures)}); the table is saved in {_save(table)}"


def _save(table: str) -> Path:
    """The table in a new file under runs/eval/ (a temp folder if that is not writable)."""
    import tempfile
    import time

    name = f"eval-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
    for folder in (EVAL_DIR, Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / name).write_text(table + "\n", encoding="utf-8")
            return folder / name
        except OSError:
            continue
    raise OSError(f"cannot save the evaluation table: neither {EVAL_DIR} nor the temp folder is writable")


def log_back(tracking_uri: str | None, run_id: str, metrics: dict[str, float], step: int) -> None:
    import time

    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    uri = resolve_tracking_uri(tracking_uri, create=False)
    path = sqlite_path(uri)
    if path is not None and not Path(path).is_file():
        raise ValueError(f"tracking store {path} does not exist (give the run's store with --tracking-uri)")
    open_store(uri)
    client = MlflowClient(uri)
    client.get_run(run_id)  # 'not found' is said before any write
    now = int(time.time() * 1000)
    client.log_batch(run_id, metrics=[Metric(k, float(v), now, step) for k, v in metrics.items()])
