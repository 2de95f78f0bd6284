"""Experiment tracking on MLflow: one `Tracker` per run, metrics written off the hot path.

The default store is the nearest `runs/mlflow.db` at or above the current folder, else
`sqlite:///runs/mlflow.db` here (`uris.given_uri`), with artifacts under `runs/artifacts/<experiment>`. mlflow is imported lazily: `import mlflow` alone takes seconds.
"""

import os

# MLflow 3 reads this at import; every tracking module imports this package first. An explicit user
# choice wins either way.
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
