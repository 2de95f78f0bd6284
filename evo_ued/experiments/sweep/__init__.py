"""`evo-ued sweep`: a presets x grid settings x seeds product of training runs, each a Ray task, each an
MLflow child run of the sweep's parent run, named and tagged by its variant (:func:`evo_ued.config.variant`).

One job per module:
- :mod:`.spec`: the cells and each cell's RunConfig (presets, seeds, the stored spec's shape);
- :mod:`.grid`: ``--grid KEY=V1,V2`` and ``--grid-file``, each value parsed by its `evo-ued run` flag;
- :mod:`.store`: the MLflow bookkeeping (parent run, child runs, the tags that tie a child to its cell);
- :mod:`.roots`: where a resumed sweep may write;
- :mod:`.ray_cluster`: the cluster or the private loopback-only local Ray, and a task's resources;
- :mod:`.task`: one cell as an idempotent Ray task under its file lock;
- :mod:`.driver`: submitting and following the cells;
- :mod:`.cli`: the command line.
"""

from evo_ued.experiments.sweep.cli import main
from evo_ued.experiments.sweep.ray_cluster import check_address, check_fits, start_ray, task_options
from evo_ued.experiments.sweep.spec import MAX_CELLS, Cell, SweepError, SweepSpec, cell_config, cell_configs, \
    parse_presets, parse_seeds
from evo_ued.experiments.sweep.store import SPEC_TAG, SWEEP_TAG, children, create_parent, load_sweep, \
    machine_description, poll_children

__all__ = ["MAX_CELLS", "SPEC_TAG", "SWEEP_TAG", "Cell", "SweepError", "SweepSpec", "cell_config", "cell_configs",
           "check_address", "check_fits", "children", "create_parent", "load_sweep", "machine_description", "main",
           "parse_presets", "parse_seeds", "poll_children", "start_ray", "task_options"]
