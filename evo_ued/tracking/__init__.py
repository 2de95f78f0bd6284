"""Experiment tracking on MLflow: one `Tracker` per run, metrics written off the hot path.

The default store is `sqlite:///runs/mlflow.db` (relative to the current directory) with artifacts
under `runs/artifacts/<experiment>`. mlflow is imported lazily: `import mlflow` alone takes seconds.
"""

import os

# MLflow 3 reads this at import; every tracking module imports this package first. An explicit user
# choice wins either way.
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
