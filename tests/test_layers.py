"""The package's import graph runs one way: a module imports only from its own layer or lower ones.

Every import counts, at module level and inside functions (a lazy import is still a dependency),
type-checking-only ones included. The layers, lowest first, are the architecture of
docs/ARCHITECTURE.md; a new module must be placed in one.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {"evo_ued": ROOT / "evo_ued", "evo_ued.operators": ROOT / "operators", "evo_ued.fitness": ROOT / "fitness"}

# The package's folders, lowest layer first (docs/ARCHITECTURE.md), then the notebook API (api.py), which
# may read every layer. The user's operators and fitness
# packages sit beside the population side of the loop.
FOLDERS = ["common", "levels", "envs", ("evolution", "operators", "fitness"), "config", "student", "algorithms",
           "tracking", "experiments", ("cli", "api")]
LAYER_OF_FOLDER = {f: i for i, group in enumerate(FOLDERS) for f in ((group,) if isinstance(group, str) else group)}
# Package data and the package root (which re-exports Level and the version; everyone may read it).
OUTSIDE = {"evo_ued", "data"}


def layer(module: str) -> int | None:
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
        if name in OUTSIDE:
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
    bad.write_text("def f():\n    from evo_ued.algorithms.loop import Loop\n    from evo_ued import config\n",
                   encoding="utf-8")
    found = imports("levels.level", bad, False, set(modules()))
    assert {"algorithms.loop", "config"} <= found and layer("algorithms.loop") > layer("levels.level")
