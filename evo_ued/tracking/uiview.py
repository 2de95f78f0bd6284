"""How evo-ued's runs look in MLflow's UI: a saved chart layout per experiment and distinct run colours.

MLflow 3's runs page keeps *saved views* as experiment tags ``mlflow.sharedViewState.<id>``: a JSON
envelope ``{name, createdAt, updatedAt, state}`` whose ``state`` is the page's JSON view state
(chart cards, chart sections, table columns); ``?viewStateShareKey=<id>`` opens one, and the
"Views" menu lists them. evo-ued writes two. "evo-ued curves" opens the charts on the training
curves that matter (held-out solved rate and return, student return, the training levels' walls and
shortest path), the runs table grouped by variant with the columns that compare them; every other
metric still gets MLflow's own generated charts below.

Colours. MLflow 3.18 colours a group by a hash of its id (``tag.variant.<value>``) into its 29-colour
palette, so two groups can share a colour (ACCEL and PLR-robust did), and only the user's browser
can override it. A run's colour, though, is its ``mlflow.runColor`` tag, which the UI reads before
its own palette. So the charts draw every run (``useGroupedValuesInCharts`` off) in its variant's
colour, a shade per seed, and :func:`variant_colour` gives each variant of an experiment its own
colour: the first variant of a method its method's (:mod:`evo_ued.common.palette`), any other the
first spare colour that no other variant of the experiment has.

MLflow's runs page shows the first 10 runs in its charts unless told otherwise (``runsHiddenMode``)
and an image card compares ``runsCountToCompare`` runs: both views show every run
(:data:`MAX_RUNS`).

MLflow 3.18 draws no images while the runs are grouped, so the level images have a view of their own,
"evo-ued levels", with the runs ungrouped and without MLflow's caption of every param.
"""

from __future__ import annotations

import json
import time
import uuid
from typing import Any, Callable

from evo_ued.common.palette import METHOD_COLOURS, shades_of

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
# group per variant in the runs table; two fitness functions never share one.
GROUP_BY: dict[str, Any] = {"aggregateFunction": "average", "groupByKeys": [{"mode": "tag", "groupByData": "variant"}]}

# Runs table columns, as (kind, name): MLflow's column ids are kind.`name`.
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("tags", "variant"), ("params", "seed"), ("metrics", "perf/updates"), ("params", "updates"),
    ("metrics", "eval/mean/solved_rate"),
    ("metrics", "eval/final/mean/solved_rate"), ("tags", "algorithm"), ("attributes", "Duration"),
    ("metrics", "levels/train/walls"), ("metrics", "levels/train/shortest_path"),
)
# Every run of an experiment in the charts and the image card (MLflow's default: the first 10).
MAX_RUNS = 500
RUNS_SHOWN = "SHOW_ALL"  # MLflow's RUNS_VISIBILITY_MODE.SHOWALL; its default is FIRST_10_RUNS

# The colours a variant may get: the methods' colours (the first variant of a method takes its own),
# then spare colours that stand apart from them and from each other on white, handed out in order.
SPARE_COLOURS: tuple[str, ...] = ("#000000", "#882255", "#44AA99", "#999933", "#332288", "#AA4499",
                                  "#117733", "#88CCEE", "#DDCC77", "#661100")
VARIANT_COLOURS: tuple[str, ...] = (*dict.fromkeys(METHOD_COLOURS.values()), *SPARE_COLOURS)


def variant_colour(variant: str, algorithm: str, taken: dict[str, str]) -> str:
    """The base colour of ``variant`` (a run of ``algorithm``) in an experiment whose other variants
    have the colours ``taken`` (variant -> base colour): the one it already has; else its method's
    colour while no other variant has it (the first variant of each method, usually the preset itself);
    else the first of the spare colours, then of the methods' colours, that no variant has."""
    if variant in taken:
        return taken[variant]
    used = set(taken.values())
    own = METHOD_COLOURS.get(algorithm)
    if own is not None and own not in used:
        return own
    order = (*SPARE_COLOURS, *dict.fromkeys(METHOD_COLOURS.values()))
    for colour in order:
        if colour not in used:
            return colour
    return order[len(taken) % len(order)]  # more variants than colours: they repeat, in order


def run_color(base: str, seed: int) -> str:
    """The run's colour in MLflow's charts (``mlflow.runColor`` tag): a shade of its variant's colour
    per seed (the colour itself, lighter, darker)."""
    shades = shades_of(base)
    return shades[seed % len(shades)]


def base_colour(run_colour: str) -> str | None:
    """The variant colour whose seed shade ``run_colour`` is (None for a colour evo-ued did not give)."""
    for base in VARIANT_COLOURS:
        if run_colour.lower() in {c.lower() for c in shades_of(base)}:
            return base
    return None


def experiment_colours(client: Any, experiment_id: str, skip_run: str = "") -> dict[str, str]:
    """variant -> base colour of the experiment's runs (but ``skip_run``), read from their tags; {} when
    the store cannot say (a colour is a convenience, never a reason to stop a run)."""
    out: dict[str, str] = {}
    try:
        runs = client.search_runs([experiment_id], max_results=MAX_RUNS * 10)
    except Exception:  # noqa: BLE001 - any store error: colours as if the experiment were empty
        return out
    for r in runs:
        tags = r.data.tags
        base = base_colour(tags.get("mlflow.runColor", ""))
        if r.info.run_id != skip_run and "variant" in tags and base is not None:
            out.setdefault(tags["variant"], base)
    return out


def _line(key: str, section: str) -> dict[str, Any]:
    # The fields of MLflow 3.18's line chart card (RunsChartsLineCardConfig), all set explicitly. Its
    # `range` is {xMin, xMax, yMin, yMax}; the chart applies a y-range only when both yMin and yMax are set.
    return {
        "uuid": str(uuid.uuid4()), "type": "LINE", "runsCountToCompare": MAX_RUNS, "metricSectionId": section,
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
        "uuid": str(uuid.uuid4()), "type": "IMAGE", "runsCountToCompare": MAX_RUNS, "metricSectionId": section,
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
        # The charts draw every run in its own colour (a group's colour is MLflow's hash, which may clash).
        "useGroupedValuesInCharts": False,
        "runsHiddenMode": RUNS_SHOWN,
        "globalLineChartConfig": {"xAxisKey": "step", "lineSmoothness": 0, "selectedXAxisMetricKey": ""},
        "viewMaximized": False,
        "runListHidden": False,
        # The runs table: which variant and seed, how far it got, the latest held-out solved rate.
        "selectedColumns": [f"{kind}.`{name}`" for kind, name in TABLE_COLUMNS],
    }


def view_state() -> dict[str, Any]:
    """The runs page state of the "evo-ued curves" view: the curves of every run, the table grouped by
    variant (the level images are in the levels view: MLflow draws none while runs are grouped)."""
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


def _ours_unedited(value: str, name: str) -> bool:
    """Whether a saved view's tag value is one evo-ued wrote and nobody has saved since (MLflow moves
    ``updatedAt`` when a user saves the view): such a view may be replaced by a newer layout."""
    try:
        envelope = json.loads(value)
        return envelope.get("name") == name and envelope.get("createdAt") == envelope.get("updatedAt")
    except (ValueError, AttributeError):
        return False


def _same_layout(value: str, levels: bool, image_step: int) -> bool:
    """Whether a saved view holds this version's layout (the cards' uuids and the image card's step
    aside: the step is the first run's budget, and runs of other budgets must not rewrite it)."""
    def strip(state: dict[str, Any]) -> dict[str, Any]:
        cards = [{k: v for k, v in c.items() if k not in ("uuid", "metricSectionId", "step")}
                 for c in state["compareRunCharts"]]
        sections = [{k: v for k, v in c.items() if k != "uuid"} for c in state["compareRunSections"]]
        return {**state, "compareRunCharts": cards, "compareRunSections": sections}

    try:
        have = json.loads(json.loads(value)["state"])
        want = levels_view_state(image_step) if levels else view_state()
        return strip(have) == strip(want)
    except (ValueError, KeyError, TypeError):
        return False


def ensure_saved_view(client: Any, experiment_id: str, image_step: int = 0) -> bool:
    """Write the saved views (and the experiment kind) into the experiment unless there. A user's edits
    are kept; a view an older evo-ued wrote and nobody saved since gets this version's layout.

    False when the store refused: the layout is a convenience, never a reason to stop a run.
    """
    try:
        exp = client.get_experiment(experiment_id)
        for tag, levels, name in ((VIEW_TAG, False, VIEW_NAME), (LEVELS_VIEW_TAG, True, LEVELS_VIEW_NAME)):
            have = exp.tags.get(tag)
            if have is None or (_ours_unedited(have, name) and not _same_layout(have, levels, image_step)):
                client.set_experiment_tag(experiment_id, tag, saved_view_tag(image_step, levels=levels))
        if KIND_TAG not in exp.tags:
            # MLflow 3 opens an experiment of unknown kind in its GenAI layout; these are training runs.
            client.set_experiment_tag(experiment_id, KIND_TAG, "custom_model_development")
    except Exception:  # noqa: BLE001 - any store error: the run goes on without the view
        return False
    return True


def comparison_url(base: str, experiment_id: str, levels: bool = False) -> str:
    """The link that opens an experiment's saved view (the curves, or with ``levels`` the level
    images) in MLflow's model-training layout; ``base`` is the UI's http://host:port."""
    view = LEVELS_VIEW_ID if levels else VIEW_ID
    # workflowType: MLflow 3.18 opens every experiment in the GenAI layout unless the browser was
    # switched to "Model training"; the link's parameter switches it for this page.
    return (f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs?workflowType=machine_learning"
            f"&viewStateShareKey={view}&compareRunsMode=CHART")
