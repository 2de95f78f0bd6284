"""Which code ran: the git commit and dirty state of the installed evo_ued package's own source.

Read from the package folder, not the working directory, so a run started anywhere records the code
that ran. A wheel install (no git checkout around the package) records "unknown"; a package folder
that merely sits inside some other repository (a venv inside a project) is not mistaken for a
checkout, because the package's own ``__init__.py`` must be tracked by that repository.
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

UNKNOWN = "unknown"


@dataclass(frozen=True)
class SourceRevision:
    commit: str
    dirty: str  # "true", "false" or "unknown"


def _git(folder: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(folder), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def package_dir() -> Path:
    """The folder of the imported evo_ued package."""
    return Path(__file__).resolve().parents[1]


def source_revision(folder: Path | None = None) -> SourceRevision:
    """Commit and dirty state of the git checkout that holds the package at ``folder``."""
    folder = package_dir() if folder is None else folder
    if _git(folder, "ls-files", "--error-unmatch", "__init__.py") is None:
        return SourceRevision(UNKNOWN, UNKNOWN)
    commit = _git(folder, "rev-parse", "HEAD")
    if not commit:
        return SourceRevision(UNKNOWN, UNKNOWN)
    # Tracked changes only: untracked scratch files do not change the code that ran.
    status = _git(folder, "status", "--porcelain", "--untracked-files=no")
    dirty = UNKNOWN if status is None else str(bool(status)).lower()
    return SourceRevision(commit, dirty)
