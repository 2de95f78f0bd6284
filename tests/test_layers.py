"""The package's import graph runs one way: a module imports only from its own layer or lower ones.

Every import counts, at module level and inside functions (a lazy import is still a dependency),
type-checking-only ones included. The layers, lowest first, are the architecture of
docs/ARCHITECTURE.md; a new module must be placed in one.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {"evo_ued": ROOT / "evo_ued", "evo_ued.operators": ROOT / "operators", "evo_ued.fitness": ROOT / "fitness"}

LAYERS = [
    # 0: helpers without evo_ued imports
    {"errors", "ppo_config", "plugins", "threads", "device", "palette", "gym_registration", "stats", "sweep_progress", "uiview", "data",
     "student.fast.lstm_kernels", "provenance"},
    # 1: the level
    {"level"},
    # 2: the environment and what is defined on levels and rollouts
    {"envs", "envs.rewards", "envs.kernels", "envs.batched", "envs.minigrid_adapter", "envs.adversary", "heldout",
     "rollout",
     "individual", "render"},
    # 3: variation, fitness, the population and selection
    {"plugin_checks", "generators", "operators", "operators.mutation", "operators.editors", "fitness",
     "fitness.scores", "population", "records", "selection"},
    # 4: the student
    {"student", "student.network", "student.reference", "student.collect", "student.ppo", "student.adversary",
     "student.grid_delta",
     "student.fast",
     "student.fast.actor", "student.fast.lstm", "student.fast.act_kernels"},
    # 5: configuration
    {"config", "status", "show"},
    # 6: the algorithm and its state
    {"algorithm", "learner", "loop", "checkpoint", "evaluate", "episode", "paired", "algorithms"},
    # 7: runs, tracking, sweeps, reports
    {"store", "tracking", "locate", "preflight", "run", "run_args", "evaluation_cli", "report", "report_figures",
     "sweep", "ui", "api"},
    # 8: the command line
    {"cli", "report_cli"},
]
LAYER = {m: i for i, layer in enumerate(LAYERS) for m in layer}


def modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for pkg, folder in SOURCES.items():
        for f in folder.rglob("*.py"):
            parts = [p for p in f.relative_to(folder).with_suffix("").parts if p != "__init__"]
            if pkg == "evo_ued" and parts and parts[0] in ("operators", "fitness"):
                continue
            name = ".".join([pkg, *parts]).removeprefix("evo_ued").lstrip(".")
            out[name or "evo_ued"] = (f, f.name == "__init__.py")
    return out


def imports(name: str, path: Path, is_package: bool, known: set[str]) -> set[str]:
    """The evo_ued modules ``name`` imports (``from pkg import submodule`` counts the submodule)."""
    full = "evo_ued" if name == "evo_ued" else f"evo_ued.{name}"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = full.split(".")[: len(full.split(".")) - (0 if is_package else 1) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}".removeprefix("evo_ued.") in known else mod
                       for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        out |= {t.removeprefix("evo_ued.") for t in targets if t.startswith("evo_ued.")}
    out.discard(name)
    return out


def test_every_module_has_a_layer():
    unplaced = sorted(set(modules()) - set(LAYER) - {"evo_ued"})
    assert not unplaced, f"place these modules in a layer of tests/test_layers.py: {unplaced}"


def test_no_import_goes_up_a_layer():
    mods = modules()
    known = set(mods)
    upward = []
    for name, (path, is_package) in sorted(mods.items()):
        if name == "evo_ued":  # the package root re-exports Level and its version; everyone may read it
            continue
        for dep in sorted(imports(name, path, is_package, known)):
            if dep in LAYER and LAYER[dep] > LAYER[name]:
                upward.append(f"{name} (layer {LAYER[name]}) imports {dep} (layer {LAYER[dep]})")
    assert not upward, "imports up the layers:\n" + "\n".join(upward)


def test_the_checker_sees_an_upward_import(tmp_path):
    bad = tmp_path / "level.py"
    bad.write_text("def f():\n    from .loop import Loop\n    from . import config\n", encoding="utf-8")
    found = imports("level", bad, False, set(LAYER))
    assert {"loop", "config"} <= found and LAYER["loop"] > LAYER["level"]
