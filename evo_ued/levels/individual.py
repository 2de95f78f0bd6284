"""DEAP framing of a level: ``creator.LevelIndividual`` (a :class:`Level` with a regret fitness) and lineage.

The DEAP classes are created here, once, and nowhere else. Lineage attributes on every individual:
``uid`` (stable int id), ``parent`` (the parent's uid, None for a generator level), ``generation``
(edits since the generator made the root: 0 for generator levels, parent's + 1 for a child) and
``born`` (the student update count when it was created).
"""

from __future__ import annotations

from deap import base, creator

from evo_ued.levels.level import Level


def _reduce(self):
    # DEAP pickles creator classes by value and re-creates them (overwriting ``creator.<name>``) on
    # every load, so unpickled individuals would each get a fresh class and fail isinstance checks.
    # Instances pickle through this module instead: they come back as the one LevelIndividual.
    state = {k: v for k, v in self.__dict__.items() if k != "fitness"}
    return (_rebuild, (state, self.fitness.values if self.fitness.valid else None))


def _rebuild(state: dict, values: tuple | None) -> "LevelIndividual":
    ind = LevelIndividual.__new__(LevelIndividual)
    ind.__dict__.update(state)
    ind.fitness = FitnessRegret()
    if values is not None:
        ind.fitness.values = values
    return ind


# Guarded: re-creating a creator class warns and would orphan instances of the old class.
if not hasattr(creator, "FitnessRegret"):
    creator.create("FitnessRegret", base.Fitness, weights=(1.0,))
if not hasattr(creator, "LevelIndividual"):
    creator.create("LevelIndividual", Level, fitness=creator.FitnessRegret, __reduce__=_reduce)

FitnessRegret = creator.FitnessRegret
LevelIndividual = creator.LevelIndividual

LINEAGE_FIELDS = ("uid", "parent", "generation", "born")


def make_individual(level: Level, uid: int, parent: int | None = None, generation: int = 0,
                    born: int = 0) -> "LevelIndividual":
    """A new individual with ``level``'s content (arrays copied), an invalid fitness and the given lineage."""
    if generation < 0:
        raise ValueError(f"generation must be >= 0, got {generation}")
    ind = LevelIndividual(level.walls, level.goal, level.agent, level.agent_dir, level.lava, level.meta)
    ind.uid = int(uid)
    ind.parent = None if parent is None else int(parent)
    ind.generation = int(generation)
    ind.born = int(born)
    return ind


def set_fitness(individual: Level, score: float) -> None:
    """The one writer of an individual's fitness from its score (the loop's evaluation, the population's
    curation and re-scoring all go through here)."""
    individual.fitness.values = (float(score),)


def clone_child(parent: "LevelIndividual", uid: int, born: int) -> "LevelIndividual":
    """An independent copy of ``parent`` to be edited: fitness invalidated, lineage pointing at ``parent``."""
    child = parent.copy()
    if child.fitness.valid:
        del child.fitness.values
    child.uid = int(uid)
    child.parent = int(parent.uid)
    child.generation = int(parent.generation) + 1
    child.born = int(born)
    return child


def lineage(individual: Level) -> dict:
    """The lineage attributes as a plain dict (for logs and checkpoints)."""
    return {k: getattr(individual, k, None) for k in LINEAGE_FIELDS}
