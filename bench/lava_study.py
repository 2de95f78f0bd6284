"""The lava study (the paper's Table 2, Figures 4 and 15): its commands, its kept results, its table.

    python bench/lava_study.py plan [--seeds 0-4] [--updates 1000] [--store DIR] [--precision fp32]
    python bench/lava_study.py keep --experiment lava-study --tracking-uri URI --out docs/lava/runs.json
    python bench/lava_study.py table docs/lava/runs.json -o DIR

- ``plan`` prints the study's runs in the issue's order (both ACCEL editors, PLR uniform and DR
  Binomial first, then the rest), one ``evo-ued run`` per column and seed, each with its ``keep``.
  Each run has its own store folder outside the work tree; run two at a time.
- ``keep`` reads finished runs from their MLflow store and merges each run's compact result into
  a JSON file that is committed: the final evaluation on Table 2's four sets (``--episodes`` each,
  evaluated from the newest checkpoint where the run has none, as ``evo-ued report`` does), the
  training-level curves averaged per ``--bin`` updates, ACCEL's replay buffer score by number of edits
  at the end, and what the run was (preset, variant, seed, precision, budget, machine, wall time).
- ``table`` redraws everything from that JSON alone: Table 2 (mean ± s.e. over seeds) beside the
  paper's, with Welch's t-test against PLR, as Markdown and CSV, and Figures 4a (return, shortest path
  and lava tiles of the training levels), 4b (buffer score by edits) and 15 (per set), each as PDF and PNG.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

STUDY_ORDER = ("lava-accel", "lava-accel-random", "lava-plr", "lava-dr",
               "lava-plr-binomial", "lava-dr-uniform", "lava-paired", "lava-minimax")
SETS = ("LavaEmpty", "Lava10Tiles", "Lava20Tiles", "LavaCrossingS9N1")
# Figure 4a's panels: the kept curve, its title, its axis.
CURVES = (("return", "return on training levels", "episode return"),
          ("shortest_path", "shortest path", "shortest path to the goal (moves)"),
          ("lava", "lava tiles", "lava tiles"))
FILES = ("table2.md", "table2.csv", *(f"{f}.{e}" for f in ("fig4a_training_levels", "fig4b_buffer_by_edits",
                                                           "fig15_test") for e in ("pdf", "png")))


def seeds(text: str) -> list[int]:
    """``0-4`` or ``0,2,5`` as a list of seeds; SystemExit naming a malformed one."""
    out: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        try:
            out += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
        except ValueError:
            raise SystemExit(f"lava_study.py: --seeds {text!r} is not like 0-4 or 0,2,5") from None
    return out


def plan(args: argparse.Namespace) -> None:
    store = Path(args.store).expanduser().resolve()
    print(f"# The lava study: {len(STUDY_ORDER)} columns x {len(args.seeds)} seeds x {args.updates} updates, "
          f"precision {args.precision}. Two at a time; keep each as it ends, commit the JSON.")
    for preset in STUDY_ORDER:
        for seed in args.seeds:
            folder = store / f"{preset}-s{seed}"
            uri = f"sqlite:///{folder}/mlflow.db"
            print(f"evo-ued run --preset {preset} --seed {seed} --updates {args.updates} --precision {args.precision} "
                  f"--threads 1 --experiment lava-study --tracking-uri {uri} --checkpoint-dir {folder}/checkpoints "
                  f"&& python bench/lava_study.py keep --experiment lava-study --tracking-uri {uri} --out {args.out}")


# ---------------------------------------------------------------------------------------- keep
def binned(curve: dict[int, float], width: int) -> dict[int, float]:
    """Mean of the finite values in each bin of ``width`` updates, keyed by the bin's last update."""
    out: dict[int, list[float]] = {}
    for step, v in curve.items():
        if math.isfinite(v):
            out.setdefault(-(-max(step, 1) // width) * width, []).append(v)
    return {k: float(np.mean(v)) for k, v in sorted(out.items())}


def buffer_by_edits(lineage_csv: str, num_edits: int) -> dict[int, float]:
    """Edits from the generated level (generation x edits per child) -> mean score of those levels."""
    by: dict[int, list[float]] = {}
    for row in csv.DictReader(io.StringIO(lineage_csv)):
        score = float(row["score"]) if row["score"] not in ("", "nan", "-inf", "inf") else math.nan
        if math.isfinite(score):
            by.setdefault(int(row["generation"]) * num_edits, []).append(score)
    return {e: float(np.mean(v)) for e, v in sorted(by.items())}


def kept_run(client: Any, uri: str, run: Any, episodes: int, width: int) -> dict[str, Any]:
    """One finished run's compact result (module docstring)."""
    from evo_ued.experiments import report as R

    rec = R.record(client, run)
    rec.final = R.final_scores(client, uri, rec, list(SETS), episodes, 0)
    params, tags = run.data.params, run.data.tags
    chapter = "replay" if float(params.get("replay_prob", "0")) > 0 else "new"
    keys = {"return": f"student/{chapter}_return", "shortest_path": f"levels/{chapter}/shortest_path",
            "lava": f"levels/{chapter}/lava"}
    curves = {name: binned(R.metric_curve(client, rec.run_id, key), width) for name, key in keys.items()}
    buffer: dict[int, float] = {}
    if params.get("edit_levels") == "True":
        with tempfile.TemporaryDirectory() as d:
            path = client.download_artifacts(rec.run_id, "population/lineage.csv", d)
            buffer = buffer_by_edits(Path(path).read_text(encoding="utf-8"), int(params.get("num_edits", "5")))
    return {"run_id": rec.run_id, "preset": rec.preset, "variant": rec.variant, "seed": rec.seed,
            "algorithm": rec.algorithm, "generator": rec.generator, "updates": rec.updates, "budget": rec.budget,
            "precision": tags.get("precision", params.get("precision", "fp32")), "fitness": tags.get("fitness", ""),
            "machine": tags.get("machine", tags.get("sweep.machine", "")),
            "wall_s": round(((run.info.end_time or 0) - run.info.start_time) / 1000, 1) if run.info.end_time else None,
            "final": {s: rec.final[s] for s in SETS}, "episodes": episodes, "bin": width,
            "curves": {k: {str(u): v for u, v in c.items()} for k, c in curves.items()},
            "buffer_by_edits": {str(e): v for e, v in buffer.items()}}


def keep(args: argparse.Namespace) -> None:
    from mlflow.tracking import MlflowClient

    from evo_ued.tracking.uris import resolve_tracking_uri

    uri = resolve_tracking_uri(args.tracking_uri)
    client = MlflowClient(tracking_uri=uri)
    runs = [client.get_run(r) for r in args.runs]
    if args.experiment:
        exp = client.get_experiment_by_name(args.experiment)
        if exp is None:
            raise SystemExit(f"lava_study.py: no experiment {args.experiment!r} in {uri}")
        runs += client.search_runs([exp.experiment_id], "attributes.status = 'FINISHED'")
    if not runs:
        raise SystemExit("lava_study.py: no finished run to keep; give run ids or --experiment")
    out = Path(args.out)
    kept = json.loads(out.read_text(encoding="utf-8")) if out.exists() else {"runs": []}
    by_id = {r["run_id"]: r for r in kept["runs"]}
    for run in runs:
        by_id[run.info.run_id] = kept_run(client, uri, run, args.episodes, args.bin)
        print(f"[keep] {run.info.run_name}: {by_id[run.info.run_id]['final']}", file=sys.stderr)
    kept["runs"] = sorted(by_id.values(), key=lambda r: (STUDY_ORDER.index(r["preset"])
                                                         if r["preset"] in STUDY_ORDER else 99, r["seed"]))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")  # a killed keep leaves the committed file whole
    tmp.write_text(json.dumps(kept, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out)
    print(f"kept {len(runs)} runs; {out} holds {len(kept['runs'])}")


# --------------------------------------------------------------------------------------- table
def records(kept: dict[str, Any]) -> list[Any]:
    """The kept runs as the report's RunRecords, one method per preset."""
    from evo_ued.experiments import report as R

    return [R.RunRecord(r["run_id"], r["preset"], r["preset"], int(r["seed"]), "FINISHED", int(r["updates"]),
                        {s: float(v) for s, v in r["final"].items()}, generator=r["generator"],
                        algorithm=r["algorithm"], variant=r["variant"], budget=int(r["budget"])) for r in kept["runs"]]


def table(kept: dict[str, Any], out: Path, reps: int = 2000) -> str:
    """Write FILES into ``out`` from the kept runs alone; returns the Markdown of Table 2."""
    from evo_ued.experiments import report as R
    from evo_ued.experiments import report_figures as F

    recs = records(kept)
    methods = [m for m in STUDY_ORDER if any(r.method == m for r in recs)]
    methods += sorted({r.method for r in recs} - set(methods))
    baseline = "lava-accel" if "lava-accel" in methods else methods[0]
    rows = R.table(recs, list(SETS), baseline, reps=reps)
    paper = R.paper_rows(recs, list(SETS), rows)
    out.mkdir(parents=True, exist_ok=True)
    R.write_csv(rows, out / "table2.csv", paper)
    runs = kept["runs"]
    budgets = sorted({r["budget"] for r in runs})
    precisions = sorted({r["precision"] for r in runs})
    md = (f"Test solved rate, {runs[0]['episodes']} trials per set, mean ± s.e. over seeds; "
          f"{'/'.join(map(str, budgets))} updates; precision {', '.join(precisions)}.\n\n"
          + R.markdown(rows, methods) + "\n**Against the paper's Table 2** (5 seeds, 1,000 updates):\n\n"
          + R.paper_markdown(paper, recs, methods))
    (out / "table2.md").write_text(md, encoding="utf-8")

    by_method = {m: [r for r in runs if r["preset"] == m] for m in methods}
    curves = {m: {name: [{int(u): v for u, v in r["curves"][name].items()} for r in rs] for name, *_ in CURVES}
              for m, rs in by_method.items()}
    generated = [m for m, rs in by_method.items() if all(r["algorithm"] in ("DR", "PAIRED", "Minimax") for r in rs)]
    F.complexity_curves(curves, out / "fig4a_training_levels", generated=generated, reps=reps,
                        panels=CURVES, what="Return, shortest path and lava tiles")
    edited = {m: [{int(e): v for e, v in r["buffer_by_edits"].items()} for r in rs]
              for m, rs in by_method.items() if any(r["buffer_by_edits"] for r in rs)}
    F.score_by_edits(edited, out / "fig4b_buffer_by_edits", score=runs[0].get("fitness") or "pvl")
    scores = R.score_matrices(recs, list(SETS))
    marks = {p.method: {} for p in paper}
    for p in paper:
        marks[p.method][p.row] = p.paper
    F.per_maze_bars({m: scores[m] for m in methods}, list(SETS), out / "fig15_test", paper=marks,
                    paper_label="paper's Table 2 mean (5 seeds)", reps=reps)
    return md


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plan", allow_abbrev=False, help="print the study's commands")
    p.add_argument("--seeds", type=seeds, default=seeds("0-4"))
    p.add_argument("--updates", type=int, default=1000)
    p.add_argument("--precision", choices=("fp32", "bf16", "auto"), default="fp32")
    p.add_argument("--store", default="~/lava-study", help="folder of the runs' stores (outside the work tree)")
    p.add_argument("--out", default="docs/lava/runs.json")
    k = sub.add_parser("keep", allow_abbrev=False, help="merge finished runs' compact results into a JSON file")
    k.add_argument("runs", nargs="*", metavar="RUN_ID")
    k.add_argument("--experiment", default=None)
    k.add_argument("--tracking-uri", required=True)
    k.add_argument("--out", required=True, type=Path)
    k.add_argument("--episodes", type=int, default=100)
    k.add_argument("--bin", type=int, default=10)
    t = sub.add_parser("table", allow_abbrev=False, help="Table 2 and the figures from a kept JSON file")
    t.add_argument("kept", type=Path)
    t.add_argument("-o", "--out", required=True, type=Path)
    t.add_argument("--reps", type=int, default=2000)
    args = ap.parse_args(argv)
    if args.cmd == "plan":
        plan(args)
    elif args.cmd == "keep":
        keep(args)
    else:
        print(table(json.loads(args.kept.read_text(encoding="utf-8")), args.out, args.reps))


if __name__ == "__main__":
    main()
