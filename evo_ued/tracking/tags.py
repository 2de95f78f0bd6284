"""The tags every run carries: what ran, and which code and library versions ran it."""

from __future__ import annotations

import importlib.metadata
from collections.abc import Iterable

from evo_ued.common.version import __version__
from evo_ued.tracking.provenance import source_revision


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def standard_tags(
    algorithm: str, operators: str | Iterable[str], fitness: str, generator: str
) -> dict[str, str]:
    """The tags every evo-ued run carries: what ran, and which code and library versions ran it."""
    ops = operators if isinstance(operators, str) else ",".join(operators)
    rev = source_revision()
    return {
        "algorithm": str(algorithm),
        "operators": ops,
        "fitness": str(fitness),
        "generator": str(generator),
        "evo_ued.version": __version__,
        "torch.version": _version("torch"),
        # The installed package's own checkout, wherever the run was started from.
        "git.commit": rev.commit,
        "git.dirty": rev.dirty,
        # MLflow's own source tag would name the commit of the entry point's folder; the UI shows this one.
        **({"mlflow.source.git.commit": rev.commit} if rev.commit != "unknown" else {}),
    }
