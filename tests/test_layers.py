"""The package's import graph runs one way: a module imports only from its own layer or lower ones.

Every import counts, at module level and inside functions (a lazy import is still a dependency),
type-checking-only ones included. The layers, lowest first, are the architecture of
docs/ARCHITECTURE.md; a new module must be placed in one, and be named there. An internal import
sits at module top unless the module is in LAZY_IMPORTS, which says why.
"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {"evo_ued": ROOT / "evo_ued", "evo_ued.operators": ROOT / "operators", "evo_ued.fitness": ROOT / "fitness"}

# The package's folders, lowest layer first (docs/ARCHITECTURE.md), then the notebook API (api.py), which
# may read every layer. The user's operators and fitness
# packages sit beside the population side of the loop.
FOLDERS = ["common", "levels", "envs", ("evolution", "operators", "fitness"), "config", "student", "algorithms",
           "tracking", "experiments", ("cli", "api")]
LAYER_OF_FOLDER = {f: i for i, group in enumerate(FOLDERS) for f in ((group,) if isinstance(group, str) else group)}
# Package data, which holds no code. The package root is the top: it re-exports the API and the version
# (common.version), and no module of the package imports it.
OUTSIDE = {"data"}
ROOT_MODULE = "evo_ued"
TOP = len(FOLDERS)

# The modules that may import evo-ued modules inside functions, and why. Every other internal import is
# at module top (a lazy import hides a dependency and repeats a lookup per call). The fast paths these
# reasons protect are checked by tests/test_cli.py (--help, run --help, eval --help, eval of an unknown
# run id) and tests/test_api.py (import evo_ued), and statically by test_fast_paths_import_no_heavy_library.
LAZY_IMPORTS = {
    "cli": "the command line: `evo-ued --help` and `run --help` load the parsers only; a command imports its own "
           "work (training, evaluation, the UI server, Ray, figures) when it runs",
    "config": "torch- and numpy-free for --help: the plugin registries (numpy, numba) load when a config is "
              "validated",
    "api": "`from evo_ued import make_config` (the root's lazy export) and list_runs load no torch: training and "
           "evaluation import the student on first call",
    "experiments.episode": "imported by the notebook API at its top: the env (numba, minigrid) and the student "
                           "(torch) load when an episode is played",
    "experiments.evaluation": "`evo-ued eval RUN_ID` says an unknown run id or a missing store before torch or "
                              "scipy loads",
    "experiments.report": "`evo-ued report` reads logged results without torch; the student loads only for a run "
                          "whose final evaluation is missing",
    "experiments.sweep.task": "the sweep's driver imports the task to send it to Ray; torch and the run load in "
                              "the worker that trains the cell",
    "tracking.locate": "on the run --help and eval RUN_ID paths: the checkpoint reader (torch) loads when a "
                       "checkpoint is read",
    "experiments.run_args": "`evo-ued run --help` loads no torch: a user's --algorithm class (and the registry, "
                            "which imports the built-ins) loads only to add its --algo.NAME flags",
}
# Libraries too slow for the fast paths (seconds of start-up each, or a server's worth of modules).
HEAVY = ("torch", "mlflow", "numba", "ray", "matplotlib", "scipy", "minigrid", "sqlalchemy")
# The modules the fast paths load: `import evo_ued`, `evo-ued --help` / `run --help` (cli, config,
# common.errors) and `evo-ued eval RUN_ID`'s lookup of the run.
FAST_PATHS = (ROOT_MODULE, "cli", "config", "common.errors", "api", "experiments.evaluation", "tracking.locate")


def layer(module: str) -> int | None:
    if module == ROOT_MODULE:
        return TOP
    return LAYER_OF_FOLDER.get(module.split(".")[0])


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


def import_targets(name: str, node: ast.AST, is_package: bool, known: set[str]) -> set[str]:
    """The evo_ued modules one import statement names (``from pkg import submodule`` counts the submodule;
    ``from evo_ued import __version__`` counts the package root)."""
    full = ROOT_MODULE if name == ROOT_MODULE else f"evo_ued.{name}"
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
    return ({t.removeprefix("evo_ued.") for t in targets if t.startswith("evo_ued.")}
            | {ROOT_MODULE for t in targets if t == ROOT_MODULE})


def imports(name: str, path: Path, is_package: bool, known: set[str]) -> set[str]:
    """The evo_ued modules ``name`` imports, anywhere in the file."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        out |= import_targets(name, node, is_package, known)
    out.discard(name)
    return out


def placed_imports(source: Path | ast.Module) -> tuple[list[ast.stmt], list[ast.stmt]]:
    """(module-level, function-level) import statements of a file; a class body or an ``if`` at module
    level is module level, anything inside a def or lambda is function level."""
    top: list[ast.stmt] = []
    lazy: list[ast.stmt] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                (lazy if in_function else top).append(child)
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(ast.parse(source.read_text(encoding="utf-8")) if isinstance(source, Path) else source, False)
    return top, lazy


def internal_edges() -> dict[str, tuple[int, list[str]]]:
    """module -> (its internal import edges at module level, its function-level ones as "line: target")."""
    mods = modules()
    known = set(mods)
    out = {}
    for name, (path, is_package) in mods.items():
        top, lazy = placed_imports(path)
        n_top = sum(len(import_targets(name, node, is_package, known) - {name}) for node in top)
        out[name] = (n_top, [f"{node.lineno}: {t}" for node in lazy
                             for t in sorted(import_targets(name, node, is_package, known) - {name})])
    return out


def test_every_module_lives_in_a_layer_folder():
    strays = sorted(m for m in modules() if m not in OUTSIDE and layer(m) is None)
    assert not strays, f"move these modules into a layer folder (tests/test_layers.py FOLDERS): {strays}"


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports(name, path, is_package, known) & known for name, (path, is_package) in mods.items()}


def test_no_import_goes_up_a_layer():
    upward = []
    for name, deps in sorted(graph().items()):
        if name in OUTSIDE or name == ROOT_MODULE:
            continue
        for dep in sorted(deps - OUTSIDE):
            if layer(dep) > layer(name):
                upward.append(f"{name} (layer {layer(name)}) imports {dep} (layer {layer(dep)})")
    assert not upward, "imports up the layers:\n" + "\n".join(upward)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_no_import_circle_even_inside_a_layer():
    assert not cycles(graph()), f"import circles: {cycles(graph())}"


def test_the_circle_finder_sees_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_private_name_is_imported_from_another_module():
    mods = modules()
    found = []
    for name, (path, _) in sorted(mods.items()):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("evo_ued"):
                found += [f"{name} imports {a.name} from {node.module}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert not found, "make these public where they are shared, or move them:\n" + "\n".join(found)


def test_the_checker_sees_an_upward_import(tmp_path):
    bad = tmp_path / "level.py"
    bad.write_text("def f():\n    from evo_ued.algorithms.loop import Loop\n    from evo_ued import config\n"
                   "from evo_ued import __version__\n", encoding="utf-8")
    found = imports("levels.level", bad, False, set(modules()))
    assert {"algorithms.loop", "config", ROOT_MODULE} <= found and layer("algorithms.loop") > layer("levels.level")
    assert all(layer(m) < layer(ROOT_MODULE) for m in modules() if m not in OUTSIDE | {ROOT_MODULE})


def test_internal_imports_are_at_module_top_unless_allowed():
    edges = internal_edges()
    n_top = sum(top for top, _ in edges.values())
    n_lazy = sum(len(lazy) for _, lazy in edges.values())
    counts = f"internal import edges: {n_top} at module level, {n_lazy} inside functions"
    unlisted = {name: lazy for name, (_, lazy) in sorted(edges.items()) if lazy and name not in LAZY_IMPORTS}
    assert not unlisted, (f"{counts}; move these imports to module top, or add the module to LAZY_IMPORTS "
                          f"with the reason it must import lazily:\n" + "\n".join(
                              f"{name}: {', '.join(lazy)}" for name, lazy in unlisted.items()))
    stale = sorted(name for name in LAZY_IMPORTS if not edges.get(name, (0, []))[1])
    assert not stale, f"{counts}; these LAZY_IMPORTS entries import nothing lazily any more: {stale}"


def test_the_placement_counter_sees_a_lazy_import(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from evo_ued.levels.level import Level\n"
                   "class A:\n    from evo_ued.common import errors\n"
                   "def f():\n    def g():\n        from evo_ued.config import RunConfig\n", encoding="utf-8")
    top, lazy = placed_imports(src)
    assert [n.lineno for n in top] == [1, 3, 5] and [n.lineno for n in lazy] == [8]


def module_level_heavy_imports() -> dict[str, set[str]]:
    """module -> the HEAVY libraries importing it loads at module level (through its module-level
    evo_ued imports and the packages above each, TYPE_CHECKING blocks excluded)."""
    mods = modules()
    known = set(mods)
    direct: dict[str, set[str]] = {}
    needs: dict[str, set[str]] = {}
    for name, (path, is_package) in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        guarded = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING" for n in ast.walk(node)}
        top = [node for node in placed_imports(tree)[0] if id(node) not in guarded]
        direct[name] = {a.name.split(".")[0] for node in top if isinstance(node, ast.Import) for a in node.names}
        direct[name] |= {(node.module or "").split(".")[0] for node in top
                         if isinstance(node, ast.ImportFrom) and not node.level}
        deps = set().union(*(import_targets(name, node, is_package, known) for node in top)) if top else set()
        parents = {".".join(d.split(".")[:i]) for d in deps | {name} for i in range(1, d.count(".") + 1)}
        needs[name] = ((deps | parents) & known) - {name} | ({ROOT_MODULE} if name != ROOT_MODULE else set())

    def heavy(name: str, seen: set[str]) -> set[str]:
        seen.add(name)
        found = direct[name] & set(HEAVY)
        for dep in needs[name] - seen:
            found |= heavy(dep, seen)
        return found

    return {name: heavy(name, set()) for name in mods}


def test_fast_paths_import_no_heavy_library():
    heavy = module_level_heavy_imports()
    loaded = {name: sorted(heavy[name]) for name in FAST_PATHS if heavy[name]}
    assert not loaded, f"these fast-path modules load heavy libraries at import (keep those imports lazy): {loaded}"
    assert "torch" in heavy["student.network"] and "numba" in heavy["envs.batched"]  # the scan sees them


def documented_names() -> set[str]:
    """Every backquoted word of docs/ARCHITECTURE.md's layers table, less a trailing slash or ``.py``."""
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
    table = [line for line in text.splitlines() if re.match(r"\| \d+ \|", line)]
    return {word.rstrip("/").removesuffix(".py") for line in table for word in re.findall(r"`([^`]+)`", line)}


def test_every_module_is_named_in_the_architecture():
    named = documented_names()
    missing = []
    for name in sorted(modules()):
        if name in OUTSIDE or name == ROOT_MODULE:
            continue
        parts = name.split(".")
        package = modules()[name][1]
        # A layer's package is its folder (`common/`); a module is named by its last part (`uris`), or a
        # subpackage's member by its own name in the subpackage's list (`sweep/` (`spec`, ...)).
        if package and len(parts) == 1:
            continue
        if parts[-1] not in named:
            missing.append(name)
    assert not missing, f"name these modules in docs/ARCHITECTURE.md's layers table: {missing}"
