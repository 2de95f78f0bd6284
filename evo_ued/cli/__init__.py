"""The `evo-ued` command: run, eval, ui, show, sweep, report, runs.

`evo-ued run` flags come from :mod:`evo_ued.experiments.run_args`. Every bad input is one line on stderr and exit
status 2, before any work starts.
"""

from __future__ import annotations

import os
import sys
from typing import Sequence

from evo_ued.common.errors import CheckpointError
from evo_ued.common.logs import quiet_third_party
from evo_ued.experiments.run_args import Parser, add_trust_flags, parse_run_args  # noqa: F401 - parse_run_args is part of the CLI's API
from evo_ued.tracking.catalog import table
from evo_ued.tracking.locate import load_checkpoint, store_uri

USAGE = """usage: evo-ued COMMAND [options]

commands:
  run    train a student with ACCEL / Robust PLR / PLR / DR, tracked in MLflow (evo-ued run --help)
  eval   zero-shot evaluation of runs or checkpoints on the held-out mazes (evo-ued eval --help)
  ui     MLflow's UI on the run store, bound to 127.0.0.1 (evo-ued ui --help)
  show   render a level to PNG and print its metrics; with --run, a GIF of the run's student playing it
  sweep  a presets x --grid settings x seeds grid of runs on Ray, as MLflow child runs of one sweep (evo-ued sweep --help)
  report the paper's table (rliable statistics) and figures for a sweep or runs (evo-ued report --help)
  runs   list a store's runs: id, name, variant, state, updates, held-out solved, start (evo-ued runs --help)

every command takes --verbose: third-party INFO logs (MLflow, alembic, Ray, Starlette), off by default
"""


def cmd_run(argv: Sequence[str]) -> int:
    cfg, resume, progress = parse_run_args(argv)  # before the heavy imports: `run --help` stays fast
    from evo_ued.experiments.run import run

    try:
        result = run(cfg, resume=resume, progress=progress)
    except CheckpointError:
        raise  # a bad resume target: main() reports it as bad input
    except RuntimeError as exc:
        print(f"evo-ued run: {exc}", file=sys.stderr)
        return 1
    print(result.summary())
    return 130 if result.status == "KILLED" else 0


def cmd_eval(argv: Sequence[str]) -> int:
    parser = Parser(prog="evo-ued eval", description="Zero-shot evaluation with the paper's protocol "
                     "(sampled actions, solved = return > 0, each maze's own horizon); logged back into each run "
                     "as eval/final/*. Several runs of a method give its mean, standard error and IQM with a bootstrap CI. "
                     "A run id is looked up in --tracking-uri's store, from any directory.")
    parser.add_argument("targets", nargs="+", metavar="RUN_ID|CHECKPOINT")
    parser.add_argument("--mazes", default="all", help="all, comma-separated held-out names, or level files (default: all)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per maze (default: 100)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (default: 0)")
    parser.add_argument("--tracking-uri", default=None, help="MLflow store (default: MLFLOW_TRACKING_URI, else the nearest runs/mlflow.db at or above the current folder)")
    parser.add_argument("--no-log", action="store_true", help="do not log results back into the runs")
    _add_trust_flags(parser)
    ns = parser.parse_args(argv)
    from evo_ued.experiments.evaluation import run_eval

    table, log_failure = run_eval(ns.targets, ns.mazes, ns.episodes, ns.seed, ns.tracking_uri, log=not ns.no_log,
                                  trust_plugins=ns.trust_plugins, checkpoint_dir=ns.checkpoint_dir)
    print(table)
    if log_failure:
        print(f"evo-ued eval: {log_failure}", file=sys.stderr)
        return 1
    return 0


def _add_trust_flags(parser: Parser) -> None:
    add_trust_flags(parser, "a checkpoint's config or a store names", "a run id's")


def cmd_ui(argv: Sequence[str]) -> int:
    parser = Parser(prog="evo-ued ui", description="Start MLflow's UI on the run store (127.0.0.1); Ctrl-C stops it and its workers.")
    parser.add_argument("--tracking-uri", default=None, help="MLflow store (default: MLFLOW_TRACKING_URI, else the nearest runs/mlflow.db at or above the current folder)")
    parser.add_argument("--port", type=int, default=5000, help="port (default: 5000)")
    parser.add_argument("--experiment", default=None,
                        help="experiment whose comparison view to open (default: the one of the latest evo-ued run)")
    parser.add_argument("--no-browser", action="store_true", help="print the link only; do not open a browser")
    ns = parser.parse_args(argv)
    from evo_ued.tracking.ui import serve_ui

    try:
        return serve_ui(ns.tracking_uri, port=ns.port, experiment=ns.experiment, browser=not ns.no_browser)
    except RuntimeError as exc:  # the server exited or did not answer
        print(f"evo-ued ui: {_one_line(exc)}", file=sys.stderr)
        return 1


def cmd_show(argv: Sequence[str]) -> int:
    parser = Parser(prog="evo-ued show", description="Render a level to PNG and print its metrics; with --run, play "
                    "the run's student on it (evaluation's sampled actions) and write the episode as an animated GIF.")
    parser.add_argument("target", metavar="LEVEL_FILE|HELDOUT_NAME")
    parser.add_argument("-o", "--out", default=None,
                        help="output PNG (default: <name>.png); with --run a GIF (default: <name>-<run id>.gif)")
    parser.add_argument("--run", metavar="RUN_ID|CHECKPOINT", default=None,
                        help="play this run's student (its newest checkpoint, found as evo-ued eval finds it)")
    parser.add_argument("--seed", type=int, default=0,
                        help="with --run: seed of the sampled actions and of a procedural maze's level (default: 0)")
    parser.add_argument("--tracking-uri", default=None, help="with --run: the run's MLflow store (default: "
                        "MLFLOW_TRACKING_URI, else the nearest runs/mlflow.db at or above the current folder)")
    _add_trust_flags(parser)
    ns = parser.parse_args(argv)
    if ns.run is None:
        for flag, value in (("--seed", ns.seed != 0), ("--tracking-uri", ns.tracking_uri),
                            ("--trust-plugins", ns.trust_plugins), ("--checkpoint-dir", ns.checkpoint_dir)):
            if value:
                raise ValueError(f"{flag} applies to an episode: give --run RUN_ID|CHECKPOINT as well")
        from evo_ued.cli.show import show

        print(show(ns.target, ns.out))
        return 0
    from evo_ued.api import RunCheckpoint, episode_gif
    from evo_ued.experiments.evaluation import check_checkpoint
    from evo_ued.levels.heldout import resolve_maze

    resolve_maze(ns.target)  # a bad name or file before any checkpoint is read
    found, state = load_checkpoint(ns.run, ns.tracking_uri, ns.checkpoint_dir)
    check_checkpoint(found, state, ns.trust_plugins)  # the API's check, in the command line's words
    path, episode = episode_gif(ns.target, RunCheckpoint(found, state, trusted=True), ns.out, seed=ns.seed)
    print(f"{episode.summary()}\nepisode: {path} ({episode.steps + 1} frames)")
    return 0


def cmd_sweep(argv: Sequence[str]) -> int:
    from evo_ued.experiments.sweep import main as sweep_main

    return sweep_main(argv)


def cmd_report(argv: Sequence[str]) -> int:
    from evo_ued.cli.report import main as report_main

    return report_main(argv)


def cmd_runs(argv: Sequence[str]) -> int:
    parser = Parser(prog="evo-ued runs", description="List the runs of a store, newest first: id, name, variant, "
                    "state, updates, held-out solved rate (the final evaluation's, else the last during training) "
                    "and start time. Reads only: a missing store is an error, never created.")
    parser.add_argument("--experiment", default=None, help="only this experiment's runs (default: every experiment)")
    parser.add_argument("--sweep", default=None, metavar="SWEEP_ID", help="only this sweep's runs")
    parser.add_argument("--state", default=None, metavar="STATE",
                        help="only runs in this state: running, finished, failed, killed")
    parser.add_argument("--json", action="store_true", help="print a JSON list of objects instead of a table")
    parser.add_argument("--tracking-uri", default=None, help="MLflow store (default: MLFLOW_TRACKING_URI, else the "
                        "nearest runs/mlflow.db at or above the current folder)")
    ns = parser.parse_args(argv)
    import json

    from evo_ued.api import list_runs

    rows = list_runs(ns.tracking_uri, experiment=ns.experiment, sweep=ns.sweep, state=ns.state)
    if ns.json:
        print(json.dumps(rows, indent=1))
        return 0
    if rows:
        print(table(rows))
    print(f"{len(rows)} run{'s' * (len(rows) != 1)} in {store_uri(ns.tracking_uri)}")
    return 0


COMMANDS = {"run": cmd_run, "eval": cmd_eval, "ui": cmd_ui, "show": cmd_show, "sweep": cmd_sweep, "report": cmd_report, "runs": cmd_runs}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE, end="")
        return 0
    cmd = COMMANDS.get(argv[0])
    if cmd is None:
        print(f"evo-ued: error: unknown command '{argv[0]}'; allowed: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    # Every command takes --verbose (each parser lists it); it is read here, before MLflow or Ray is imported.
    head = argv[:argv.index("--")] if "--" in argv else argv
    verbose = "--verbose" in head[1:]
    if verbose:
        argv.remove("--verbose")
    quiet_third_party(verbose)

    try:
        return cmd(argv[1:])
    except (ValueError, OSError, CheckpointError) as exc:
        # Every bad input (values, names, files, stores, checkpoints) from any command: one line, status 2.
        print(f"evo-ued {argv[0]}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C (or plugin code) before a run exists, or outside one: one line
        print(f"evo-ued {argv[0]}: interrupted{': ' + str(exc) if str(exc) else ''}", file=sys.stderr)
        return 130


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.strerror:
        text = f"{exc.filename + ': ' if exc.filename else ''}{exc.strerror}"
    return text or type(exc).__name__

