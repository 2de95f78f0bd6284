"""Where a sweep's tasks run: a cluster given by ``--address`` (the user's own), or a private local Ray
on loopback only; and what one task asks of it."""

from __future__ import annotations

import logging
import os
import socket
import tempfile
from pathlib import Path
from typing import Any

from evo_ued.experiments.sweep.spec import SweepError, SweepSpec

LOOPBACK = "127.0.0.1"


def check_address(address: str) -> str:
    """Fail fast on an unreachable cluster: `ray.init` on a dead address retries for minutes."""
    if address == "auto":
        found = os.environ.get("RAY_ADDRESS") or _current_cluster()
        if not found:
            raise SweepError("--address auto: no running Ray cluster found on this machine (start one with "
                             "`ray start --head`, or give --address HOST:PORT)")
        _tcp_check(found, address)
        return address
    _tcp_check(address, address)
    return address


def _current_cluster() -> str | None:
    # Where `ray start --head` records the newest local cluster's address (what address="auto" reads).
    path = Path(os.environ.get("RAY_TMPDIR", tempfile.gettempdir())) / "ray" / "ray_current_cluster"
    try:
        return path.read_text().strip() or None
    except OSError:
        return None


def _tcp_check(target: str, shown: str, timeout: float = 5.0) -> None:
    hostport = target.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        if target.startswith("ray://"):
            host, port = hostport, "10001"
        else:
            raise SweepError(f"--address {shown!r}: use auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise SweepError(f"--address {shown!r}: cannot reach a Ray cluster at {host}:{port} ({exc.strerror or exc})") from None


def start_ray(address: str | None, cpus: int | None = None) -> None:
    """Join the cluster at ``address``, or start a private Ray whose every server (GCS, raylet, workers,
    agents) listens on 127.0.0.1 only: nobody else on the network can submit work to it."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None:
        # Ray picks the node's address before ray.init is called and turns an explicit 127.0.0.1 into the
        # machine's address; with "clusters" off (the setting Ray uses on macOS and Windows) the node is
        # loopback and its servers bind loopback. Read when ray is imported, so set before the import.
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    import ray

    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is not None:
        ray.init(address=address, **quiet)
        return
    # address="local": a private instance even while another cluster runs here (a plain ray.init()
    # would join the newest `ray start` cluster and refuse num_cpus).
    os.environ.setdefault("RAY_AUTH_MODE", "token")
    for attempt in range(3):
        try:
            ray.init(address="local", num_cpus=cpus, include_dashboard=False, _node_ip_address=LOOPBACK, **quiet)
            break
        except Exception:
            # Ray waits a fixed 30 s for its raylet; an overloaded machine can miss that: try again.
            ray.shutdown()
            if attempt == 2:
                raise
    node = ray.util.get_node_ip_address()
    if node != LOOPBACK:  # ray was imported before the setting above: refuse rather than listen on the network
        ray.shutdown()
        raise RuntimeError(f"the local Ray came up on {node}, not {LOOPBACK}; start the sweep in a fresh process")


def task_options(spec: SweepSpec) -> dict[str, Any]:
    """Ray's resource request of one run: ``--cpus-per-run`` CPUs and ``--gpus-per-run`` GPUs (a fraction
    shares a GPU: 0.2 puts five runs on each). Ray gives a run with GPUs its own CUDA_VISIBLE_DEVICES, so
    its ``--device auto`` is the GPU it was given; a run without GPUs sees none and trains on the CPU."""
    # max_calls=1: a fresh process per run (clean torch thread state; frees the worker's memory after).
    return {"num_cpus": spec.cpus_per_run, "num_gpus": spec.gpus_per_run, "max_retries": spec.max_retries,
            "retry_exceptions": False, "max_calls": 1}


def check_fits(spec: SweepSpec, cpus: int | None, address: str | None) -> None:
    """A run asking for more CPUs or GPUs than a local Ray has would wait forever: refuse it up front."""
    have = cpus or os.cpu_count() or 1
    g = spec.gpus_per_run
    if not (g >= 0) or (g > 1 and g != int(g)):  # Ray's rule: a fraction of one GPU or whole GPUs
        raise SweepError(f"--gpus-per-run {g}: give 0 (CPU runs), a fraction in (0, 1] to share a GPU, or a whole "
                         "number of GPUs")
    if address is None and spec.cpus_per_run > have:
        raise SweepError(f"--cpus-per-run {spec.cpus_per_run} is more than the local Ray's {have} CPUs")
    if address is None and spec.gpus_per_run > 0:
        import torch

        gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if spec.gpus_per_run > gpus:
            raise SweepError(f"--gpus-per-run {spec.gpus_per_run} needs a GPU; this machine has {gpus} for the "
                             "local Ray (give --address for a cluster with GPUs)")
