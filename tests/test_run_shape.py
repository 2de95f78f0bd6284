"""The run reads as a short loop, and the layers above the algorithms know none of them by name: every
algorithm reaches `run`, the recorder, the sweeps and the reports through its contract (its
`describe`, `display_name`, `top_levels`, `final_artifacts`, and `AlgorithmError` for a stop)."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

from evo_ued.algorithms.registry import ALGORITHMS, describe
from evo_ued.config import PRESETS, choices, RunConfig, preset_config
from evo_ued.experiments import run as run_module

ROOT = Path(__file__).resolve().parents[1] / "evo_ued"
ABOVE = ("experiments", "tracking")  # the layers that must reach algorithms through the contract only


def algorithm_names() -> set[str]:
    """Every name a built-in algorithm goes by: its display names over the presets, its registry name,
    the learned generators' objectives. The registry's ``population`` is left out: it is also the word
    for a level population, whose lineage artifact the report reads."""
    names = {describe(preset_config(p)).name for p in PRESETS} | (set(ALGORITHMS.names()) - {"population"})
    return names | (set(choices(RunConfig)["adversary"]) - {"none"})


def _names_in_code(path: Path, names: set[str]) -> list[str]:
    """String constants of ``path`` that are exactly an algorithm's name (compared with, keyed by,
    returned): prose that mentions a method in a message or a docstring is not knowledge of it."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [f"{path.relative_to(ROOT.parent)}:{node.lineno}: {node.value!r}" for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.strip() in names]


def test_the_names_cover_the_built_ins():
    names = algorithm_names()
    assert {"ACCEL", "PLR-robust", "PLR", "DR", "PAIRED", "Minimax", "learned_generator", "paired", "minimax"} <= names


def test_no_layer_above_the_algorithms_names_one():
    names = algorithm_names()
    found = [hit for folder in ABOVE for f in sorted((ROOT / folder).rglob("*.py")) for hit in _names_in_code(f, names)]
    assert not found, "algorithm names above the algorithms (say it through the contract: describe):\n" + "\n".join(found)


def test_the_name_finder_sees_a_name(tmp_path):
    probe = ROOT / "experiments" / "_probe_names.py"
    probe.write_text('def f(a):\n    """About ACCEL."""\n    return a in ("PAIRED", "x") or "DR ran"\n', encoding="utf-8")
    try:
        hits = _names_in_code(probe, algorithm_names())
    finally:
        probe.unlink()
    assert [h.split(": ", 1)[1] for h in hits] == ["'PAIRED'"]


def test_no_layer_above_the_algorithms_imports_an_algorithms_module():
    # The contract, the registry and the shared parts (checkpoint, learner) are the way in; the loop's
    # and the learned generators' modules (their exception types included) are not.
    inner = {"evo_ued.algorithms.loop", "evo_ued.algorithms.paired"}
    found = []
    for folder in ABOVE:
        for f in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
                mods = ([node.module] if isinstance(node, ast.ImportFrom) else
                        [a.name for a in node.names] if isinstance(node, ast.Import) else [])
                found += [f"{f.relative_to(ROOT.parent)}: {m}" for m in mods if m in inner]
    assert not found, "\n".join(found)


def test_run_reads_as_a_short_loop():
    lines = inspect.getsource(run_module.run).splitlines()
    assert len(lines) <= 40, f"run() is {len(lines)} lines"
