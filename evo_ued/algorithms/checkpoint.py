"""Checkpoints: everything needed to continue a run exactly, written atomically, loaded safely.

A checkpoint holds the student and optimiser state, the whole population (levels, scores, staleness,
max returns, lineage), every RNG state (numpy, torch, Python ``random``), the counters, the resolved
config and the MLflow run id. Files are written to a temporary name and renamed, so a torn write never
replaces a good checkpoint; they are loaded with ``torch.load(weights_only=True)``, so a checkpoint
from elsewhere cannot execute code. numpy arrays travel as tensors (the safe loader refuses numpy).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import random
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from evo_ued.common.errors import (
    CheckpointError,  # re-exported; defined torch-free for the CLI
    write_failure,
)
from evo_ued.levels.individual import lineage, make_individual, set_fitness
from evo_ued.levels.level import Level

FORMAT_VERSION = 1
CHECKSUM = "sha256"  # the payload's checksum (:func:`checksum`), verified by :func:`load`
_ND = "__ndarray__"
# Local checkpoints of a run: runs/checkpoints/<run_id>/ckpt-<updates>.pt (relative to the current folder).
TMP_MARK = ".tmp-"  # ".ckpt-12.pt.tmp-<pid>": a write in progress by process <pid>


def pack(obj: Any) -> Any:
    """numpy arrays -> tagged tensors, recursively (dicts, lists, tuples)."""
    if isinstance(obj, np.ndarray):
        return {_ND: torch.from_numpy(np.ascontiguousarray(obj)).clone(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(pack(v) for v in obj)
    return obj


def unpack(obj: Any) -> Any:
    if isinstance(obj, dict):
        if _ND in obj:
            return obj[_ND].numpy().astype(obj["dtype"], copy=False)
        return {k: unpack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(unpack(v) for v in obj)
    return obj


def _rng_state_to_safe(state: Any) -> Any:
    # Python's big ints (numpy's PCG64 state) pickle fine; tuples of ints are kept as lists.
    if isinstance(state, tuple):
        return ["__tuple__", *[_rng_state_to_safe(s) for s in state]]
    if isinstance(state, dict):
        return {k: _rng_state_to_safe(v) for k, v in state.items()}
    return state


def _rng_state_from_safe(state: Any) -> Any:
    if isinstance(state, list) and state and state[0] == "__tuple__":
        return tuple(_rng_state_from_safe(s) for s in state[1:])
    if isinstance(state, dict):
        return {k: _rng_state_from_safe(v) for k, v in state.items()}
    return state


def capture_rng(np_rng: np.random.Generator, torch_gen: torch.Generator) -> dict[str, Any]:
    return {
        "numpy": _rng_state_to_safe(np_rng.bit_generator.state),
        "python": _rng_state_to_safe(random.getstate()),
        "torch_global": torch.get_rng_state(),
        "torch_gen": torch_gen.get_state(),
    }


def restore_rng(state: dict[str, Any], np_rng: np.random.Generator, torch_gen: torch.Generator) -> None:
    np_rng.bit_generator.state = _rng_state_from_safe(state["numpy"])
    random.setstate(_rng_state_from_safe(state["python"]))
    torch.set_rng_state(state["torch_global"])
    torch_gen.set_state(state["torch_gen"])


def logbook_state(logbook: Any) -> dict[str, Any]:
    """A DEAP logbook with its chapters as plain lists of dicts."""
    return {"records": [dict(r) for r in logbook],
            "chapters": {name: logbook_state(ch) for name, ch in logbook.chapters.items()}}


def restore_logbook(state: dict[str, Any] | list[dict[str, Any]]) -> Any:
    """The logbook of :func:`logbook_state`; a list is a checkpoint from before chapters (flat records)."""
    from deap import tools

    book = tools.Logbook()
    if isinstance(state, list):
        for rec in state:
            book.record(**rec)
        return book
    for rec in state["records"]:
        book.append(dict(rec))
    for name, chapter in state["chapters"].items():
        book.chapters[name] = restore_logbook(chapter)
    return book


def halloffame_state(halloffame: Any) -> list[dict[str, Any]]:
    """The hall of fame's levels, fitness, scoring update and lineage, best first."""
    return [{"level": ind.to_text(), "fitness": float(ind.fitness.values[0]),
             "scored_at": int(getattr(ind, "scored_at", -1)), **lineage(ind)} for ind in halloffame]


def restore_halloffame(halloffame: Any, state: list[dict[str, Any]]) -> None:
    """Refill ``halloffame`` (emptied first) from :func:`halloffame_state`."""
    halloffame.clear()
    entries = []
    for entry in state:
        ind = make_individual(Level.from_text(entry["level"]), entry["uid"], entry["parent"],
                              entry["generation"], entry["born"])
        set_fitness(ind, entry["fitness"])
        ind.scored_at = entry["scored_at"]
        entries.append(ind)
    halloffame.update(entries)


def save(payload: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write ``payload`` atomically to ``path`` (temp file in the same folder, fsync, rename).

    Any failure removes the temp file, keeps the previous checkpoint and is a one-line CheckpointError
    saying "disk full" or "not writable" with the path (torch reports a full disk as a RuntimeError)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        packed = pack(payload)
        with open(tmp, "wb") as fh:
            torch.save({"format": FORMAT_VERSION, **packed, CHECKSUM: checksum(packed)}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        tmp.unlink(missing_ok=True)
        raise CheckpointError(f"cannot write checkpoint {path}: {write_failure(exc, path.parent)}; "
                              "the previous checkpoint is kept") from None
    return path


def load(path: str | os.PathLike) -> dict[str, Any]:
    """A checkpoint's payload; CheckpointError (one line) for a missing, torn, foreign or unsafe file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is not a readable evo-ued checkpoint (empty file)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        # torch's message advises re-running with weights_only=False, i.e. executing the file's code:
        # never repeat that advice about a file that failed the safe loader.
        raise CheckpointError(f"{path} is not a readable evo-ued checkpoint (garbage, torn, or objects the safe "
                              "loader refuses)") from None
    except Exception as exc:  # torn or foreign files raise several types (RuntimeError, EOFError, ...)
        first = (str(exc).strip().splitlines() or ["truncated"])[0][:200]
        raise CheckpointError(f"{path} is not a readable evo-ued checkpoint ({type(exc).__name__}: {first})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION:
        raise CheckpointError(f"{path} is not an evo-ued checkpoint of format {FORMAT_VERSION}")
    stored = data.pop(CHECKSUM, None)   # checkpoints from before checksums have none to verify
    data.pop("format")
    if stored is not None and stored != checksum(data):
        raise CheckpointError(f"{path} is corrupted: its contents do not match the checksum written with them")
    return unpack(data)


def checksum(packed: Any) -> str:
    """SHA-256 of a packed payload: every tensor's dtype, shape and bytes and every other value, in
    key order, so that a flipped bit anywhere in the stored state is found on load."""
    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            flat = x.detach().reshape(-1).contiguous()
            h.update(f"T{x.dtype}{tuple(x.shape)}".encode())
            h.update(flat.view(torch.uint8).numpy().tobytes() if flat.numel() else b"")
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=str):
                h.update(repr(k).encode())
                feed(x[k])
            h.update(b"}")
        elif isinstance(x, (list, tuple)):
            h.update(b"(" if isinstance(x, tuple) else b"[")
            for v in x:
                feed(v)
            h.update(b")")
        else:
            h.update(f"{type(x).__name__}:{x!r};".encode())

    feed(packed)
    return h.hexdigest()


def _step(p: Path) -> int:
    try:
        return int(p.stem.split("-", 1)[1])
    except (IndexError, ValueError):
        return -1


def checkpoints(folder: Path) -> list[Path]:
    """``ckpt-<updates>.pt`` files of ``folder``, oldest first."""
    return sorted((p for p in folder.glob("ckpt-*.pt") if _step(p) >= 0), key=_step)


def archived(path: Path, archive_every: int) -> bool:
    """Whether the checkpoint ``path`` is kept for good: its update is a positive multiple of
    ``archive_every`` (0: none is), as a paper's fixed-update comparisons (update 20000) need."""
    step = _step(path)
    return archive_every > 0 and step > 0 and step % archive_every == 0


def rotate(folder: Path, keep: int, archive_every: int = 0) -> list[Path]:
    """Keep the ``keep`` newest ``ckpt-*.pt`` files in ``folder`` (0: every one) and the archived ones
    (:func:`archived`), which never rotate away; returns the removed ones."""
    old = [p for p in checkpoints(folder)[:-keep] if not archived(p, archive_every)] if keep > 0 else []
    for p in old:
        try:
            p.unlink(missing_ok=True)
        except OSError as exc:
            raise CheckpointError(f"cannot remove old checkpoint {p}: {write_failure(exc, folder)}") from None
    return old


def latest(folder: Path) -> Path | None:
    files = checkpoints(folder)
    return files[-1] if files else None


def load_newest(folder: Path, run_id: str | None = None) -> tuple[Path, dict[str, Any]]:
    """The newest checkpoint of ``folder`` that loads (and, given ``run_id``, belongs to that run),
    warning (stderr) about each newer file skipped: corrupt, torn, or another run's (a folder that
    holds a copied-in checkpoint of run B must not make a resume of run A continue B)."""
    files = checkpoints(folder)
    bad: list[str] = []
    foreign: list[str] = []
    for p in reversed(files):
        try:
            state = load(p)
        except CheckpointError as exc:
            bad.append(str(exc))
            continue
        owner = state.get("run_id") if isinstance(state, dict) else None
        if run_id is not None and owner is not None and owner != run_id:
            bad.append(f"{p}: it is a checkpoint of run {owner}, not of run {run_id}")
            foreign.append(str(owner))
            continue
        for msg in bad:
            print(f"warning: skipping {msg}; using {p}", file=sys.stderr)
        return p, state
    if foreign and len(foreign) == len(files):
        raise CheckpointError(f"no checkpoint of run {run_id} in {folder}: its {len(files)} ckpt-*.pt belong to "
                              f"run {', '.join(sorted(set(foreign)))}; resume that run by its own id")
    if bad:
        raise CheckpointError(f"no readable checkpoint in {folder}: none of its {len(bad)} ckpt-*.pt loads; "
                              f"the newest: {bad[0]}")
    raise CheckpointError(f"{folder} holds no ckpt-*.pt")


def remove_stale_temps(root: Path) -> list[Path]:
    """Delete temp files under ``root`` left by a write whose process is gone (kill -9 mid-write)."""
    removed = []
    for tmp in root.glob(f"*/.ckpt-*.pt{TMP_MARK}*"):
        try:
            pid = int(tmp.name.rsplit(TMP_MARK, 1)[1])
            os.kill(pid, 0)
            if pid != os.getpid():
                continue  # a live writer's file
            # our own pid: this process has written nothing yet, so the file is an older process's
        except ProcessLookupError:
            pass
        except (ValueError, PermissionError):
            continue
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


