"""Reading a run's artifacts back by a name that stored data chose (a lineage uid, a listed file):
the name stays inside its artifact folder, or it is refused (docs/trust.md)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from evo_ued.common.paths import PathEscapeError, resolve_under


def local_artifact_root(artifact_uri: str) -> Path | None:
    """The folder of a run's artifacts when they are on this machine's disk (a path or file: URI)."""
    parsed = urlparse(artifact_uri)
    if parsed.scheme == "file":
        return Path(unquote(parsed.path))
    if parsed.scheme == "" or (len(parsed.scheme) == 1 and os.name == "nt"):
        return Path(artifact_uri)
    return None


def artifact_name(name: str, dest: str | os.PathLike, what: str, folder: str = "",
                  local_root: Path | None = None) -> str:
    """The artifact path ``folder/name`` (normalised) if ``name`` stays inside ``folder``: by its text
    ('..', an absolute path; checked under ``dest``, a folder this process made, empty but for earlier
    downloads), and under ``local_root`` (:func:`local_artifact_root`) also on disk, so that a symlink
    out of a local store is refused, not copied; else
    :class:`~evo_ued.common.paths.PathEscapeError` naming ``what``."""
    try:
        inside = resolve_under(Path(dest) / folder, name, what)
        if local_root is not None:
            resolve_under(local_root / folder, name, what)
    except PathEscapeError:
        raise PathEscapeError(f"{what} {name!r} leads outside the run's artifact folder '{folder or '.'}'; "
                              "refused") from None
    return inside.relative_to(Path(os.path.realpath(dest))).as_posix()


def download_artifact(client: Any, run_id: str, name: str, dest: str | os.PathLike, what: str,
                      folder: str = "") -> Path:
    """The run's artifact ``folder/name``, checked by :func:`artifact_name`, downloaded into ``dest``."""
    relative = artifact_name(name, dest, what, folder, local_artifact_root(client.get_run(run_id).info.artifact_uri))
    got = Path(client.download_artifacts(run_id, relative, os.fspath(dest)))
    return resolve_under(dest, got, what)
