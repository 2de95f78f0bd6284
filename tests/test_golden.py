"""Golden runs: a fixed small run per preset must give bit-identical metrics, population and
checkpoint state to a recording in ``tests/golden/loop-<cpu capability>.json``.

The recordings are older than the code they check, so a refactor that claims "behaviour unchanged"
is checked against what the code did before it: ``loop-avx2.json`` predates the present architecture,
``loop-avx512.json`` was made at c242dc1 (2026-12-18's main) when the project's machines turned
AVX-512. Floats are compared exactly (JSON keeps Python's round-tripping repr); arrays and tensors
through SHA-256 of their bytes. Float results depend on the CPU's vector unit and the torch/numpy
builds, so a recording is compared only where its platform matches; with none matching, the test is
skipped with the reason.

Record this platform's (only when a behaviour change is intended, or for a new platform, from a
checkout of the code before the change; say so in the commit): ``python tests/test_golden.py --record``.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from evo_ued.config import apply_overrides, preset_config
from evo_ued.algorithms.loop import Loop
from evo_ued.evolution.records import flat_records

GOLDEN_DIR = Path(__file__).parent / "golden"
PRESETS = ("accel", "plr-robust", "plr", "dr", "lava-accel")
UPDATES = 20
# Metrics added after the recording (pure additions: every recorded metric must still match exactly).
ADDED_SINCE_RECORDING = ("_levels_solved", "_first_solved")
# Copies of a chapter's level statistics under the name of the levels the student trained on.
ADDED_PREFIXES = ("levels/train/",)
# The recordings' settings where a preset changed after them (an intended change): lava-accel's
# random lava editor and default staleness, before it took the paper's learned editor and Table 6's 0.5.
RECORDED_AS = {"lava-accel": dict(editor="random_ops", operators="add_lava,remove_lava", staleness_coef=0.3)}
SMALL = dict(num_envs=4, num_steps=48, capacity=12, grid_size=9, max_steps=30, threads=1, act_threads=1,
             eval_interval=0, image_interval=0, seed=3)


def platform_key() -> dict[str, str]:
    return {"machine": platform.machine(), "torch": torch.__version__, "numpy": np.__version__,
            "cpu_capability": torch.backends.cpu.get_cpu_capability()}


def _digest(obj) -> str:
    """SHA-256 over a nested structure of tensors, arrays, numbers and strings, in a fixed order."""
    h = hashlib.sha256()

    def feed(x) -> None:
        if isinstance(x, torch.Tensor):
            h.update(b"T" + str(x.dtype).encode() + str(tuple(x.shape)).encode())
            h.update(x.detach().contiguous().numpy().tobytes())
        elif isinstance(x, np.ndarray):
            h.update(b"A" + str(x.dtype).encode() + str(x.shape).encode())
            h.update(np.ascontiguousarray(x).tobytes())
        elif isinstance(x, dict):
            for k in sorted(x, key=str):
                h.update(b"K" + str(k).encode())
                feed(x[k])
        elif isinstance(x, (list, tuple)):
            h.update(b"L%d" % len(x))
            for v in x:
                feed(v)
        elif isinstance(x, float):
            h.update(b"F" + float(x).hex().encode())
        else:
            h.update(b"S" + repr(x).encode())

    feed(obj)
    return h.hexdigest()


def _json_float(v: float):
    # NaN and inf as strings: exact, and the file stays strict JSON.
    return v if math.isfinite(v) else repr(v)


def snapshot(preset: str) -> dict:
    """Run ``preset`` for UPDATES student updates at SMALL settings; every cycle's metrics (timings
    excluded) and digests of each part of the checkpoint state."""
    loop = Loop(apply_overrides(preset_config(preset), {**RECORDED_AS.get(preset, {}), **SMALL}, "golden"))
    cycles = []
    while loop.updates < UPDATES:
        st = loop.cycle()
        metrics = {k: _json_float(float(v)) for k, v in sorted(st.metrics.items()) if not k.startswith("perf/")}
        cycles.append({"kind": st.kind, "trained": st.trained, "metrics": metrics})
    state = loop.state_dict()
    # The logbook's layout changed with the architecture step (flat records -> DEAP chapters); its
    # content is compared in the layout of the recording.
    state["logbook"] = flat_records(loop.logbook)
    return {"cycles": cycles,
            "state": {part: _digest(value) for part, value in sorted(state.items())},
            "top_levels": [lv.to_text() for lv in loop.top_levels(3)]}


def golden_path() -> Path:
    """This platform's recording (one file per CPU capability)."""
    return GOLDEN_DIR / f"loop-{platform_key()['cpu_capability'].lower()}.json"


def record() -> Path:
    data = {"platform": platform_key(), "updates": UPDATES, "settings": SMALL,
            "presets": {p: snapshot(p) for p in PRESETS}}
    path = golden_path()
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def _golden() -> dict:
    recorded = [json.loads(p.read_text(encoding="utf-8")) for p in sorted(GOLDEN_DIR.glob("loop-*.json"))]
    for data in recorded:
        if data["platform"] == platform_key():
            return data
    pytest.skip(f"golden recorded on {[d['platform'] for d in recorded]}, this is {platform_key()}: float results "
                "differ across these")


@pytest.mark.parametrize("preset", PRESETS)
def test_run_is_bit_identical_to_the_recording(preset):
    want = _golden()["presets"][preset]
    got = snapshot(preset)
    assert len(got["cycles"]) == len(want["cycles"]), "a different number of cycles to reach the same updates"
    for i, (g, w) in enumerate(zip(got["cycles"], want["cycles"])):
        assert (g["kind"], g["trained"]) == (w["kind"], w["trained"]), f"cycle {i}"
        added = set(g["metrics"]) - set(w["metrics"])
        assert set(w["metrics"]) <= set(g["metrics"]), f"cycle {i}: recorded metrics missing"
        assert all(k.endswith(ADDED_SINCE_RECORDING) or k.startswith(ADDED_PREFIXES) for k in added), \
            f"cycle {i}: unexpected metrics {added}"
        diff = {k: (g["metrics"][k], w["metrics"][k]) for k in w["metrics"] if g["metrics"][k] != w["metrics"][k]}
        assert not diff, f"cycle {i}: metrics differ (got, recorded): {diff}"
    assert got["state"] == want["state"], "checkpoint state differs (parts with a different digest)"
    assert got["top_levels"] == want["top_levels"]


def test_digest_tells_apart_what_a_checkpoint_must_keep():
    a = {"w": torch.zeros(3), "n": 1, "x": 0.1}
    assert _digest(a) == _digest({"x": 0.1, "n": 1, "w": torch.zeros(3)})  # key order is irrelevant
    assert _digest(a) != _digest({**a, "w": torch.tensor([0.0, 0.0, 1e-30])})
    assert _digest(a) != _digest({**a, "x": 0.1 + 2 ** -56})
    assert _digest(a) != _digest({**a, "w": torch.zeros(3, dtype=torch.float64)})


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/test_golden.py --record")
    print(f"recorded {record()}")
