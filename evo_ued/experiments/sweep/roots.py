"""Where a resumed sweep may write: a stored spec's checkpoint root is store data (anyone with write
access to the store chose it), so a resume writes checkpoints and locks only under a folder its own
command line names: ``--checkpoint-root``, or the default beside the store it names; the stored root
otherwise only with ``--accept-stored-root``."""

from __future__ import annotations

from pathlib import Path

from evo_ued.common.paths import is_under, resolve_under
from evo_ued.experiments.sweep.spec import SweepError
from evo_ued.tracking.locate import default_checkpoint_root


def inside_or_refuse(stored: str, allowed: Path, what: str, way: str) -> Path:
    """``stored`` resolved, if it lies in ``allowed`` (the shared rule for stored paths,
    :func:`evo_ued.common.paths.resolve_under`); else a one-line SweepError naming both and ``way`` out."""
    if stored and is_under(allowed, stored):
        return resolve_under(allowed, stored, what)
    raise SweepError(f"{what} {stored or '(none)'} is not inside a folder this command names ({allowed}, beside "
                     f"the store); {way}")


def resume_root(stored: str, given: str | None, uri: str, accept_stored: bool, sweep_id: str) -> str:
    """The checkpoint root a ``--resume`` writes under: ``given`` (``--checkpoint-root``) if the command
    line names one, else the stored root when it is the store's default or ``accept_stored``."""
    if given:
        return str(Path(given).resolve())
    if accept_stored:
        if not stored:
            raise SweepError(f"sweep {sweep_id} stores no checkpoint root; give --checkpoint-root DIR")
        return str(Path(stored).resolve())
    return str(inside_or_refuse(
        stored, default_checkpoint_root(uri), f"sweep {sweep_id}'s stored checkpoint root",
        "give --checkpoint-root DIR (the stored one if you trust it), or --accept-stored-root to write there"))
