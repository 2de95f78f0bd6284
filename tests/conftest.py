import importlib.util
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Every test runs at 1 torch thread and leaves the count as it found it: tiny GEMMs gain nothing
    from a second thread, and on a busy 2-core machine spinning OpenMP threads run 10-40x slower.
    (The loop sets its own counts from its config; this restores them afterwards.)"""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def bench_module(relpath: str):
    """A script under bench/ imported as a module (bench/ is no package); its folder is importable
    while it loads, for the scripts that import a sibling."""
    path = Path(__file__).resolve().parents[1] / "bench" / relpath
    sys.path.insert(0, str(path.parent))
    try:
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(path.parent))


def cli_error(args, capsys) -> tuple[int, list[str], str]:
    """Run `evo-ued ARGS` in-process (the same main() the console script calls, to keep the suite fast):
    (exit status, the non-empty stderr lines, the whole stderr)."""
    from evo_ued.cli import main

    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    return code, [ln for ln in err.splitlines() if ln.strip()], err


# ---- `evo-ued sweep` / `evo-ued report`: a real Ray head and one tiny sweep, shared by both test files.

TINY_RUN = ["--updates", "3", "--grid-size", "7", "--num-envs", "4", "--num-steps", "16", "--capacity", "16",
            "--max-steps", "20", "--eval-interval", "1", "--eval-episodes", "2", "--eval-mazes", "SixteenRooms,Maze",
            "--checkpoint-interval", "1", "--image-interval", "0"]


def cli_env() -> dict:
    """The environment of a user's shell, minus stores and clusters of the developer's own."""
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "RAY_AUTH_MODE": "disabled",
           "RAY_USAGE_STATS_ENABLED": "0", "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false"}
    for key in ("MLFLOW_TRACKING_URI", "RAY_ADDRESS"):
        env.pop(key, None)
    return env


def evo_cli(args, cwd, timeout=600):
    return subprocess.run([sys.executable, "-m", "evo_ued.cli", *args], cwd=cwd, env=cli_env(), capture_output=True,
                          text=True, timeout=timeout)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_group(proc: subprocess.Popen, grace: float = 20.0) -> None:
    """End a process started with start_new_session=True and everything it started (its own group only)."""
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # children that outlived the leader
    except ProcessLookupError:
        pass


@pytest.fixture(scope="session")
def ray_head(tmp_path_factory):
    """A real Ray head (`ray start --head --block`) on a free port, stopped by its own process group:
    `ray stop` would stop every Ray on the machine."""
    tmp = tmp_path_factory.mktemp("rayhead")
    port = free_port()
    ray_bin = str(Path(sys.executable).parent / "ray")
    log = open(tmp / "head.log", "w")
    proc = subprocess.Popen([ray_bin, "start", "--head", "--block", "--port", str(port), "--num-cpus", "2",
                             "--node-ip-address", "127.0.0.1", "--include-dashboard=false", "--disable-usage-stats"],
                            cwd=tmp, env=cli_env(), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 120
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                stop_group(proc)
                raise RuntimeError(f"ray head did not start: {(tmp / 'head.log').read_text()[-2000:]}")
            time.sleep(0.5)
    time.sleep(3)  # the GCS port opens before the raylet has registered
    yield f"127.0.0.1:{port}"
    stop_group(proc, grace=5.0)
    log.close()


@pytest.fixture(scope="session")
def cluster_sweep(ray_head, tmp_path_factory):
    """accel and dr x seeds 0-1, 3 updates each, on the test's Ray head: (folder, store URI, sweep id, stderr)."""
    tmp = tmp_path_factory.mktemp("sweep")
    uri = f"sqlite:///{tmp}/store.db"
    proc = evo_cli(["sweep", "--presets", "accel,dr", "--seeds", "0-1", "--address", ray_head, "--tracking-uri", uri,
                    "--poll", "1", "--experiment", "tiny-sweep", *TINY_RUN], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-4000:]
    sweep_id = re.search(r"sweep ([0-9a-f]{32}):", proc.stderr).group(1)
    return tmp, uri, sweep_id, proc.stderr
