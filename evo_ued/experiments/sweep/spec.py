"""What a sweep is: its cells (presets x grid settings x seeds) and each cell's RunConfig.

The spec is stored on the parent run (JSON) so `--resume` rebuilds the same cells; a stored spec is
store data, so :func:`check_stored` checks its shape before anything reads it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import re
from dataclasses import dataclass, field
from typing import Any, Sequence

from evo_ued import config as C
from evo_ued.experiments.run_args import parse_run_args

MAX_CELLS = 10_000  # runs in one sweep: each is a training run and an MLflow child run
# Run flags the sweep sets itself, and what to give `evo-ued sweep` instead.
RUN_FLAGS_OWNED = {
    "--preset": "--presets", "--seed": "--seeds", "--resume": "--resume SWEEP_ID", "--experiment": "--experiment",
    "--tracking-uri": "--tracking-uri", "--checkpoint-dir": "--checkpoint-root",
    "--run-name": "nothing: each run is named <variant>-s<seed>",
}


class SweepError(ValueError):
    """Bad sweep input (one line; exit status 2 before any work)."""


@dataclass(frozen=True)
class Cell:
    """One run of the sweep: a preset, the grid's settings (``(key, value text)`` pairs, in grid
    order; none without ``--grid``) and a seed."""

    preset: str
    seed: int
    settings: tuple[tuple[str, str], ...] = ()

    @property
    def setting(self) -> str:
        """The grid's settings as text, ``replay_prob=0.9+editor=learned`` ("" without a grid): the
        child run's ``sweep.cell`` tag, which tells cells of one preset and seed apart."""
        return "+".join(f"{k}={v}" for k, v in self.settings)

    @property
    def label(self) -> str:
        return f"{self.preset}+{self.setting}" if self.settings else self.preset

    @property
    def key(self) -> str:
        """A file name for the cell (its lock): a setting's value may hold any character."""
        if not self.settings:
            return f"{self.preset}-s{self.seed}"
        return f"{self.preset}-{hashlib.sha256(self.setting.encode()).hexdigest()[:12]}-s{self.seed}"

    def ident(self) -> tuple[str, str, str]:
        """(preset, seed, setting) as a child run's tags hold them: see :func:`run_ident`."""
        return self.preset, str(self.seed), self.setting


def run_ident(tags: dict[str, str]) -> tuple[str | None, str | None, str]:
    """The cell a child run belongs to, from its tags (runs of sweeps without a grid have no ``sweep.cell``)."""
    return tags.get("preset"), tags.get("seed"), tags.get("sweep.cell", "")


@dataclass
class SweepSpec:
    """Everything that defines a sweep's cells; stored on the parent run so --resume rebuilds them."""

    presets: list[str]
    seeds: list[int]
    run_args: list[str] = field(default_factory=list)
    cpus_per_run: int = 1
    gpus_per_run: float = 0.0
    max_retries: int = 3
    checkpoint_root: str = ""
    grid: list[list[Any]] = field(default_factory=list)  # [[key, [value text, ...]], ...], grid order

    def combos(self) -> list[tuple[tuple[str, str], ...]]:
        """Every combination of the grid's values (one empty combination without a grid)."""
        out: list[tuple[tuple[str, str], ...]] = [()]
        for key, values in self.grid:
            out = [(*c, (key, v)) for c in out for v in values]
        return out

    def size(self) -> int:
        n = len(self.presets) * len(self.seeds)
        for _, values in self.grid:
            n *= len(values)
        return n

    def cells(self) -> list[Cell]:
        """The grid; SweepError past :data:`MAX_CELLS` (a stored spec too: --resume reads it from the store)."""
        if self.size() > MAX_CELLS:
            settings = "".join(f" x {len(v)} {k}" for k, v in self.grid)
            raise SweepError(f"the grid has {len(self.presets)} presets{settings} x {len(self.seeds)} seeds = "
                             f"{self.size():,} runs; a sweep runs at most {MAX_CELLS:,}")
        return [Cell(p, s, combo) for p in self.presets for combo in self.combos() for s in self.seeds]


def parse_presets(text: str) -> list[str]:
    names = C.split_list(text)
    if not names:
        raise SweepError("--presets is empty; give e.g. accel,plr-robust,dr")
    for n in names:
        if n not in C.PRESETS:
            raise SweepError(f"unknown preset '{n}'; allowed: {', '.join(C.PRESETS)}")
    if len(set(names)) != len(names):
        raise SweepError(f"--presets names a preset twice: {text}")
    return names


_RANGE = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0..4], '0,3,7', '0-2,9'; ValueError on anything else, empty or descending."""
    seeds: list[int] = []
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in parts):
        raise SweepError(f"--seeds {text!r} is empty or malformed; use e.g. 0-4 or 0,2,5")
    for part in parts:
        m = _RANGE.match(part)
        if m is None:
            raise SweepError(f"--seeds: {part!r} is not a seed or a range A-B of non-negative integers")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo:
            raise SweepError(f"--seeds: range {part!r} is empty (end before start)")
        if hi > C.MAX_SEED:
            raise SweepError(f"--seeds: {part!r} goes past the largest seed, {C.MAX_SEED}")
        if len(seeds) + hi - lo + 1 > MAX_CELLS:  # counted before the list is built: 0-10**12 is instant
            raise SweepError(f"--seeds {text!r} names at least {len(seeds) + hi - lo + 1:,} seeds; a sweep runs at "
                             f"most {MAX_CELLS:,} runs")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds {text!r} names a seed twice")
    return seeds


def check_run_args(run_args: Sequence[str]) -> None:
    for a in run_args:
        flag = a.split("=")[0]
        if flag in RUN_FLAGS_OWNED:
            raise SweepError(f"{flag} is set by the sweep (give `evo-ued sweep` {RUN_FLAGS_OWNED[flag]})")


def run_config(argv: Sequence[str]) -> C.RunConfig:
    """The RunConfig of `evo-ued run ARGV`, parsed by `evo-ued run`'s own parser; its argparse error
    becomes a SweepError (one line, said as the sweep's) instead of `evo-ued run: error: ...`."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return parse_run_args(list(argv))[0]
    except SystemExit:
        said = (err.getvalue().strip().splitlines() or ["invalid run options"])[-1]
        raise SweepError(said.removeprefix("evo-ued run: error: ")) from None


def cell_args(spec: SweepSpec, cell: Cell) -> list[str]:
    """The `evo-ued run` arguments of a cell: its preset and seed, the sweep's run flags, its grid flags."""
    return ["--preset", cell.preset, "--seed", str(cell.seed), *spec.run_args,
            *(a for k, v in cell.settings for a in setting_flags(k, v))]


def setting_flags(key: str, value: str) -> list[str]:
    """The `evo-ued run` flag that sets ``key`` (a RunConfig field, ``ppo.lr`` for a PPO setting) to
    ``value``: ``--replay-prob=0.9``; a switch is ``--train-on-new`` / ``--no-train-on-new`` for true / false."""
    flag = "--" + key.replace("_", "-")
    if key in SWITCHES:
        if value.lower() not in ("true", "false"):
            raise SweepError(f"--grid {key}={value}: {key} is a switch, give true or false")
        return [flag] if value.lower() == "true" else ["--no-" + flag[2:]]
    return [f"{flag}={value}"]  # one token: a value such as "--resume=x" stays a value, never a flag


def grid_keys() -> list[str]:
    """The keys a grid may vary: the fields that make a variant, PPO's as ``ppo.NAME``. Budgets,
    intervals, threads, locations and the seed do not (:data:`evo_ued.config.NOT_VARIANT_KEYS`): two
    cells differing only there would be one run twice under one name."""
    keys = [f.name for f in dataclasses.fields(C.RunConfig) if f.name != "ppo" and f.name not in C.NOT_VARIANT_KEYS]
    return keys + [f"ppo.{f.name}" for f in dataclasses.fields(C.PPOConfig)]


SWITCHES = frozenset(f.name for f in dataclasses.fields(C.RunConfig) if isinstance(f.default, bool)) | frozenset(
    f"ppo.{f.name}" for f in dataclasses.fields(C.PPOConfig) if isinstance(f.default, bool))


def cell_config(spec: SweepSpec, cell: Cell, tracking_uri: str, experiment: str) -> C.RunConfig:
    """The cell's RunConfig, built exactly as `evo-ued run --preset P --seed S RUN_ARGS GRID_FLAGS` builds it."""
    cfg = run_config(cell_args(spec, cell))
    threads: dict[str, Any] = {}
    # --cpus-per-run is both Ray's CPU request and the run's torch threads, unless set explicitly.
    if not any(a.split("=")[0] == "--threads" for a in spec.run_args):
        threads["threads"] = spec.cpus_per_run
    if not any(a.split("=")[0] == "--act-threads" for a in spec.run_args):
        threads["act_threads"] = spec.cpus_per_run
    cfg = C.apply_overrides(cfg, {**threads, "tracking_uri": tracking_uri, "experiment": experiment,
                                  "checkpoint_dir": spec.checkpoint_root}, "sweep")
    try:
        return C.validate(cfg)
    except C.ConfigError as exc:
        if not cell.settings:
            raise
        raise C.ConfigError(f"cell {cell.label}: {exc}") from None


def cell_configs(spec: SweepSpec, tracking_uri: str, experiment: str) -> dict[Cell, C.RunConfig]:
    """Every cell's config, checked: built and validated once per preset and grid setting, since those
    cells differ only in the seed (parse_seeds bounds it). Building each of 10,000 cells would take minutes.
    Two cells of one preset whose settings make the same run (``0.8`` and ``0.80``) are a SweepError."""
    first: dict[tuple[str, tuple[tuple[str, str], ...]], C.RunConfig] = {}
    seen: dict[tuple[str, str], Cell] = {}
    out = {}
    for cell in spec.cells():
        at = (cell.preset, cell.settings)
        if at not in first:
            first[at] = cell_config(spec, cell, tracking_uri, experiment)
            if cell.settings:
                name = (cell.preset, C.variant(first[at]))
                if name in seen:
                    raise SweepError(f"--grid: cells {seen[name].label} and {cell.label} are the same run ({name[1]}); "
                                     "give each value once")
                seen[name] = cell
        out[cell] = dataclasses.replace(first[at], seed=cell.seed)
    return out


def check_stored(spec: SweepSpec, sweep_id: str, tag: str) -> None:
    """SweepError unless a stored spec has the shape :class:`SweepSpec` promises (store data: anyone
    with write access to the store wrote it). Values are checked later, as a new sweep's are."""
    def bad(what: str) -> SweepError:
        return SweepError(f"sweep '{sweep_id}': its {tag} tag is not a sweep spec ({what})")

    if not (isinstance(spec.run_args, list) and all(isinstance(a, str) for a in spec.run_args)
            and isinstance(spec.presets, list) and isinstance(spec.seeds, list)):
        raise bad("presets, seeds and run_args must be lists")
    if not all(isinstance(p, str) and p in C.PRESETS for p in spec.presets):
        raise bad(f"presets must be preset names; allowed: {', '.join(C.PRESETS)}")
    if not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= C.MAX_SEED for s in spec.seeds):
        raise bad(f"seeds must be integers in [0, {C.MAX_SEED}]")
    if not isinstance(spec.checkpoint_root, str):
        raise bad("checkpoint_root must be a folder's path")
    if not (isinstance(spec.grid, list) and all(
            isinstance(axis, list) and len(axis) == 2 and isinstance(axis[0], str) and isinstance(axis[1], list)
            and all(isinstance(v, str) for v in axis[1]) for axis in spec.grid)):
        raise bad("grid must be a list of [key, [value, ...]]")
    unknown = [axis[0] for axis in spec.grid if axis[0] not in grid_keys()]
    if unknown:
        raise bad(f"grid key '{unknown[0]}' is not a setting; allowed: {', '.join(grid_keys())}")
    spec.cells()  # its size, before anything parses its values
