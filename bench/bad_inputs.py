"""Count how `evo-ued` answers the bad inputs of bench/bad_input_cases.py (the table tests/test_bad_inputs.py
also runs), each run as a user would run it: its own process, with a time limit. Needs the installed
package and mlflow, not pytest or the tests folder.

Each input is classified as a clean error (exit 2, one line, no traceback), a traceback, a hang (still
running at the limit, no MLflow run created), accepted silently (exit 0, or still running at the limit
with a run created, i.e. training), or other; "run created" counts inputs that left an MLflow run.

    python bench/bad_inputs.py [--timeout 60]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the case table beside this script

from bad_input_cases import CASES, case_args, make_world  # noqa: E402


def _runs(store: str) -> int:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(store)
    return len(client.search_runs([e.experiment_id for e in client.search_experiments()]))


def classify(args: list[str], root: Path, store: str, timeout: float) -> tuple[str, str]:
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "EVO_UED_STORE_WAIT": "5", "PYTHONPATH": os.pathsep.join(
        [str(root), os.environ.get("PYTHONPATH", "")])}
    env.pop("MLFLOW_TRACKING_URI", None)
    before = _runs(store)
    proc = subprocess.Popen([sys.executable, "-m", "evo_ued.cli", *args], cwd=root, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)  # the whole group: an `evo-ued ui` child server too
        proc.communicate()
        return ("accepted silently" if _runs(store) > before else "hang"), "still running"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    created = _runs(store) > before
    if "Traceback" in err:
        return "traceback", (lines[-1] if lines else "")[:160]
    if proc.returncode == 2 and len(lines) == 1 and not created:
        return "clean error", lines[0][:160]
    if proc.returncode == 0:
        return "accepted silently", "exit 0"
    return "other", f"exit {proc.returncode}, {len(lines)} lines, run created: {created}: {lines[-1][:120] if lines else ''}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per input before it counts as running on")
    ns = ap.parse_args()
    counts: Counter[str] = Counter()
    with tempfile.TemporaryDirectory() as tmp, socket.socket() as mute, socket.socket() as closed:
        mute.bind(("127.0.0.1", 0))
        mute.listen(1)  # listens, never accepts nor answers
        closed.bind(("127.0.0.1", 0))
        root = Path(tmp)
        places = {**make_world(root), "port": mute.getsockname()[1], "closed": closed.getsockname()[1]}
        closed.close()
        for raw, _ in CASES:
            args = case_args(raw, places)
            kind, detail = classify(args, root, places["store"], ns.timeout)
            counts[kind] += 1
            print(f"{kind:<18} evo-ued {' '.join(raw)[:70]}  | {detail}", flush=True)
    print(f"\n{len(CASES)} bad inputs tried: " + ", ".join(
        f"{counts[k]} {k}" for k in ("clean error", "traceback", "hang", "accepted silently", "other")))


if __name__ == "__main__":
    main()
