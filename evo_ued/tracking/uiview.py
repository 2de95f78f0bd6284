"""How evo-ued's runs look in MLflow's UI: a saved chart layout per experiment and distinct run colours.

MLflow 3's runs page keeps *saved views* as experiment tags ``mlflow.sharedViewState.<id>``: a JSON
envelope ``{name, createdAt, updatedAt, state}`` whose ``state`` is the page's JSON view state
(chart cards, chart sections, table columns); ``?viewStateShareKey=<id>`` opens one, and the
"Views" menu lists them. evo-ued writes two. "evo-ued curves" opens the charts on the training
curves that matter (held-out solved rate and return, student return, the training levels' walls and
shortest path), the runs grouped by variant; every other metric still gets MLflow's own generated
charts below. Run colours are MLflow's ``mlflow.runColor``
tag, which the UI reads before its hash-of-the-run-id palette.

MLflow 3.18 draws no images while the runs are grouped, so the level images have a view of their own,
"evo-ued levels", with the runs ungrouped and without MLflow's caption of every param.
"""

from __future__ import annotations

import json
import time
import uuid
from typing import Any, Callable

from evo_ued.common.palette import seed_shades

VIEW_ID = "evo-ued-curves"
VIEW_NAME = "evo-ued curves"
VIEW_TAG = f"mlflow.sharedViewState.{VIEW_ID}"
LEVELS_VIEW_ID = "evo-ued-levels"
LEVELS_VIEW_NAME = "evo-ued levels"
LEVELS_VIEW_TAG = f"mlflow.sharedViewState.{LEVELS_VIEW_ID}"
KIND_TAG = "mlflow.experimentKind"
IMAGE_KEY = "levels/top_fitness"
SECTION = "evo-ued curves"
LEVELS_SECTION = "evo-ued levels"

# The curves in the order the charts view shows them, each with the title of its card (MLflow would
# title it by the raw metric key; the legend still names the key). A card shows about 30 characters
# of its title. The x-axis is MLflow's "Step": student gradient updates.
TITLES: dict[str, str] = {
    "eval/mean/solved_rate": "Held-out solved rate",
    "eval/mean/return": "Held-out return",
    "student/replay_return": "Return, replayed levels",  # ACCEL and PLR train on these
    "student/new_return": "Return, new levels",  # DR trains on these
    # The levels the student trains on: replayed (ACCEL, PLR), generated (DR).
    "levels/train/walls": "Training levels: walls",
    "levels/train/shortest_path": "Training levels: path (moves)",
}
CURVES: tuple[str, ...] = tuple(TITLES)
# Drawn on a fixed [0, 1] axis: MLflow's autorange reads a flat 0 as -1..1 and small rates as 0. A
# maze's return is 1 - 0.9 t / T when solved and 0 otherwise, so returns lie in [0, 1] too. The
# top is 1.05 so that a curve at 1 shows below the chart's toolbar.
UNIT_RANGE: frozenset[str] = frozenset({"eval/mean/solved_rate", "eval/mean/return", "student/replay_return",
                                        "student/new_return"})
IMAGE_TITLE = "Fittest levels (number above each level: its score; click an image for full size)"
# Runs grouped by their variant tag (evo_ued.config.variant: the preset and what differs from it): one
# line per variant, the mean over its seeds with a min-max band; two fitness functions never share one.
GROUP_BY: dict[str, Any] = {"aggregateFunction": "average", "groupByKeys": [{"mode": "tag", "groupByData": "variant"}]}

# Runs table columns, as (kind, name): MLflow's column ids are kind.`name`.
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("attributes", "Duration"), ("tags", "variant"), ("tags", "algorithm"), ("params", "seed"),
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
        "range": {"yMin": 0, "yMax": 1.05} if key in UNIT_RANGE else {},
        "xAxisKey": "step", "selectedXAxisMetricKey": "", "yAxisKey": "metric",
        "yAxisExpressions": [], "ignoreOutliers": False, "useGlobalXaxisKey": True, "useGlobalLineSmoothing": True,
        # MLflow 3.18's runs page titles a one-metric line chart by its key and ignores displayName
        # (useMetricDisplayName false), except on a card with this field, which it otherwise reads only
        # to filter system metrics by node; a type other than "node"/"gpu" keeps the system-metric
        # charts from mistaking the card for one of theirs.
        "nodeLevelSystemMetricConfiguration": {"metric": key, "type": "evo-ued"},
    }


def _images(section: str, image_step: int) -> dict[str, Any]:
    return {
        "uuid": str(uuid.uuid4()), "type": "IMAGE", "runsCountToCompare": 10, "metricSectionId": section,
        "deleted": False, "isGenerated": False, "displayName": IMAGE_TITLE,
        "imageKeys": [IMAGE_KEY], "step": int(image_step), "showRunParams": False,
    }


def _state(name: str, charts_of: Callable[[str], list[dict[str, Any]]], grouped: bool,
           layout: dict[str, int] | None = None) -> dict[str, Any]:
    section = str(uuid.uuid4())
    return {
        "compareRunCharts": charts_of(section),
        "compareRunSections": [{"uuid": section, "name": name, "display": True, "isReordered": False,
                                "deleted": False, "isGenerated": False, **(layout or {})}],
        "isAccordionReordered": True,
        "hideEmptyCharts": True,
        "groupBy": GROUP_BY if grouped else None,
        "useGroupedValuesInCharts": True,  # grouped, the charts draw the groups' aggregates, not every run
        "globalLineChartConfig": {"xAxisKey": "step", "lineSmoothness": 0, "selectedXAxisMetricKey": ""},
        "viewMaximized": False,
        "runListHidden": False,
        # The runs table: what ran, and the latest held-out solved rate and training levels.
        "selectedColumns": [f"{kind}.`{name}`" for kind, name in TABLE_COLUMNS],
    }


def view_state() -> dict[str, Any]:
    """The runs page state of the "evo-ued curves" view: the curves with the runs grouped by variant
    (the level images are in the levels view: MLflow draws none while runs are grouped)."""
    return _state(SECTION, lambda s: [_line(key, s) for key in CURVES], grouped=True)


def levels_view_state(image_step: int = 0) -> dict[str, Any]:
    """The runs page state of the "evo-ued levels" view: each run's fittest levels, runs ungrouped."""
    # One card across the section (MLflow's section `columns`, default 3) and tall enough for a run's grid.
    return _state(LEVELS_SECTION, lambda s: [_images(s, image_step)], grouped=False,
                  layout={"columns": 1, "cardHeight": 720})


def saved_view_tag(image_step: int = 0, now_ms: int | None = None, levels: bool = False) -> str:
    """The experiment tag value of a saved view (MLflow's envelope around the JSON state): the curves
    view, or with ``levels`` the levels view."""
    now = int(time.time() * 1000) if now_ms is None else now_ms
    name, state = (LEVELS_VIEW_NAME, levels_view_state(image_step)) if levels else (VIEW_NAME, view_state())
    return json.dumps({"name": name, "createdAt": now, "updatedAt": now, "state": json.dumps(state)})


def ensure_saved_view(client: Any, experiment_id: str, image_step: int = 0) -> bool:
    """Write the saved view (and the experiment kind) into the experiment unless there (a user's edits are kept).

    False when the store refused: the layout is a convenience, never a reason to stop a run.
    """
    try:
        exp = client.get_experiment(experiment_id)
        for tag, levels in ((VIEW_TAG, False), (LEVELS_VIEW_TAG, True)):
            if tag not in exp.tags:
                client.set_experiment_tag(experiment_id, tag, saved_view_tag(image_step, levels=levels))
        if KIND_TAG not in exp.tags:
            # MLflow 3 opens an experiment of unknown kind in its GenAI layout; these are training runs.
            client.set_experiment_tag(experiment_id, KIND_TAG, "custom_model_development")
    except Exception:  # noqa: BLE001 - any store error: the run goes on without the view
        return False
    return True
