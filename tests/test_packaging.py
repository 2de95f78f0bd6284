"""The wheel holds every package: pyproject's explicit package list matches the folders on disk."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_in_the_package_list():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(tool["packages"])
    dirs = {name: ROOT / Path(folder) for name, folder in tool["package-dir"].items()}
    dirs.setdefault("evo_ued", ROOT / "evo_ued")
    found = {".".join((name, *init.parent.relative_to(folder).parts))
             for name, folder in dirs.items() for init in folder.rglob("__init__.py")}
    assert found == listed, f"on disk but not listed: {sorted(found - listed)}; listed but absent: {sorted(listed - found)}"
