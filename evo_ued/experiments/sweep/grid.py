"""`--grid KEY=V1,V2` and `--grid-file FILE.toml`: the settings a sweep varies, beside presets and seeds.

A key is a RunConfig field as in a TOML config (``replay_prob``, ``ppo.lr``). Each value is parsed by
the flag that sets the field in `evo-ued run` (:func:`spec.run_config`), so a grid value means what the
same flag would; whole configs are validated per cell later (:func:`spec.cell_configs`). Budgets,
intervals, threads, locations and the seed are no grid keys: they do not make a run another variant
(:data:`evo_ued.config.NOT_VARIANT_KEYS`), so two cells would be one run twice.
"""

from __future__ import annotations

from typing import Any, Sequence

from evo_ued import config as C
from evo_ued.experiments.sweep.spec import SweepError, grid_keys, run_config, setting_flags


def parse_grid_flags(texts: Sequence[str]) -> list[list[Any]]:
    """``["replay_prob=0.8,0.9", ...]`` -> ``[["replay_prob", ["0.8", "0.9"]], ...]`` (unchecked values)."""
    axes = []
    for text in texts:
        key, sep, values = text.partition("=")
        if not sep or not key.strip():
            raise SweepError(f"--grid {text!r}: give KEY=V1,V2 (e.g. replay_prob=0.8,0.9)")
        axes.append([key.strip(), [v.strip() for v in values.split(",")]])
    return axes


def load_grid_file(path: str) -> list[list[Any]]:
    """A TOML file's ``[grid]`` table, ``key = [v1, v2]`` (``[grid.ppo]`` for PPO settings): the axes, in
    file order. A value that holds commas (``operators = ["add,remove", "add_lava"]``) needs the file."""
    table = C.load_toml(path)
    if set(table) != {"grid"} or not isinstance(table["grid"], dict):
        raise SweepError(f"{path}: a grid file holds one [grid] table (key = [values]); found "
                         f"{', '.join(sorted(table)) or 'nothing'}")
    axes = []
    for key, values in table["grid"].items():
        if key == "ppo" and isinstance(values, dict):
            axes += [[f"ppo.{k}", v] for k, v in values.items()]
        else:
            axes.append([key, values])
    for axis in axes:
        if not isinstance(axis[1], list):
            raise SweepError(f"{path}: grid key '{axis[0]}' must be a list of values, e.g. {axis[0]} = [{axis[1]!r}]")
        axis[1] = [_text(v) for v in axis[1]]
    return axes


def _text(value: Any) -> str:
    """A TOML value as the flag's text (true / false for a switch)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value))
    return str(value)


def check_grid(axes: list[list[Any]], presets: Sequence[str], run_args: Sequence[str]) -> list[list[Any]]:
    """The axes, each key and value checked (one-line SweepError naming the key and what is allowed):
    a known grid key, given once and not also as a run flag, each value non-empty, given once and
    parsed by its flag."""
    allowed = grid_keys()
    seen = set()
    for key, values in axes:
        if key not in allowed:
            owned = {"preset": "use --presets", "seed": "use --seeds"}
            why = owned.get(key) or (f"{key} does not make another variant (budgets, intervals, threads, locations)"
                                     if key in C.NOT_VARIANT_KEYS else f"unknown field '{key}'")
            raise SweepError(f"--grid {key}: {why}; allowed: {', '.join(allowed)}")
        if key in seen:
            raise SweepError(f"--grid {key} is given twice; give its values in one --grid {key}=V1,V2")
        seen.add(key)
        flag = "--" + key.replace("_", "-")
        for a in run_args:
            if a.split("=")[0] in (flag, "--no-" + flag[2:]):
                raise SweepError(f"--grid {key} and the run flag {a.split('=')[0]} both set {key}; give one")
        if not values or any(v == "" for v in values):
            raise SweepError(f"--grid {key}: a value is empty; give e.g. {key}=A,B")
        if len(set(values)) != len(values):
            raise SweepError(f"--grid {key} names a value twice: {','.join(values)}")
        for v in values:
            flags = setting_flags(key, v)
            try:
                run_config(["--preset", presets[0], *run_args, *flags])
            except (SweepError, C.ConfigError) as exc:
                raise SweepError(f"--grid {key}={v}: {exc}") from None
    return axes

