import copy
import importlib
import pickle
import warnings

from deap import creator, tools

from evo_ued import Level
from evo_ued.levels import individual as individual_mod
from evo_ued.levels.individual import LevelIndividual, clone_child, lineage, make_individual


def test_creator_classes():
    assert creator.LevelIndividual is LevelIndividual and issubclass(LevelIndividual, Level)
    assert creator.FitnessRegret.weights == (1.0,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # re-creating a creator class would warn
        importlib.reload(individual_mod)
    assert individual_mod.LevelIndividual is LevelIndividual


def test_make_individual_and_clone_child():
    lv = Level.empty(7)
    root = make_individual(lv, uid=3, born=10)
    assert root == lv and root.walls is not lv.walls
    assert lineage(root) == {"uid": 3, "parent": None, "generation": 0, "born": 10}
    assert not root.fitness.valid
    root.fitness.values = (0.25,)
    child = clone_child(root, uid=4, born=12)
    assert lineage(child) == {"uid": 4, "parent": 3, "generation": 1, "born": 12}
    assert not child.fitness.valid and root.fitness.values == (0.25,)
    child.walls[2, 2] = True
    assert not root.walls[2, 2]
    grandchild = clone_child(child, uid=5, born=13)
    assert grandchild.generation == 2 and grandchild.parent == 4


def test_deepcopy_pickle_and_hall_of_fame():
    a = make_individual(Level.from_text("#####\n#>.L#\n#..G#\n#####\n"), uid=1, born=2)
    a.fitness.values = (0.5,)
    for b in (copy.deepcopy(a), pickle.loads(pickle.dumps(a))):
        assert type(b) is LevelIndividual and b == a and b.fitness.values == (0.5,)
        assert lineage(b) == lineage(a) and b.fitness is not a.fitness
        b.lava[1, 3] = False
        assert a.lava[1, 3]
    hof = tools.HallOfFame(3)
    twin = make_individual(a, uid=9)
    twin.fitness.values = (0.5,)
    hof.update([a, twin])
    assert len(hof) == 1 and hof[0] is not a and hof[0].uid == 1  # deep-copied, duplicate rejected


def test_unpickled_individuals_keep_the_one_class():
    # DEAP alone would re-create creator.LevelIndividual on every load (a fresh class each time).
    a = make_individual(Level.empty(5), uid=7)
    b = pickle.loads(pickle.dumps(a))
    assert type(b) is LevelIndividual and creator.LevelIndividual is LevelIndividual
    assert type(b.fitness) is individual_mod.FitnessRegret and not b.fitness.valid


def test_spawn_worker_round_trip():
    import multiprocessing as mp

    inds = [make_individual(Level.empty(6), uid=i, parent=i - 1 if i else None, generation=i) for i in range(3)]
    with mp.get_context("spawn").Pool(1) as pool:
        back = pool.map(copy.copy, inds)
    assert [lineage(b) for b in back] == [lineage(a) for a in inds]
    assert all(type(b) is LevelIndividual and b == a for a, b in zip(inds, back))
