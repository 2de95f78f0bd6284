"""Where a resumed sweep may write: a stored spec's checkpoint root is store data (anyone with write
access to the store chose it), so a resume writes checkpoints and locks only under a folder its own
command line names: ``--checkpoint-root``, or the default beside the store it names; the stored root
otherwise only with ``--accept-stored-root``."""

from __future__ import annotations

from pathlib import Path

from evo_ued.experiments.sweep.spec import SweepError
from evo_ued.tracking.locate import default_checkpoint_root


def same_folder_or_refuse(stored: str, allowed: Path, what: str, way: str) -> Path:
    """``stored`` resolved (symlinks and ``..`` followed), if it is the folder ``allowed`` (resolved);
    else a one-line SweepError naming both and ``way`` out. The sweep's own path check, to be replaced
    by the shared "resolve under a root or refuse" rule when there is one."""
    resolved = Path(stored).resolve() if stored else None
    if resolved is not None and resolved == allowed.resolve():
        return resolved
    raise SweepError(f"{what} {stored or '(none)'} is not a folder this command names ({allowed}, beside the store); "
                     f"{way}")


def resume_root(stored: str, given: str | None, uri: str, accept_stored: bool, sweep_id: str) -> str:
    """The checkpoint root a ``--resume`` writes under: ``given`` (``--checkpoint-root``) if the command
    line names one, else the stored root when it is the store's default or ``accept_stored``."""
    if given:
        return str(Path(given).resolve())
    if accept_stored:
        if not stored:
            raise SweepError(f"sweep {sweep_id} stores no checkpoint root; give --checkpoint-root DIR")
        return str(Path(stored).resolve())
    return str(same_folder_or_refuse(
        stored, default_checkpoint_root(uri), f"sweep {sweep_id}'s stored checkpoint root",
        "give --checkpoint-root DIR (the stored one if you trust it), or --accept-stored-root to write there"))
