"""How evo-ued's runs look in MLflow's UI: a saved chart layout per experiment and distinct run colours.

MLflow 3's runs page keeps *saved views* as experiment tags ``mlflow.sharedViewState.<id>``: a JSON
envelope ``{name, createdAt, updatedAt, state}`` whose ``state`` is the page's JSON view state
(chart cards, chart sections, table columns); ``?viewStateShareKey=<id>`` opens one, and the
"Views" menu lists them. evo-ued writes one such view, "evo-ued curves", that opens the charts on
the training curves that matter (held-out solved rate and return, student return, the population's
walls and shortest path) and the level images without MLflow's caption of every param. Every other
metric still gets MLflow's own generated charts below. Run colours are MLflow's ``mlflow.runColor``
tag, which the UI reads before its hash-of-the-run-id palette.
"""

from __future__ import annotations

import json
import time
import uuid
from typing import Any

from evo_ued.common.palette import seed_shades

VIEW_ID = "evo-ued-curves"
VIEW_NAME = "evo-ued curves"
VIEW_TAG = f"mlflow.sharedViewState.{VIEW_ID}"
KIND_TAG = "mlflow.experimentKind"
IMAGE_KEY = "levels/top_fitness"
SECTION = "evo-ued curves"

# The curves in the order the charts view shows them, each with the title of its card (MLflow would
# title it by the raw metric key). The x-axis is MLflow's "Step": student gradient updates.
TITLES: dict[str, str] = {
    "eval/mean/solved_rate": "Held-out solved rate (training-time mazes)",
    "eval/mean/return": "Held-out return (training-time mazes)",
    "student/replay_return": "Student return on replayed levels (ACCEL, PLR)",
    "student/new_return": "Student return on new levels (DR trains on these)",
    # The levels the student trains on: replayed (ACCEL, PLR), generated (DR).
    "levels/train/walls": "Walls of the training levels",
    "levels/train/shortest_path": "Shortest path of the training levels (moves)",
}
CURVES: tuple[str, ...] = tuple(TITLES)
# Rates drawn on a fixed [0, 1] axis: MLflow's autorange reads a flat 0 as -1..1 and small rates as 0.
UNIT_RANGE: frozenset[str] = frozenset({"eval/mean/solved_rate"})
IMAGE_TITLE = "Fittest levels (number above each level: its score; click an image for full size)"
# Runs grouped by their algorithm tag: one line per method, the mean over its seeds with a min-max band.
GROUP_BY: dict[str, Any] = {"aggregateFunction": "average", "groupByKeys": [{"mode": "tag", "groupByData": "algorithm"}]}

# Runs table columns, as (kind, name): MLflow's column ids are kind.`name`.
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("attributes", "Duration"), ("tags", "algorithm"), ("tags", "preset"), ("params", "seed"),
    ("params", "updates"), ("metrics", "eval/mean/solved_rate"), ("metrics", "eval/final/mean/solved_rate"),
    ("metrics", "levels/train/walls"), ("metrics", "levels/train/shortest_path"),
)

def run_color(algorithm: str, seed: int) -> str:
    """The run's colour in MLflow's charts (``mlflow.runColor`` tag): its method's colour
    (:mod:`evo_ued.common.palette`), a shade per seed."""
    shades = seed_shades(algorithm)
    return shades[seed % len(shades)]


def _line(key: str, section: str) -> dict[str, Any]:
    # The fields of MLflow 3.18's line chart card (RunsChartsLineCardConfig), all set explicitly. Its
    # `range` is {xMin, xMax, yMin, yMax}; the chart applies a y-range only when both yMin and yMax are set.
    return {
        "uuid": str(uuid.uuid4()), "type": "LINE", "runsCountToCompare": 10, "metricSectionId": section,
        "deleted": False, "isGenerated": False, "displayName": TITLES.get(key, key), "metricKey": key,
        "selectedMetricKeys": [key], "lineSmoothness": 0, "xAxisScaleType": "linear", "scaleType": "linear",
        "range": {"yMin": 0, "yMax": 1} if key in UNIT_RANGE else {},
        "xAxisKey": "step", "selectedXAxisMetricKey": "", "yAxisKey": "metric",
        "yAxisExpressions": [], "ignoreOutliers": False, "useGlobalXaxisKey": True, "useGlobalLineSmoothing": True,
    }


def view_state(image_step: int = 0) -> dict[str, Any]:
    """The runs page state of the saved view: one section of the curves and the level images."""
    section = str(uuid.uuid4())
    charts = [_line(key, section) for key in CURVES]
    charts.append({
        "uuid": str(uuid.uuid4()), "type": "IMAGE", "runsCountToCompare": 10, "metricSectionId": section,
        "deleted": False, "isGenerated": False, "displayName": IMAGE_TITLE,
        "imageKeys": [IMAGE_KEY], "step": int(image_step), "showRunParams": False,
    })
    return {
        "compareRunCharts": charts,
        "compareRunSections": [{"uuid": section, "name": SECTION, "display": True, "isReordered": False,
                                "deleted": False, "isGenerated": False}],
        "isAccordionReordered": True,
        "hideEmptyCharts": True,
        "groupBy": GROUP_BY,
        "useGroupedValuesInCharts": True,  # the charts draw the groups' aggregates, not every run
        "globalLineChartConfig": {"xAxisKey": "step", "lineSmoothness": 0, "selectedXAxisMetricKey": ""},
        "viewMaximized": False,
        "runListHidden": False,
        # The runs table: what ran, and the latest held-out solved rate and population walls.
        "selectedColumns": [f"{kind}.`{name}`" for kind, name in TABLE_COLUMNS],
    }


def saved_view_tag(image_step: int = 0, now_ms: int | None = None) -> str:
    """The experiment tag value of the saved view (MLflow's envelope around the JSON state)."""
    now = int(time.time() * 1000) if now_ms is None else now_ms
    return json.dumps({"name": VIEW_NAME, "createdAt": now, "updatedAt": now,
                       "state": json.dumps(view_state(image_step))})


def ensure_saved_view(client: Any, experiment_id: str, image_step: int = 0) -> bool:
    """Write the saved view (and the experiment kind) into the experiment unless there (a user's edits are kept).

    False when the store refused: the layout is a convenience, never a reason to stop a run.
    """
    try:
        exp = client.get_experiment(experiment_id)
        if VIEW_TAG not in exp.tags:
            client.set_experiment_tag(experiment_id, VIEW_TAG, saved_view_tag(image_step))
        if KIND_TAG not in exp.tags:
            # MLflow 3 opens an experiment of unknown kind in its GenAI layout; these are training runs.
            client.set_experiment_tag(experiment_id, KIND_TAG, "custom_model_development")
    except Exception:  # noqa: BLE001 - any store error: the run goes on without the view
        return False
    return True
