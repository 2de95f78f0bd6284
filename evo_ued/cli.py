"""The `evo-ued` command: run, eval, ui, show, sweep, report.

`evo-ued run` flags are generated from :class:`evo_ued.config.RunConfig` (the field docstrings are the
--help text), so the config dataclass is the single source of truth for flags, help, logged params
and checkpoints. Precedence: preset < --config FILE.toml < flags. Every bad input is one line on
stderr and exit status 2, before any work starts.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import sys
import textwrap
from typing import Any, Sequence

from . import config as C

USAGE = """usage: evo-ued COMMAND [options]

commands:
  run    train a student with ACCEL / Robust PLR / PLR / DR, tracked in MLflow (evo-ued run --help)
  eval   zero-shot evaluation of runs or checkpoints on the held-out mazes (evo-ued eval --help)
  ui     MLflow's UI on the run store, bound to 127.0.0.1 (evo-ued ui --help)
  show   render a level file or held-out maze to PNG and print its metrics (evo-ued show --help)
  sweep  a presets x seeds grid of runs on Ray, as MLflow child runs of one sweep (evo-ued sweep --help)
  report the paper's table (rliable statistics) and figures for a sweep or runs (evo-ued report --help)
"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors that name what is allowed."""

    def error(self, message: str) -> None:  # type: ignore[override]
        if message.startswith("unrecognized arguments"):
            message += f"; see '{self.prog} --help' for the allowed options"
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (a string literal right after a field) of a dataclass."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for prev, node in zip(body, body[1:]):
        if (isinstance(prev, ast.AnnAssign) and isinstance(prev.target, ast.Name)
                and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            docs[prev.target.id] = " ".join(node.value.value.split())
    return docs


def _add_fields(parser: argparse.ArgumentParser, cls: type, defaults: Any, prefix: str = "") -> None:
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name == "ppo":
            group = parser.add_argument_group("PPO settings")
            _add_fields(group, type(defaults.ppo), defaults.ppo, prefix="ppo.")
            continue
        flag = "--" + prefix + f.name.replace("_", "-")
        dest = (prefix + f.name).replace(".", "__")
        default = getattr(defaults, f.name)
        help_text = f"{docs.get(f.name, '')} (default: {default})".replace("%", "%%")
        if isinstance(default, bool):
            parser.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        elif isinstance(default, int):
            parser.add_argument(flag, dest=dest, type=int, default=None, metavar="N", help=help_text)
        elif isinstance(default, float):
            parser.add_argument(flag, dest=dest, type=float, default=None, metavar="X", help=help_text)
        else:
            parser.add_argument(flag, dest=dest, type=str, default=None, metavar="TEXT", help=help_text)


def parse_run_args(argv: Sequence[str]) -> tuple[C.RunConfig, str | None, bool | None]:
    """(config, resume checkpoint path, progress) from `evo-ued run` arguments."""
    pre = _Parser(add_help=False, prog="evo-ued run")
    pre.add_argument("--preset")
    pre.add_argument("--config")
    pre.add_argument("--resume")
    pre.add_argument("--tracking-uri")
    known, _ = pre.parse_known_args(argv)
    file_values = C.load_toml(known.config) if known.config else {}
    resume_path = None
    if known.resume:
        # Resuming starts from the checkpoint's own config; flags may change only the resumable keys.
        # The checkpoint's config names its store; --tracking-uri (a flag like any other) overrides it.
        from .locate import load_checkpoint

        path, state = load_checkpoint(known.resume, known.tracking_uri)
        resume_path = str(path)
        base = C.from_dict(state["config"])
        if known.preset:
            base = C.apply_overrides(base, {"preset": known.preset, **C.PRESETS.get(known.preset, {})}, "--preset")
    else:
        preset = known.preset or file_values.get("preset", "accel")
        base = C.preset_config(str(preset))
    if file_values:
        base = C.apply_overrides(base, file_values, known.config)

    parser = _Parser(prog="evo-ued run", description=(
        "Train a student by evolving levels (ACCEL; PLR and DR are presets). "
        "Precedence: --preset, then --config FILE.toml (keys = the option names with underscores, "
        "PPO settings in a [ppo] table), then flags."))
    parser.add_argument("--config", metavar="FILE.toml", help="TOML file of config values (flags override it)")
    parser.add_argument("--resume", metavar="RUN_ID|CHECKPOINT",
                        help="continue a run from its newest checkpoint (or a checkpoint file), in the same MLflow run; "
                             "a run id is looked up in --tracking-uri's store, from any directory")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar (default: when stderr is a terminal with a width; otherwise, and with "
                             "--no-progress, a status line every --status-every seconds)")
    parser.add_argument("--trust-plugins", action="store_true",
                        help="with --resume: import the module:function plugins the checkpoint's config names")
    _add_fields(parser, C.RunConfig, base)
    ns = parser.parse_args(argv)
    flags: dict[str, Any] = {}
    ppo: dict[str, Any] = {}
    for key, value in vars(ns).items():
        if value is None or key in ("config", "resume", "progress", "trust_plugins"):
            continue
        if key.startswith("ppo__"):
            ppo[key[5:]] = value
        else:
            flags[key] = value
    if ppo:
        flags["ppo"] = ppo
    cfg = C.apply_overrides(base, flags, "flags")
    if resume_path is not None and not ns.trust_plugins:
        _refuse_checkpoint_plugins(base, {**file_values, **flags})
    return cfg, resume_path, ns.progress


def _refuse_checkpoint_plugins(saved: C.RunConfig, given: dict[str, Any]) -> None:
    """A checkpoint's config is data: a plugin it names is imported (run) only when the user names it too."""
    for key, spec in C.plugin_specs(saved):
        value = given.get(key, "")
        if spec not in (C.split_list(value) if isinstance(value, str) else value):
            flag = "--" + key.replace("_", "-")
            raise C.ConfigError(f"the checkpoint's config names the plugin {key}={spec!r}; a checkpoint is not trusted "
                                f"to import code: give {flag} {spec} on the command line (or --trust-plugins)")


def cmd_run(argv: Sequence[str]) -> int:
    from .errors import CheckpointError

    cfg, resume, progress = parse_run_args(argv)  # before the heavy imports: `run --help` stays fast
    from .run import run

    try:
        result = run(cfg, resume=resume, progress=progress)
    except CheckpointError:
        raise  # a bad resume target: main() reports it as bad input
    except RuntimeError as exc:
        print(f"evo-ued run: {exc}", file=sys.stderr)
        return 1
    print(f"run {result.run_id}: {result.status.lower()} at {result.updates} updates; checkpoint {result.checkpoint}")
    return 130 if result.status == "KILLED" else 0


def cmd_eval(argv: Sequence[str]) -> int:
    parser = _Parser(prog="evo-ued eval", description="Zero-shot evaluation with the paper's protocol "
                     "(sampled actions, solved = return > 0, each maze's own horizon); logged back into each run "
                     "as eval/final/*. Several runs of a method give its mean, standard error and IQM with a bootstrap CI. "
                     "A run id is looked up in --tracking-uri's store, from any directory.")
    parser.add_argument("targets", nargs="+", metavar="RUN_ID|CHECKPOINT")
    parser.add_argument("--mazes", default="all", help="all, comma-separated held-out names, or level files (default: all)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per maze (default: 100)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (default: 0)")
    parser.add_argument("--tracking-uri", default=None, help="MLflow store (default: MLFLOW_TRACKING_URI, else sqlite:///runs/mlflow.db)")
    parser.add_argument("--no-log", action="store_true", help="do not log results back into the runs")
    ns = parser.parse_args(argv)
    from .evaluation_cli import run_eval

    table, log_failure = run_eval(ns.targets, ns.mazes, ns.episodes, ns.seed, ns.tracking_uri, log=not ns.no_log)
    print(table)
    if log_failure:
        print(f"evo-ued eval: {log_failure}", file=sys.stderr)
        return 1
    return 0


def cmd_ui(argv: Sequence[str]) -> int:
    parser = _Parser(prog="evo-ued ui", description="Start MLflow's UI on the run store (127.0.0.1); Ctrl-C stops it and its workers.")
    parser.add_argument("--tracking-uri", default=None, help="MLflow store (default: MLFLOW_TRACKING_URI, else sqlite:///runs/mlflow.db)")
    parser.add_argument("--port", type=int, default=5000, help="port (default: 5000)")
    ns = parser.parse_args(argv)
    from .ui import serve_ui

    try:
        return serve_ui(ns.tracking_uri, port=ns.port)
    except RuntimeError as exc:  # the server exited or did not answer
        print(f"evo-ued ui: {_one_line(exc)}", file=sys.stderr)
        return 1


def cmd_show(argv: Sequence[str]) -> int:
    parser = _Parser(prog="evo-ued show", description="Render a level to PNG and print its metrics.")
    parser.add_argument("target", metavar="LEVEL_FILE|HELDOUT_NAME")
    parser.add_argument("-o", "--out", default=None, help="output PNG (default: <name>.png)")
    ns = parser.parse_args(argv)
    from .show import show

    print(show(ns.target, ns.out))
    return 0


def cmd_sweep(argv: Sequence[str]) -> int:
    from .sweep import main as sweep_main

    return sweep_main(argv)


def cmd_report(argv: Sequence[str]) -> int:
    from .report_cli import main as report_main

    return report_main(argv)


COMMANDS = {"run": cmd_run, "eval": cmd_eval, "ui": cmd_ui, "show": cmd_show, "sweep": cmd_sweep, "report": cmd_report}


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
    from .errors import CheckpointError

    try:
        return cmd(argv[1:])
    except (ValueError, OSError, CheckpointError) as exc:
        # Every bad input (values, names, files, stores, checkpoints) from any command: one line, status 2.
        print(f"evo-ued {argv[0]}: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.strerror:
        text = f"{exc.filename + ': ' if exc.filename else ''}{exc.strerror}"
    return text or type(exc).__name__


if __name__ == "__main__":
    raise SystemExit(main())
