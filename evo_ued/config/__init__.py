"""The one run configuration: flags, --help, logged params and checkpoints all come from `RunConfig`.

Presets set the paper's Table 6 settings; a TOML file and then command-line flags override them.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Iterable, Literal, get_args, get_type_hints

from evo_ued.common.device import backend_for
from evo_ued.common.device import resolve as resolve_device
from evo_ued.common.files import UserFileError, read_user_file
from evo_ued.common.plugins import split_list
from evo_ued.common.precision import for_student as precision_for
from evo_ued.config import limits
from evo_ued.config.ppo import PPOConfig


class ConfigError(ValueError):
    """A bad configuration value; the message is one line naming the key and what is allowed."""


@dataclass
class RunConfig:
    """An ACCEL / Robust PLR / PLR / DR training run. Defaults are ACCEL with the paper's settings."""

    preset: str = "accel"
    """Algorithm preset: accel, plr-robust, plr, dr, the learned generators paired and minimax, the lava setting's lava-accel (learned editor), lava-accel-random, lava-plr (uniform levels), lava-plr-binomial, lava-dr (binomial), lava-dr-uniform, lava-paired, lava-minimax (the paper's Table 2 columns at Table 6's settings), or jaxued-accel, jaxued-plr, jaxued-dr (JaxUED's maze examples' settings, docs/parity.md); flags override them."""
    updates: int = 20000
    """Budget in student gradient updates (one update = one PPO update of 5 epochs; the paper's 20k)."""
    seed: int = 0
    """Seed of every random stream (levels, editing, sampling, network init)."""
    num_envs: int = 32
    """Parallel environments, i.e. levels per batch."""
    num_steps: int = 256
    """Rollout length per environment (steps)."""
    generator: str = "empty"
    """Level generator for new levels: empty, dr (0-59 random blocks), jaxued (JaxUED's: 25 wall placements with replacement, then agent and goal on free cells), or module:function."""
    operators: str = "add,remove,move_goal"
    """Comma-separated mutation operators the editor draws from (add, remove, add_cell, remove_cell, move_goal, move_agent, add_lava, remove_lava, or module:function); used by --editor random_ops, which giving --operators without --editor selects."""
    editor: str = "paper"
    """Editor: paper (the default: the paper's appendix B.2, num_edits random cells set to wall/floor/goal, goal and agent relocated in the last two steps; docs/editors.md), random_ops (num_edits operators drawn from --operators), original (the original code's random cells set to wall/floor/goal), flip (JaxUED's and minimax's: each edit a no-op, a wall flip or a goal move, 1/3 each) or learned (the paper's learned editor: a policy that picks num_edits (cell, wall/floor/goal) steps under the same rules, lava/floor on lava levels, trained by PPO on the children's scores; Table 6's MiniHack ACCEL)."""
    num_edits: int = 5
    """Edits applied to make one child."""
    edit_levels: bool = True
    """Mutate replayed levels into children after each replay update (ACCEL); off for PLR and DR."""
    parents: str = "easy"
    """Parent choice for editing: easy (the 4 replayed levels with the highest return minus score, tiled; the paper's definition), original (the original code's: the 4 with the lowest return minus L1 value loss), published (every public version of the original code before 2023-09: all children edit env 0's first replay level), batch (every replayed level), or module:function."""
    selection: str = "rank_staleness"
    """Replay selection: rank_staleness (Robust PLR's rank prioritisation mixed with staleness, the default) or module:function (fn(population, k, rng) -> k stored individuals)."""
    fitness: str = "pvl"
    """Fitness (regret estimate): pvl, maxmc, l1, learnability, oracle_regret, or module:function."""
    algorithm: str = "auto"
    """The algorithm that runs the cycles: auto (the population loop of ACCEL, PLR and DR, or with --adversary the learned generator's loop), population, learned_generator, or module:Class (a user algorithm meeting evo_ued/algorithms/contract.py's contract; examples/my_algorithm.py)."""
    algo: dict[str, Any] = field(default_factory=dict)
    """The algorithm's own settings that were set (its Settings dataclass declares them and their defaults): --algo.NAME flags, an [algo] TOML table, algo.NAME params."""
    adversary: Literal["none", "paired", "minimax"] = "none"
    """A learned generator instead of the population loop: paired (an adversary trained on the regret between an antagonist and the student) or minimax (an adversary trained on minus the student's return); none for ACCEL / PLR / DR."""
    adversary_blocks: int = 50
    """Walls a learned generator places at most (after the goal and the agent; 50 on 15x15 as the original)."""
    replay_prob: float = 0.8
    """Replay probability p: once the population is min_fill full, replay with probability min(fill, p); 0 never replays (DR)."""
    replay_schedule: Literal["proportionate", "constant"] = "proportionate"
    """Replay probability once the population is min_fill full: proportionate (min(fill, replay_prob), Robust PLR's and the original code's; the default) or constant (replay_prob, JaxUED's)."""
    replay_refill: Literal["draw", "same"] = "draw"
    """What an env does when an episode ends in a replay rollout: draw (a fresh replay level, as the original code; the default) or same (replay the same level until the rollout ends, as JaxUED)."""
    new_refill: Literal["same", "draw"] = "same"
    """What an env does when an episode ends in a rollout of newly generated levels: same (replay the level until the rollout ends, as the original code; the default) or draw (a fresh generator level, as JaxUED's DR, whose every episode is a new level)."""
    start_direction: Literal["redraw", "keep"] = "redraw"
    """The agent's start direction when a level is loaded to be played: redraw (uniformly at each load, as the original code; the default) or keep (the level's own, as JaxUED replays a level)."""
    train_on_new: bool = False
    """Apply a PPO update on rollouts of newly generated levels (PLR, DR); off for Robust PLR and ACCEL."""
    capacity: int = 4000
    """Population (level buffer) capacity K."""
    min_fill: float = 0.5
    """Fill fraction of the population below which no replay happens (the paper's Table 6 'rho 0.5')."""
    rank_temperature: float = 0.3
    """Rank prioritisation temperature beta: h_i = rank_i^(-1/beta)."""
    staleness_coef: float = 0.3
    """Staleness mix: P = (1 - c) * P_score + c * P_staleness (0.3 as in the original code)."""
    grid_size: int = 15
    """Training grid size, outer wall included."""
    view_size: int = 5
    """Egocentric view size of the student (5 in the paper's code, 7 in the paper's text)."""
    max_steps: int = 250
    """Episode horizon on training levels."""
    observation: Literal["view", "full", "centred"] = "view"
    """Student observation: view (egocentric view_size x view_size, the mazes), full (the whole grid as MiniGrid's FullyObsWrapper) or centred (the whole grid centred on the agent and turned to its heading, the lava setting)."""
    reward: Literal["minigrid", "lava_paper"] = "minigrid"
    """Reward: minigrid (1 - 0.9 t/T at the goal) or lava_paper (+1 at the goal, -0.01 per step; the paper's lava setting)."""
    device: str = "auto"
    """Where the student, its optimizer, PPO, held-out evaluation and the fitness inputs compute: auto (CUDA when torch sees a GPU, else the CPU), cpu, cuda or cuda:N. The environment stays on the CPU; CUDA and CPU results agree statistically, not bit for bit."""
    head_activation: Literal["tanh", "relu"] = "tanh"
    """Activation of the student's 32-unit actor and critic layers: tanh (the paper's code) or relu (JaxUED's)."""
    student_init: Literal["original", "jaxued"] = "original"
    """The student's initialisation: original (the paper's code: Xavier conv, orthogonal LSTM, head gains sqrt 2) or jaxued (flax's defaults as JaxUED's maze network: LeCun-normal conv and LSTM input, orthogonal recurrent per gate, head gains 2)."""
    backend: Literal["auto", "fast", "reference"] = "auto"
    """How the student is computed: auto (fast on the CPU, reference on CUDA), fast (fused acting, a masked LSTM with a hand-written backward, numba kernels; CPU only) or reference (nn.LSTM steps for acting and one cuDNN-style LSTM call over a rollout's episodes for PPO: the device path). Equal to float round-off."""
    precision: Literal["fp32", "bf16", "auto"] = "fp32"
    """Precision of the student's matrix products (LSTM input projection and recurrent products, forward and backward, acting and PPO): fp32, bf16 (operands rounded to bfloat16, float32 accumulation; weights, Adam, the cell state, nonlinearities, losses and scores stay float32; emulated at fp32's speed on a CPU without native bf16) or auto (bf16 where the device multiplies bf16 natively: AVX512_BF16 or AMX, a bf16 CUDA GPU; else fp32). docs/precision.md."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO settings."""
    threads: int = 2
    """Torch CPU threads for the PPO update (set deliberately: 2 cores on a laptop)."""
    act_threads: int = 2
    """Torch CPU threads while acting (rollouts, evaluation); use 1 on a machine busy with other work, where a second thread waits on a descheduled one every step."""
    eval_interval: int = 250
    """Evaluate on held-out mazes every this many updates (0: never during training)."""
    eval_mazes: str = "SixteenRooms,Maze,Labyrinth"
    """Held-out mazes evaluated during training (comma-separated names, or all: the whole suite of the run's setting; for the 14 mazes that is about 20x the default's evaluation time, e.g. 67 s instead of 3 s at 10 episodes for an untrained student, ~10% of a paper-settings run at eval_interval 250)."""
    eval_episodes: int = 10
    """Episodes per held-out maze during training."""
    image_interval: int = 1000
    """Log an image grid of the highest-fitness levels every this many updates, and at a quarter, half and three quarters of the budget and at the end (0: never)."""
    image_count: int = 16
    """Levels in each logged image grid."""
    episode_gifs: Literal["end", "eval", "off"] = "end"
    """Animated GIFs of one episode of the student on each held-out maze of eval_mazes, logged as artifacts episodes/update-<N>/<maze>.gif: end (at the end of the run), eval (at every held-out evaluation as well), off; none when eval_interval is 0."""
    checkpoint_interval: int = 100
    """Write a checkpoint every this many updates (and at a clean stop)."""
    keep_checkpoints: int = 3
    """How many recent checkpoints to keep on disk: N, or all (also 0) to keep every one; archived ones (--archive-every) come on top."""
    archive_every: int = 0
    """Also write a checkpoint at every multiple of this many updates and keep it for good, never rotated away (e.g. 5000 keeps ckpt-5000.pt ... ckpt-20000.pt to compare fixed updates); 0: none."""
    status_every: int = 60
    """Seconds between one-line status reports on stderr when there is no progress bar (output piped, nohup, no terminal size); 0: none."""
    tracking_uri: str | None = None
    """MLflow tracking URI (default: MLFLOW_TRACKING_URI, else the nearest runs/mlflow.db at or above the current folder)."""
    experiment: str | None = None
    """MLflow experiment name (default: evo-ued, one experiment for every preset so that all runs of a study compare at once)."""
    run_name: str | None = None
    """MLflow run name (default: <preset>-s<seed>)."""
    checkpoint_dir: str | None = None
    """Folder for checkpoints, one subfolder per run id (default: beside the tracking store, <store folder>/checkpoints)."""


# RunConfig's keys by what reads them, in --help's order: each a group of `evo-ued run --help`.
SECTIONS: dict[str, tuple[str, ...]] = {
    "the run": ("preset", "updates", "seed", "algorithm"),
    "the population and its replay (evolution/)": (
        "generator", "fitness", "selection", "capacity", "min_fill", "rank_temperature", "staleness_coef",
        "replay_prob", "replay_schedule", "replay_refill", "new_refill", "train_on_new"),
    "editing (operators/)": ("edit_levels", "editor", "operators", "num_edits", "parents"),
    "a learned generator (algorithms/paired.py)": ("adversary", "adversary_blocks"),
    "the environment (envs/)": ("num_envs", "num_steps", "grid_size", "view_size", "max_steps", "observation",
                                "reward", "start_direction"),
    "the student (student/)": ("device", "backend", "precision", "head_activation", "student_init", "threads",
                               "act_threads"),
    "PPO (--ppo.NAME; a [ppo] TOML table)": ("ppo",),
    "held-out evaluation": ("eval_interval", "eval_mazes", "eval_episodes"),
    "tracking, images and checkpoints (tracking/)": (
        "image_interval", "image_count", "episode_gifs", "checkpoint_interval", "keep_checkpoints", "archive_every",
        "status_every", "tracking_uri", "experiment", "run_name", "checkpoint_dir"),
}
"""Every key but ``algo`` (the algorithm's own settings, a group of their own) in exactly one section."""

# Keys that may differ when a run is resumed: budgets, intervals and where things are written.
RESUMABLE_KEYS = frozenset({
    "updates", "eval_interval", "eval_episodes", "image_interval", "image_count", "episode_gifs",
    "checkpoint_interval", "keep_checkpoints", "archive_every", "tracking_uri", "threads", "act_threads", "run_name",
    "checkpoint_dir", "status_every", "device", "backend", "precision",
})
# Not the experiment: an MLflow run cannot move to another one.

# The whole grid as the student's input, centred on the agent and turned to its heading: the absolute
# full grid (observation="full") learns empty rooms only to ~0.6 solved; docs/lava.md has the runs.
_LAVA: dict[str, Any] = dict(grid_size=9, observation="centred", reward="lava_paper", max_steps=100,
                             eval_mazes="LavaEmpty,Lava10Tiles,Lava20Tiles,LavaCrossingS9N1")

_LAVA_BUFFER: dict[str, Any] = dict(capacity=10000, staleness_coef=0.5)

_JAXUED: dict[str, Any] = dict(ppo={"gae_lambda": 0.98, "entropy_coef": 1e-3})

PRESETS: dict[str, dict[str, Any]] = {
    # ACCEL, Table 6: empty-room generator, replay p 0.8, 5 edits, easy parents, PVL.
    "accel": dict(generator="empty", edit_levels=True, replay_prob=0.8, train_on_new=False),
    # Robust PLR (PLR-perp): DR generator, p 0.5, no gradient on new levels, no editing.
    "plr-robust": dict(generator="dr", edit_levels=False, replay_prob=0.5, train_on_new=False),
    # PLR: as Robust PLR but trains on new levels too.
    "plr": dict(generator="dr", edit_levels=False, replay_prob=0.5, train_on_new=True),
    # DR: trains on every generated batch, never replays.
    "dr": dict(generator="dr", edit_levels=False, replay_prob=0.0, train_on_new=True),
    # Learned generators (Dennis et al. 2020, the paper's Table 3 baselines): no population; the original
    # sets the student's entropy bonus to 0 for PAIRED and 0.01 for Minimax.
    "paired": dict(adversary="paired", generator="dr", edit_levels=False, replay_prob=0.0, train_on_new=True),
    "minimax": dict(adversary="minimax", generator="dr", edit_levels=False, replay_prob=0.0, train_on_new=True,
                    ppo={"entropy_coef": 0.01}),
    # The lava setting (section 4.1; Table 6's MiniHack column: buffer 10000, staleness 0.5, ACCEL's
    # replay p 0.9 with batch parents and the learned editor, PLR's p 0.5): a 7x7 room (9x9 with its
    # wall), global view. One preset per column of Table 2, plus ACCEL with a random editor.
    "lava-accel": dict(generator="lava_empty", edit_levels=True, replay_prob=0.9, train_on_new=False,
                       editor="learned", parents="batch", **_LAVA_BUFFER, **_LAVA),
    "lava-accel-random": dict(generator="lava_empty", edit_levels=True, replay_prob=0.9, train_on_new=False,
                              editor="random_ops", operators="add_lava,remove_lava", parents="batch",
                              **_LAVA_BUFFER, **_LAVA),
    "lava-plr": dict(generator="lava_uniform", edit_levels=False, replay_prob=0.5, train_on_new=False,
                     **_LAVA_BUFFER, **_LAVA),
    "lava-plr-binomial": dict(generator="lava_binomial", edit_levels=False, replay_prob=0.5, train_on_new=False,
                              **_LAVA_BUFFER, **_LAVA),
    "lava-dr": dict(generator="lava_binomial", edit_levels=False, replay_prob=0.0, train_on_new=True, **_LAVA),
    "lava-dr-uniform": dict(generator="lava_uniform", edit_levels=False, replay_prob=0.0, train_on_new=True, **_LAVA),
    # The learned generators on lava: the goal, the agent, then up to 20 lava tiles (the Binomial
    # generator's 20 placements); Table 6's student entropy 0 for both.
    "lava-paired": dict(adversary="paired", generator="lava_binomial", edit_levels=False, replay_prob=0.0,
                        train_on_new=True, adversary_blocks=20, **_LAVA),
    "lava-minimax": dict(adversary="minimax", generator="lava_binomial", edit_levels=False, replay_prob=0.0,
                         train_on_new=True, adversary_blocks=20, **_LAVA),
    # JaxUED's maze examples (maze_plr.py, maze_dr.py at their defaults; docs/parity.md): its generator and
    # mutator, MaxMC, every replayed level a parent, each level replayed for the whole rollout, a
    # constant replay probability once the buffer is half full, GAE lambda 0.98, an entropy bonus of 1e-3;
    # its DR draws a fresh level for every episode.
    "jaxued-accel": dict(generator="jaxued", editor="flip", fitness="maxmc", parents="batch", replay_refill="same",
                         replay_schedule="constant", edit_levels=True, replay_prob=0.8, train_on_new=False, **_JAXUED),
    "jaxued-plr": dict(generator="jaxued", fitness="maxmc", replay_refill="same", replay_schedule="constant",
                       edit_levels=False,
                       replay_prob=0.8, train_on_new=False, **_JAXUED),
    "jaxued-dr": dict(generator="jaxued", edit_levels=False, replay_prob=0.0, train_on_new=True, new_refill="draw",
                      **_JAXUED),
}


_OPTIONAL = frozenset(f.name for f in dataclasses.fields(RunConfig) if "None" in str(f.type))


# Keys that are not part of what a run *is*: budgets, intervals, where and how fast it computes (numbers
# equal to round-off), where it is recorded, its seed. Everything else that differs from the preset,
# the plugins and --precision included, makes another variant.
NOT_VARIANT_KEYS = (RESUMABLE_KEYS - {"precision"}) | {"seed", "preset", "experiment"}
VARIANT_MAX = 60


def variant(cfg: RunConfig) -> str:
    """What the run is: its preset plus every setting that differs from the preset's (not budgets,
    locations or the seed), e.g. ``accel+fitness=maxmc``; a long one keeps its first characters and a
    stable hash of all its settings (``accel+editor=learned+num_edits=...~1a2b3c4d``)."""
    import hashlib
    import json

    ch = {k: v for k, v in changes(preset_config(cfg.preset), cfg).items() if k.split(".")[0] not in NOT_VARIANT_KEYS}
    if not ch:
        return cfg.preset
    parts = [cfg.preset, *(f"{k}={v}" for k, v in ch.items())]
    if len("+".join(parts)) <= VARIANT_MAX:
        return "+".join(parts)
    digest = hashlib.sha256(json.dumps(ch, sort_keys=True, default=str).encode()).hexdigest()[:8]
    kept = [parts[0]]
    for part in parts[1:]:  # whole settings only, while they fit beside the hash
        if len("+".join([*kept, part])) + 9 > VARIANT_MAX:
            break
        kept.append(part)
    return f"{'+'.join(kept)}~{digest}"


def block_tile(cfg: RunConfig) -> str:
    """What a level-building policy (the learned editor, the PAIRED / Minimax adversary) places as an
    obstacle in a run of ``cfg``: lava in the lava setting (the centred observation), walls on the maze."""
    return "lava" if cfg.observation == "centred" else "wall"


def field_names(cls: type = RunConfig) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def choices(cls: type) -> dict[str, tuple[str, ...]]:
    """The fields of a config dataclass typed ``Literal[...]`` and their allowed values (the one list
    that validation, --help and the CLI's choices read)."""
    return {name: get_args(t) for name, t in get_type_hints(cls).items()
            if getattr(t, "__origin__", None) is Literal}


# The editor that draws from --operators; naming operators without an editor asks for it.
OPERATORS_EDITOR = "random_ops"


def drawn_operators(cfg: RunConfig) -> list[str]:
    """The operators a run's edits draw from: ``--operators`` when it edits with the editor that draws
    them, none otherwise (every other editor is its own rule)."""
    return split_list(cfg.operators) if cfg.edit_levels and cfg.editor == OPERATORS_EDITOR else []


def apply_overrides(cfg: RunConfig, values: dict[str, Any], source: str) -> RunConfig:
    """Return a copy of ``cfg`` with ``values`` set; unknown keys and wrong types are ConfigError.
    The ``algo`` table's values are kept as given: the algorithm's Settings check them
    (:func:`evo_ued.algorithms.contract.settings`)."""
    changes: dict[str, Any] = {}
    if "operators" in values and "editor" not in values:
        changes["editor"] = OPERATORS_EDITOR
    for key, value in values.items():
        if key not in field_names():
            raise ConfigError(f"{source}: unknown config key '{key}'; allowed: {', '.join(field_names())}")
        if key == "ppo":
            if not isinstance(value, dict):
                raise ConfigError(f"{source}: 'ppo' must be a table of PPO settings")
            unknown = set(value) - set(field_names(PPOConfig))
            if unknown:
                raise ConfigError(f"{source}: unknown config key 'ppo.{sorted(unknown)[0]}'; allowed: "
                                  + ", ".join(f"ppo.{n}" for n in field_names(PPOConfig)))
            value = dataclasses.replace(cfg.ppo, **{k: coerce_value(f"ppo.{k}", getattr(cfg.ppo, k), v, source)
                                                    for k, v in value.items()})
        elif key == "algo":
            if not isinstance(value, Mapping):
                raise ConfigError(f"{source}: 'algo' must be a table of the algorithm's settings")
            value = {**cfg.algo, **value}
        elif value is None and key in _OPTIONAL:
            pass
        else:
            value = coerce_value(key, getattr(cfg, key), value, source)
        changes[key] = value
    return dataclasses.replace(cfg, **changes)


# Counts whose 0 means "every one", also written `all` (`--keep-checkpoints all`).
ALL_KEYS = frozenset({"keep_checkpoints"})


def coerce_value(key: str, current: Any, value: Any, source: str) -> Any:
    """``value`` as the type of ``current`` (the key's default), ConfigError naming ``key`` and ``source``."""
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{key}' must be true or false, got {value!r}")
        return value
    if isinstance(current, int) and not isinstance(current, bool):
        if key in ALL_KEYS and isinstance(value, str) and value.strip().lower() == "all":
            return 0
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{key}' must be an integer, got {value!r}")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: '{key}' must be a number, got {value!r}")
        return float(value)
    if current is None or isinstance(current, str):
        if isinstance(value, (list, tuple)) and key in ("operators", "eval_mazes"):
            value = ",".join(map(str, value))
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{key}' must be a string, got {value!r}")
        return value
    return value


def preset_config(name: str) -> RunConfig:
    """The preset's RunConfig (the paper's Table 6 settings for accel, plr-robust, plr, dr, ...);
    ConfigError naming the presets for an unknown name."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}'; allowed: {', '.join(PRESETS)}")
    return apply_overrides(RunConfig(preset=name), PRESETS[name], f"preset {name}")


MAX_CONFIG_BYTES = 1 << 20  # a config is a few hundred bytes; more is the wrong file


def load_toml(path: str) -> dict[str, Any]:
    """The TOML file ``path`` (a regular file of at most MAX_CONFIG_BYTES); ConfigError naming it."""
    try:
        data = read_user_file(path, "config file", MAX_CONFIG_BYTES)
    except UserFileError as exc:
        raise ConfigError(str(exc)) from None
    try:
        return tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:  # a binary file: tomllib's codec message alone names no file
        raise ConfigError(f"{path}: not valid TOML (not UTF-8 text: byte {exc.start} is {exc.object[exc.start]:#04x})") from None


# Generators whose levels differ only in goal, agent and start direction: i^2 (i^2 - 1) 4 levels on an
# i x i interior. Replay needs min_fill x capacity distinct levels, so a small grid can never start it.
_ROOM_GENERATORS = frozenset({"empty", "lava_empty"})
MAX_SEED = 2**32 - 1  # numpy's SeedSequence takes more, but torch and random agree on this range
MAX_UPDATES = 10_000_000  # 500 times the paper's budget; a larger number is a typo, not a plan
# Sizes that allocate per unit (environments, rollout steps, stored levels, edits, episodes, images,
# threads); any other count or interval stays below 2**31 so numpy and torch index it safely.
MAXIMA = {"updates": MAX_UPDATES, "num_envs": 4096, "num_steps": 100_000, "capacity": 10_000_000,
          "num_edits": 10_000, "eval_episodes": 100_000, "image_count": 1024, "threads": 1024,
          "act_threads": 1024, "keep_checkpoints": 100_000, "ppo.epochs": 1000, "ppo.minibatches": 4096}
MAX_INT = 2**31 - 1


def replay_needs(cfg: RunConfig) -> int:
    """Distinct levels the population must hold before the first replay."""
    return max(1, math.ceil(cfg.min_fill * cfg.capacity - 1e-9))


def validate(cfg: RunConfig) -> RunConfig:
    """Check every value before any work starts; resolves names through the registries.

    The one complete check of a configuration: :func:`evo_ued.experiments.run.run` calls it once, before the
    MLflow run is created. ConfigError (one line naming the key and what is allowed)."""
    from evo_ued.evolution.plugins import plugins_of
    from evo_ued.levels import heldout
    from evo_ued.operators import EDITORS

    if cfg.preset not in PRESETS:
        raise ConfigError(f"unknown preset '{cfg.preset}'; allowed: {', '.join(PRESETS)}")
    check_values(cfg)
    check_reads(cfg)
    if cfg.capacity < cfg.num_envs:
        raise ConfigError(f"'capacity' ({cfg.capacity}) must be >= 'num_envs' ({cfg.num_envs}): the population "
                          "holds at least one batch of levels")
    if cfg.eval_interval > 0 and cfg.eval_episodes < 1:
        raise ConfigError("'eval_episodes' must be >= 1 while 'eval_interval' > 0 (0 turns evaluation off)")
    if cfg.replay_prob == 0 and not cfg.train_on_new:
        raise ConfigError("'replay_prob' 0 with 'train_on_new' off never trains the student; "
                          "use --train-on-new (DR) or a replay_prob > 0")
    try:
        device = resolve_device(cfg.device)
        precision_for(cfg.precision, backend_for(cfg.backend, device), device)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    for key, allowed in choices(RunConfig).items():
        if getattr(cfg, key) not in allowed:
            raise ConfigError(f"unknown {key} '{getattr(cfg, key)}'; allowed: {', '.join(allowed)}")
    if cfg.editor not in EDITORS and cfg.editor != "learned":
        raise ConfigError(f"unknown editor '{cfg.editor}'; allowed: {', '.join(EDITORS.names())}, learned")
    if cfg.editor == "learned" and cfg.edit_levels and cfg.num_edits < 1:
        raise ConfigError(f"'num_edits' must be >= 1 with --editor learned (an episode of edits), got {cfg.num_edits}")
    if cfg.edit_levels and cfg.editor == OPERATORS_EDITOR and not drawn_operators(cfg):
        raise ConfigError("'operators' is empty; give at least one, e.g. add,remove,move_goal")
    plugins_of(cfg)  # every name known, every user plugin importable
    mazes = heldout.eval_mazes(cfg.eval_mazes, cfg.observation)
    if cfg.eval_interval > 0 and not mazes:
        raise ConfigError("'eval_mazes' is empty while 'eval_interval' > 0; give held-out names (e.g. "
                          "SixteenRooms,Maze) or all, or --eval-interval 0 to turn evaluation off")
    for name in mazes:
        heldout.get(name)
    if cfg.num_envs % cfg.ppo.minibatches:
        raise ConfigError(f"'ppo.minibatches' ({cfg.ppo.minibatches}) must divide 'num_envs' ({cfg.num_envs})")
    inner = cfg.grid_size - 2
    if cfg.replay_prob > 0 and cfg.generator in _ROOM_GENERATORS and replay_needs(cfg) > inner**2 * (inner**2 - 1) * 4:
        raise ConfigError(f"replay needs {replay_needs(cfg)} distinct levels (--min-fill {cfg.min_fill} x --capacity "
                          f"{cfg.capacity}) but generator '{cfg.generator}' makes only {inner**2 * (inner**2 - 1) * 4} "
                          f"on a {cfg.grid_size}x{cfg.grid_size} grid; lower --capacity or --min-fill, or raise --grid-size")
    return cfg


def check_values(cfg: RunConfig) -> RunConfig:
    """Every number of ``cfg`` inside its stated range (finite, positive where it must be, the floats'
    ranges in :data:`evo_ued.config.limits.FLOAT_RANGES`, the counts' :data:`MAXIMA`) and a rollout
    that fits this machine's memory. Imports no plugin and nothing heavy: `evo-ued run` calls it at parse
    time, before a checkpoint, a store or a plugin is touched; :func:`validate` calls it again.
    ConfigError, one line."""
    from evo_ued.levels.level import MAX_EPISODE_STEPS, MAX_SIZE

    positive = ("updates", "num_envs", "num_steps", "capacity", "grid_size", "view_size", "max_steps", "threads",
                "act_threads", "image_count", "adversary_blocks")
    for key in positive:
        if getattr(cfg, key) < 1:
            raise ConfigError(f"'{key}' must be >= 1, got {getattr(cfg, key)}")
    # num_edits 0 makes each child a copy of its parent, as the editors allow: an ablation.
    for key in ("eval_interval", "image_interval", "checkpoint_interval", "eval_episodes", "status_every", "num_edits",
                "keep_checkpoints", "archive_every"):
        if getattr(cfg, key) < 0:
            raise ConfigError(f"'{key}' must be >= 0, got {getattr(cfg, key)}")
    if not 0 <= cfg.seed <= MAX_SEED:
        raise ConfigError(f"'seed' must be in [0, {MAX_SEED}], got {cfg.seed}")
    for key in limits.FLOAT_RANGES:
        problem = limits.float_problem(key, getattr(cfg, key))
        if problem:
            raise ConfigError(problem)
    if cfg.view_size % 2 == 0 or cfg.view_size < 3:
        raise ConfigError(f"'view_size' must be odd and >= 3, got {cfg.view_size}")
    # A view larger than the training grid is allowed: the same student is evaluated on held-out mazes
    # up to 101x101, and cells beyond a level read as wall. Past 2 * MAX_SIZE - 1 a view sees all of
    # the largest level from any cell, so more is only cost.
    if cfg.view_size > 2 * MAX_SIZE - 1:
        raise ConfigError(f"'view_size' must be <= {2 * MAX_SIZE - 1} (a view that large sees all of the largest "
                          f"level, {MAX_SIZE}x{MAX_SIZE}, from any cell), got {cfg.view_size}")
    if not 4 <= cfg.grid_size <= MAX_SIZE:
        raise ConfigError(f"'grid_size' must be in [4, {MAX_SIZE}], got {cfg.grid_size}")
    if cfg.max_steps > MAX_EPISODE_STEPS:
        raise ConfigError(f"'max_steps' must be <= {MAX_EPISODE_STEPS}, got {cfg.max_steps}")
    _check_maxima(cfg)  # after the keys with bounds of their own, which say more
    try:
        cfg.ppo.validate()
    except ValueError as exc:
        raise ConfigError(str(exc).replace("'", "'ppo.", 1)) from None
    inner = (cfg.grid_size - 2) ** 2
    if cfg.adversary != "none" and cfg.adversary_blocks > inner:
        raise ConfigError(f"'adversary_blocks' must be <= {inner} (the {cfg.grid_size - 2}x{cfg.grid_size - 2} "
                          f"interior of a {cfg.grid_size}x{cfg.grid_size} grid), got {cfg.adversary_blocks:,}")
    problem = limits.memory_problem(
        limits.rollout_bytes(cfg.num_envs, cfg.num_steps, _observed_cells(cfg)),
        f"a rollout of --num-envs {cfg.num_envs:,} x --num-steps {cfg.num_steps:,} steps and its PPO update",
        "lower --num-envs or --num-steps")
    if problem:
        raise ConfigError(problem)
    return cfg


# What the learned generators' loop never reads: the population, its replay and its editing.
POPULATION_KEYS = ("generator", "editor", "operators", "num_edits", "edit_levels", "parents", "selection", "fitness",
                   "capacity", "min_fill", "rank_temperature", "staleness_coef", "replay_prob", "replay_schedule",
                   "replay_refill", "new_refill", "start_direction", "train_on_new")
EDIT_KEYS = ("editor", "operators", "num_edits", "parents")
REPLAY_KEYS = ("selection", "replay_schedule", "replay_refill", "min_fill", "rank_temperature", "staleness_coef")


def check_reads(cfg: RunConfig, given: Iterable[str] = ()) -> None:
    """ConfigError when ``cfg``'s algorithm would silently ignore part of it: an ``--algorithm`` that
    contradicts ``--adversary`` (``--preset paired --algorithm population`` would train DR under
    PAIRED's name), or a key in ``given`` (what the user set: flags, a config file's keys, the API's
    values) that the chosen algorithm does not read. A user's ``module:Class`` reads what it likes."""
    if cfg.algorithm == "population" and cfg.adversary != "none":
        raise ConfigError(f"--algorithm population ignores --adversary {cfg.adversary} (set by "
                          f"{'preset ' + cfg.preset if PRESETS.get(cfg.preset, {}).get('adversary') == cfg.adversary else 'you'}); "
                          "use --algorithm auto or learned_generator, or --adversary none")
    if cfg.algorithm == "learned_generator" and cfg.adversary == "none":
        raise ConfigError("--algorithm learned_generator needs --adversary paired or minimax")
    if cfg.algorithm not in ("auto", "population", "learned_generator"):
        return
    given = {k.split(".")[0] for k in given}

    def refuse(keys: Iterable[str], why: str) -> None:
        unread = [k for k in keys if k in given]
        if unread:
            one = len(unread) == 1
            flags = ", ".join("--" + k.replace("_", "-") for k in unread)
            raise ConfigError(f"{flags} {'is' if one else 'are'} not read by {why}; remove {'it' if one else 'them'}")

    if cfg.adversary != "none":
        refuse(POPULATION_KEYS, f"the learned generator (--adversary {cfg.adversary}, preset {cfg.preset}), "
                                "which has no population, replay or editing")
        return
    refuse(("adversary_blocks",), f"the population loop (preset {cfg.preset}); only --adversary paired or minimax "
                                  "places blocks")
    if not cfg.edit_levels:
        refuse(EDIT_KEYS, f"preset {cfg.preset} without --edit-levels (it edits no level)")
    elif cfg.editor != OPERATORS_EDITOR:
        refuse(("operators",), f"--editor {cfg.editor} (only --editor {OPERATORS_EDITOR} draws --operators)")
    if cfg.replay_prob == 0:
        refuse(REPLAY_KEYS, f"preset {cfg.preset} with --replay-prob 0 (it never replays)")


def _observed_cells(cfg: RunConfig) -> int:
    if cfg.observation == "view":
        return cfg.view_size ** 2
    side = 2 * cfg.grid_size - 1 if cfg.observation == "centred" else cfg.grid_size
    return side ** 2


def _check_maxima(cfg: RunConfig) -> None:
    values = {**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)},
              **{f"ppo.{f.name}": getattr(cfg.ppo, f.name) for f in dataclasses.fields(cfg.ppo)}}
    for key, value in values.items():
        if isinstance(value, int) and not isinstance(value, bool) and key != "seed":
            top = MAXIMA.get(key, MAX_INT)
            if value > top:
                raise ConfigError(f"'{key}' must be <= {top:,}, got {value:,}")


PLUGIN_KEYS = ("fitness", "generator", "selection", "parents", "algorithm", "operators")
"""The config keys that may name a ``module:function`` plugin (``operators``: a comma-separated list)."""


def plugin_specs(cfg: RunConfig | Mapping[str, Any]) -> list[tuple[str, str]]:
    """(key, spec) of every ``module:function`` plugin a config names, or a run's logged params or tags
    (a mapping with the same keys): importing one runs its code. A built-in name has no ``:``."""
    values = cfg if isinstance(cfg, Mapping) else to_dict(cfg)
    specs: list[tuple[str, str]] = []
    for key in PLUGIN_KEYS:
        value = str(values.get(key) or "")
        specs += [(key, v) for v in (split_list(value) if key == "operators" else [value.strip()])]
    return [(k, v) for k, v in specs if ":" in v]


def to_dict(cfg: RunConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def from_dict(values: dict[str, Any]) -> RunConfig:
    values = dict(values)
    ppo = values.pop("ppo", {})
    return apply_overrides(RunConfig(), {**values, "ppo": ppo}, "checkpoint config")


def changes(a: RunConfig, b: RunConfig) -> dict[str, Any]:
    """Dotted keys whose values differ, with ``b``'s values."""
    da, db = _flatten(to_dict(a)), _flatten(to_dict(b))
    return {k: db.get(k) for k in sorted(set(da) | set(db)) if da.get(k) != db.get(k)}  # algo keys may be one-sided


def diff(a: RunConfig, b: RunConfig) -> list[str]:
    """Dotted keys whose values differ."""
    return list(changes(a, b))


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
