"""Third-party INFO logs (MLflow's store set-up, alembic's migrations, Ray's start-up, the UI server's
Starlette / uvicorn lines) off unless ``--verbose``: a run's output is evo-ued's own lines and warnings.

Set through the environment before those libraries are imported, so that processes they start (Ray's
workers, MLflow's UI server) inherit it; a value the user exported is kept.
"""

from __future__ import annotations

import logging
import os

THIRD_PARTY = ("mlflow", "alembic", "ray", "starlette", "uvicorn", "httpx", "urllib3", "numba")
VERBOSE_HELP = "show third-party INFO logs (MLflow, alembic, Ray, Starlette), which are off by default"


def quiet_third_party(verbose: bool = False) -> None:
    """Warnings and errors only from THIRD_PARTY's loggers, unless ``verbose``."""
    if verbose:
        return
    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")
    os.environ.setdefault("RAY_LOGGER_LEVEL", "warning")
    for name in THIRD_PARTY:
        logger = logging.getLogger(name)
        if logger.level in (logging.NOTSET, logging.DEBUG, logging.INFO):
            logger.setLevel(logging.WARNING)
