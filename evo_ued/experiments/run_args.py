"""`evo-ued run`'s arguments: flags generated from :class:`evo_ued.config.RunConfig` (the field
docstrings are the --help text), so the config dataclass is the single source of truth for flags,
help, logged params and checkpoints. Precedence: preset < --config FILE.toml < flags. Shared by the
CLI and `evo-ued sweep` (which passes every run flag through)."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import os
import sys
import textwrap
from pathlib import Path
from typing import Any, Sequence

from evo_ued import config as C
from evo_ued.common.logs import VERBOSE_HELP
from evo_ued.common.paths import PathEscapeError
from evo_ued.config.trust import refuse_stored_plugins
from evo_ued.tracking.locate import LoadedCheckpoint, load_checkpoint
from evo_ued.tracking.runlock import check_free


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors that name what is allowed, and no abbreviated flags: ``--pre``
    is an error, not ``--preset`` (or, passed through a sweep, a silent other setting)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        if self.add_help:  # `evo-ued` reads --verbose before the command's parser (evo_ued.common.logs)
            self.add_argument("--verbose", action="store_true", default=None, help=VERBOSE_HELP)

    def error(self, message: str) -> None:  # type: ignore[override]
        if message.startswith("unrecognized arguments"):
            message += f"; see '{self.prog} --help' for the allowed options"
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def add_trust_flags(parser: argparse.ArgumentParser, named_by: str, where: str) -> None:
    """The two opt-ins of every command that reads a run's stored data (docs/trust.md): ``named_by``
    says which stored data names the plugins --trust-plugins imports, ``where`` whose checkpoints DIR holds."""
    parser.add_argument("--trust-plugins", action="store_true",
                        help=f"import the module:function plugins {named_by} "
                             "(stored data is not trusted to run code otherwise; docs/trust.md)")
    parser.add_argument("--checkpoint-dir", default=None, metavar="DIR",
                        help=f"{where} checkpoints are also looked for in DIR/<run id>; a run's stored "
                             "checkpoint_dir is followed only inside DIR or the store's checkpoint folder")


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (a string literal right after a field) of a dataclass."""
    return dict(_field_docs(cls))


@functools.cache  # parsing the class's source takes ~100 ms, and a sweep's grid builds a parser per cell
def _field_docs(cls: type) -> tuple[tuple[str, str], ...]:
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for prev, node in zip(body, body[1:]):
        if (isinstance(prev, ast.AnnAssign) and isinstance(prev.target, ast.Name)
                and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            docs[prev.target.id] = " ".join(node.value.value.split())
    return tuple(docs.items())


def _int_or_all(text: str) -> int:
    """``all`` is 0, a count's "every one" (C.ALL_KEYS)."""
    if text.strip().lower() == "all":
        return 0
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid value {text!r}: give a count or all") from None


def _add_run_fields(parser: argparse.ArgumentParser, defaults: C.RunConfig) -> None:
    """RunConfig's flags, one --help group per section (:data:`evo_ued.config.SECTIONS`)."""
    for title, keys in C.SECTIONS.items():
        _add_fields(parser.add_argument_group(f"settings of {title}"), C.RunConfig, defaults, only=keys)


def _add_fields(parser: argparse.ArgumentParser, cls: type, defaults: Any, prefix: str = "",
                only: tuple[str, ...] | None = None) -> None:
    docs = field_docs(cls)
    allowed = C.choices(cls)
    for f in dataclasses.fields(cls):
        if f.name == "algo" or (only is not None and f.name not in only):  # algo: _add_algorithm_settings
            continue
        if f.name == "ppo":
            _add_fields(parser, type(defaults.ppo), defaults.ppo, prefix="ppo.")
            continue
        flag = "--" + prefix + f.name.replace("_", "-")
        dest = (prefix + f.name).replace(".", "__")
        default = getattr(defaults, f.name)
        help_text = f"{docs.get(f.name, '')} (default: {default})".replace("%", "%%")
        if isinstance(default, bool):
            parser.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        elif isinstance(default, int) and f.name in C.ALL_KEYS:
            parser.add_argument(flag, dest=dest, type=_int_or_all, default=None, metavar="N|all", help=help_text)
        elif isinstance(default, int):
            parser.add_argument(flag, dest=dest, type=int, default=None, metavar="N", help=help_text)
        elif isinstance(default, float):
            parser.add_argument(flag, dest=dest, type=float, default=None, metavar="X", help=help_text)
        elif f.name in allowed:
            parser.add_argument(flag, dest=dest, choices=allowed[f.name], default=None, help=help_text)
        else:
            parser.add_argument(flag, dest=dest, type=str, default=None, metavar="TEXT", help=help_text)


def parse_run_args(argv: Sequence[str]) -> tuple[C.RunConfig, str | None, bool | None]:
    """(config, resume checkpoint path, progress) from `evo-ued run` arguments."""
    pre = Parser(add_help=False, prog="evo-ued run")
    pre.add_argument("--preset")
    pre.add_argument("--config")
    pre.add_argument("--resume")
    pre.add_argument("--tracking-uri")
    pre.add_argument("--checkpoint-dir")
    pre.add_argument("--algorithm")
    known, _ = pre.parse_known_args(argv)
    file_values = C.load_toml(known.config) if known.config else {}
    resume_path = None
    if known.resume:
        # Resuming starts from the checkpoint's own config; flags may change only the resumable keys.
        # The checkpoint's config names its store; --tracking-uri (a flag like any other) overrides it.
        path, state = load_checkpoint(known.resume, known.tracking_uri, known.checkpoint_dir)
        check_free(path.parent, str(state.get("run_id", known.resume)))  # a run still training: now, in one line
        resume_path = LoadedCheckpoint(path, state)  # run() checks it without reading the file again
        if not (known.checkpoint_dir or file_values.get("checkpoint_dir")):
            check_resume_folder(path, state)
        base = C.from_dict(state["config"])
        if known.preset:
            base = C.apply_overrides(base, {"preset": known.preset, **C.PRESETS.get(known.preset, {})}, "--preset")
    else:
        preset = known.preset or file_values.get("preset", "accel")
        base = C.preset_config(str(preset))
    if file_values:
        base = C.apply_overrides(base, file_values, known.config)

    parser = Parser(prog="evo-ued run", description=(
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
                        help="with --resume: import the module:function plugins the checkpoint's config names "
                             "(docs/trust.md)")
    _add_run_fields(parser, base)
    if resume_path is None:  # a resume keeps the run's algorithm and its settings
        _add_algorithm_settings(parser, known.algorithm or base.algorithm, base.algo)
    ns = parser.parse_args(argv)
    flags: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {"ppo": {}, "algo": {}}
    for key, value in vars(ns).items():
        if value is None or key in ("config", "resume", "progress", "trust_plugins", "verbose"):
            continue
        section, _, name = key.partition("__")
        if name:
            sections[section][name] = value
        else:
            flags[key] = value
    flags.update({k: v for k, v in sections.items() if v})
    cfg = C.apply_overrides(base, flags, "flags")
    if resume_path is not None:  # the command line's own values (flags, the user's --config file) are trusted
        refuse_stored_plugins(base, "the checkpoint's config", what="a checkpoint", given={**file_values, **flags},
                              trusted=ns.trust_plugins)
    C.check_values(cfg)  # at parse time: a bad number is refused before a store, a plugin or a run is touched
    if resume_path is None:  # a resume may change only keys every algorithm reads (budgets, intervals)
        C.check_reads(cfg, [*file_values, *flags])
    return cfg, resume_path, ns.progress


def _add_algorithm_settings(parser: argparse.ArgumentParser, spec: str, given: dict[str, Any]) -> None:
    """``--algo.NAME`` flags for the settings a user's ``module:Class`` algorithm declares (its
    ``Settings`` dataclass), shown in --help as its own group. The built-in algorithms declare none, and
    their names are not imported here: `evo-ued run --help` stays free of torch."""
    if ":" not in spec:
        return
    from evo_ued.algorithms.contract import settings
    from evo_ued.algorithms.registry import CONTRACT, algorithm_class

    cls = algorithm_class(C.RunConfig(algorithm=spec), CONTRACT)  # a class missing a method: said in full, now
    current = settings(cls, given)
    if current is not None:
        group = parser.add_argument_group(f"settings of the algorithm {spec} (--algo.NAME; an [algo] TOML table)")
        _add_fields(group, type(current), current, prefix="algo.")


def check_resume_folder(path: str | os.PathLike, state: dict[str, Any]) -> None:
    """The folder a resumed run writes its checkpoints to comes from the checkpoint's config, which is
    stored data (docs/trust.md): it is followed only when the checkpoint was read from it (as
    ``<checkpoint_dir>/<run id>/ckpt-N.pt``); else the user names one with --checkpoint-dir."""
    stored = state["config"].get("checkpoint_dir")
    if not stored:
        return  # the store's default folder, as a new run
    found = Path(os.path.realpath(path)).parent
    if Path(os.path.realpath(stored)) / str(state.get("run_id") or "") != found:
        raise PathEscapeError(f"the checkpoint's config names checkpoint_dir {stored!r}, not the folder it was read "
                              f"from ({found.parent}); a resumed run writes only where you say: give --checkpoint-dir "
                              f"{found.parent} (or another folder of yours)")
