"""`evo-ued ui`: the MLflow UI over a local store, started and stopped without leftover processes.

The server runs in its own process group (session) so that a group kill also takes its uvicorn
workers; MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false keeps MLflow 3 from spawning huey job consumers.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import webbrowser
from pathlib import Path
from typing import IO, Any

from evo_ued.tracking.store import open_store
from evo_ued.tracking.uiview import VIEW_TAG, comparison_url
from evo_ued.tracking.uris import resolve_tracking_uri, sqlite_path

# What to do when MLflow shows its GenAI pages (Traces, Sessions) instead of the runs: the global
# switch of MLflow 3.18's sidebar, which the printed link sets only for the page it opens.
TRAINING_MODE_HINT = ("if MLflow shows its GenAI pages (Traces, Sessions) instead of the runs, pick "
                      "'Model training' in the switch at the top of its left sidebar; its Assistant panel, "
                      "open on a browser's first visit, closes with its x")


def ui_command(tracking_uri: str, host: str = "127.0.0.1", port: int = 5000, workers: int = 1) -> list[str]:
    """The `mlflow server` command line for `tracking_uri`."""
    cmd = [
        sys.executable, "-m", "mlflow", "server",
        "--backend-store-uri", tracking_uri,
        "--host", host, "--port", str(int(port)), "--workers", str(int(workers)),
    ]  # fmt: skip
    db = sqlite_path(tracking_uri)
    if db is not None:
        # Experiments created from the UI then keep their artifacts beside the db, as Tracker does.
        cmd += ["--default-artifact-root", (Path(db).parent / "artifacts").resolve().as_uri()]
    return cmd


def ui_env() -> dict[str, str]:
    env = dict(os.environ)
    env["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] = "false"
    env.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    return env


def _check_port_free(host: str, port: int) -> None:
    if not 1 <= int(port) <= 65535:
        raise ValueError(f"port must be in 1..65535, got {port}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as e:
            raise ValueError(f"cannot serve the UI on {host}:{port}: {e.strerror or e}; pick another --port") from None


def start_ui(
    tracking_uri: str,
    host: str = "127.0.0.1",
    port: int = 5000,
    workers: int = 1,
    timeout: float = 120.0,
    output: int | IO | None = None,
) -> subprocess.Popen:
    """Start the MLflow server in a new process group and wait until it answers `/health`.

    `output`: where the server's stdout/stderr go (None: inherited). Raises RuntimeError if the
    server exits or is not ready within `timeout` seconds (the group is killed first).
    """
    tracking_uri = resolve_tracking_uri(tracking_uri)
    _check_port_free(host, int(port))
    proc = subprocess.Popen(
        ui_command(tracking_uri, host, port, workers),
        env=ui_env(),
        stdin=subprocess.DEVNULL,
        stdout=output,
        stderr=subprocess.STDOUT if output is not None else None,
        start_new_session=True,
    )
    try:
        _wait_ready(proc, f"http://{host}:{port}/health", timeout)
    except BaseException:
        # Also on Ctrl-C during start-up: never leave a half-started server behind.
        stop_ui(proc)
        raise
    return proc


def _wait_ready(proc: subprocess.Popen, url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"mlflow server exited with code {proc.returncode} before it was ready")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
            pass
        time.sleep(0.25)
    raise RuntimeError(f"mlflow server at {url} not ready after {timeout:.0f} s")


def _group_members(pgid: int) -> list[int]:
    """Live (non-zombie) processes of group `pgid`."""
    proc = Path("/proc")
    if not proc.is_dir():  # not Linux: kill(0) is the best probe there is
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return []
        except PermissionError:
            pass
        return [pgid]
    members = []
    for d in proc.iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        # Fields after the parenthesised command: state ppid pgrp ...
        fields = stat[stat.rfind(")") + 2 :].split()
        if len(fields) > 2 and int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(d.name))
    return members


def _wait_group(pgid: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not _group_members(pgid):
            return True
        time.sleep(0.1)
    return not _group_members(pgid)


def stop_ui(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """Stop the server's whole process group: SIGTERM, then SIGKILL after `timeout` s; reap it."""
    pgid = proc.pid  # start_new_session: the leader's pid is the group id
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            continue
        if _wait_group(pgid, timeout if sig == signal.SIGTERM else 2 * timeout):
            break
    return proc.returncode


def comparison_experiment(client: Any, name: str | None = None) -> tuple[str, str] | None:
    """(id, name) of the experiment the UI should open on: ``name``, else the one with evo-ued's saved
    views whose latest run started last; None when the store has no such experiment. A ``name`` the
    store lacks is a ValueError naming the experiments it has."""
    exps = client.search_experiments()
    if name is not None:
        for e in exps:
            if e.name == name:
                return e.experiment_id, e.name
        have = ", ".join(sorted(repr(e.name) for e in exps)) or "none"
        raise ValueError(f"--experiment {name!r} is not in this store (its experiments: {have})")
    ours = [e for e in exps if VIEW_TAG in e.tags]
    if not ours:
        return None
    latest = client.search_runs([e.experiment_id for e in ours], order_by=["attributes.start_time DESC"], max_results=1)
    pick = next((e for e in ours if latest and e.experiment_id == latest[0].info.experiment_id), ours[0])
    return pick.experiment_id, pick.name


def has_browser() -> bool:
    """Whether this session can show a graphical browser: never a text one, which would take over the
    terminal the server's Ctrl-C needs, nor anything on a Linux machine without a display."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        browser = webbrowser.get()
    except webbrowser.Error:
        return False
    return type(browser) is not webbrowser.GenericBrowser  # GenericBrowser: the console browsers (lynx, w3m)


def open_in_browser(url: str) -> bool:
    """Open ``url`` in the user's browser when there is one; False (never an error) otherwise."""
    if not has_browser():
        return False
    try:
        return bool(webbrowser.open(url, new=2))
    except Exception:  # noqa: BLE001 - a browser that fails to start is not the UI failing
        return False


def ui_lines(base: str, experiment: tuple[str, str] | None, uri: str) -> list[str]:
    """What `evo-ued ui` prints on stdout once the server answers: the link to open first."""
    if experiment is None:
        return [f"MLflow UI: {base}  (Ctrl-C to stop)",
                f"  no evo-ued run in {uri} yet: `evo-ued run` starts one; {TRAINING_MODE_HINT}"]
    exp_id, name = experiment
    return [f"Comparison of experiment {name!r}: {comparison_url(base, exp_id)}  (Ctrl-C to stop)",
            f"  level images: {comparison_url(base, exp_id, levels=True)}",
            f"  MLflow UI: {base}; {TRAINING_MODE_HINT}"]


def serve_ui(tracking_uri: str | None, host: str = "127.0.0.1", port: int = 5000, experiment: str | None = None,
             browser: bool = True) -> int:
    """Run the UI until Ctrl-C or SIGTERM, then stop it and every process it started.

    Prints (and with ``browser`` opens, where a browser can be shown) the comparison view of
    ``experiment`` (default: the experiment of the latest evo-ued run). Returns 0 after an interrupt,
    else the server's exit code.
    """
    from mlflow.tracking import MlflowClient

    uri = resolve_tracking_uri(tracking_uri)
    _check_port_free(host, int(port))  # a port in use is bad input: one line, before anything starts
    open_store(uri)  # created under the store lock, not by the server racing a training run
    target = comparison_experiment(MlflowClient(uri), experiment)  # a wrong name: one line, before the server
    print(f"Starting the MLflow UI for {uri} ...", file=sys.stderr, flush=True)

    def _terminate(signum, frame):
        raise KeyboardInterrupt

    # Both installed explicitly: a process started in the background inherits SIGINT ignored.
    old = {s: signal.signal(s, _terminate) for s in (signal.SIGINT, signal.SIGTERM)}
    proc = None
    try:
        # Server logs go to stderr: stdout carries only the links.
        proc = start_ui(uri, host=host, port=port, output=sys.stderr)
        base = f"http://{host}:{port}"
        print("\n".join(ui_lines(base, target, uri)), flush=True)
        if browser and target is not None:
            open_in_browser(comparison_url(base, target[0]))
        return proc.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        if proc is not None:
            stop_ui(proc)
        for s, handler in old.items():
            signal.signal(s, handler)
