"""Paths read from stored data stay inside the folder they belong to (docs/trust.md).

A name a store or a file holds (an artifact's name, a lineage uid, a run's logged ``checkpoint_dir``)
is data anyone with write access to it controls: ``../../x`` or a symlink would make a reader open, or a
writer write, a file elsewhere. :func:`resolve_under` is the one check, for every such name.
"""

from __future__ import annotations

import os
from pathlib import Path


class PathEscapeError(ValueError):
    """A stored path leaves its folder; one line naming it, its folder and where it came from."""


def resolve_under(root: str | os.PathLike, name: str | os.PathLike, what: str) -> Path:
    """``root / name`` resolved ('..' and symlinks followed, as opening it would), if that is ``root``
    itself or inside it (``root`` resolved the same way); else :class:`PathEscapeError` naming
    ``what`` (where the name came from, e.g. "lineage.csv's uid"). An absolute ``name`` is allowed
    only where it resolves inside ``root``. Neither needs to exist."""
    text = os.fspath(name)
    if "\x00" in text:
        raise PathEscapeError(f"{what} {text!r} is not a path (it holds a NUL byte)")
    base = Path(os.path.realpath(root))
    target = Path(os.path.realpath(base / text))
    if target != base and base not in target.parents:
        raise PathEscapeError(f"{what} {text!r} leads outside its folder {base} (to {target}); refused")
    return target


def is_under(root: str | os.PathLike, path: str | os.PathLike) -> bool:
    """Whether ``path`` resolved lies in ``root`` resolved (:func:`resolve_under` without the error)."""
    try:
        resolve_under(root, path, "path")
    except PathEscapeError:
        return False
    return True
