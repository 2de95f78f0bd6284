"""The trust model (docs/trust.md): no plugin named in stored data is imported by any
command without --trust-plugins (the API: trust_plugins=True), and no path read from stored data
leaves its folder. Each entry point is tried with a crafted checkpoint or store naming a module whose
import leaves a marker file."""

import sys

import pytest
from conftest import cli_error

# Importing it touches a file beside it; as an algorithm it names itself, as a fitness it scores 0.
EVIL = """from pathlib import Path
Path(__file__).with_name('imported').touch()
def x(rollout, ctx):
    return 0
class Algo:
    @classmethod
    def display_name(cls, cfg):
        return 'Evil'
"""
MOD = "rel35evil"


TINY = "name: tiny\nmax_steps: 3\n####\n#A.#\n#.G#\n####\n"  # a 3-step episode: evaluation in milliseconds


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    """One store (made and migrated once: seconds) and one student's weights for every checkpoint."""
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms.learner import make_student
    from evo_ued.config import apply_overrides, preset_config

    root = tmp_path_factory.mktemp("trust")
    store = f"sqlite:///{root}/store.db"
    MlflowClient(store).search_experiments()
    cfg = apply_overrides(preset_config("accel"), {"grid_size": 7, "num_envs": 4, "capacity": 8,
                                                   "experiment": "evo-ued"}, "test")
    return root, store, cfg, make_student(cfg).state_dict()


@pytest.fixture
def crafted(shared, tmp_path, monkeypatch):
    """(this test's folder, with the marker module on sys.path, the store's folder, the store, its
    client, a maker of tiny real checkpoints)."""
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms import checkpoint as ckpt
    from evo_ued.config import apply_overrides, to_dict

    store_root, store, cfg, weights = shared
    (tmp_path / f"{MOD}.py").write_text(EVIL)
    (tmp_path / "tiny.txt").write_text(TINY)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)

    def checkpoint(folder, run_id="", **values):
        """A checkpoint of the shared student, its config with ``values``; its path."""
        state = {"config": to_dict(apply_overrides(cfg, values, "test")), "run_id": run_id,
                 "loop": {"student": weights, "counters": {"updates": 1}}}
        ckpt.save(state, folder / "ckpt-1.pt")
        return folder / "ckpt-1.pt"

    yield tmp_path, store_root, store, MlflowClient(store), checkpoint
    sys.modules.pop(MOD, None)


def _refused(args, capsys, fragment):
    code, lines, err = cli_error(args, capsys)
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert fragment in lines[0], lines[0]
    return lines[0]


def _ran(args, capsys):
    from evo_ued.cli import main

    code = main(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


EVAL = ["--mazes", "tiny.txt", "--episodes", "1", "--no-log"]


def test_eval_of_a_checkpoint_file_imports_its_plugin_only_when_trusted(crafted, capsys):
    root, _, _, _, checkpoint = crafted
    path = checkpoint(root / "c", algorithm=f"{MOD}:Algo")
    line = _refused(["eval", str(path), *EVAL], capsys, "a checkpoint is not trusted to import code: pass --trust-plugins")
    assert f"algorithm='{MOD}:Algo'" in line and str(path) in line
    assert not (root / "imported").exists()
    code, out, err = _ran(["eval", str(path), *EVAL, "--trust-plugins"], capsys)
    assert code == 0, err
    assert (root / "imported").exists() and out.startswith("Evil run ")  # the method's name is the plugin's own


def test_eval_show_and_report_by_run_id_refuse_the_stored_config_and_checkpoint_dir(crafted, capsys):
    root, store_root, store, client, checkpoint = crafted
    ckpts = store_root / "checkpoints"  # the store's checkpoint folder
    exp = client.create_experiment("by-id")
    inside = client.create_run(exp).info.run_id  # its checkpoint_dir is the store's checkpoint folder
    checkpoint(ckpts / inside, inside, fitness=f"{MOD}:x")
    client.log_param(inside, "checkpoint_dir", str(ckpts))
    for args in (["eval", inside, *EVAL], ["show", "tiny.txt", "--run", inside]):
        _refused([*args, "--tracking-uri", store], capsys, f"checkpoint {ckpts / inside / 'ckpt-1.pt'}'s config names "
                 f"the plugin fitness='{MOD}:x'; a checkpoint is not trusted to import code: pass --trust-plugins")
    # report reads the run's params first: they name the plugin too, as a run of it logs them.
    client.log_param(inside, "fitness", f"{MOD}:x")
    _refused(["report", inside, "-o", str(root / "out"), "--tracking-uri", store], capsys,
             f"run {inside}'s params names the plugin fitness='{MOD}:x'; a store is not trusted to import code")
    assert not (root / "out").exists() and not (root / "imported").exists()
    from evo_ued.experiments import report as R  # trusted, report's check passes (and imports nothing itself)

    R.check_sources(client, store, [R.record(client, client.get_run(inside))], ["tiny.txt"], trusted=True)

    elsewhere = root / "elsewhere"  # a checkpoint_dir the store names outside its checkpoint folder
    outside = client.create_run(exp).info.run_id
    checkpoint(elsewhere / outside, outside)
    client.log_param(outside, "checkpoint_dir", str(elsewhere))
    for args in (["eval", outside, *EVAL], ["show", "tiny.txt", "--run", outside],
                 ["report", outside, "-o", str(root / "out"), "--mazes", "tiny.txt"]):
        _refused([*args, "--tracking-uri", store], capsys,
                 f"run {outside}'s stored checkpoint_dir '{elsewhere}' is outside the store's checkpoint folder {ckpts}")
    assert not (root / "out").exists()
    # The user names the folder: it is read.
    code, out, err = _ran(["eval", outside, *EVAL, "--tracking-uri", store, "--checkpoint-dir", str(elsewhere)], capsys)
    assert code == 0, err
    assert f"run {outside} ({elsewhere / outside / 'ckpt-1.pt'}" in out


def test_show_run_plays_a_trusted_checkpoint(crafted, capsys):
    root, _, _, _, checkpoint = crafted
    path = checkpoint(root / "c", "../../up", fitness=f"{MOD}:x")  # a run id that is a path, too
    gif = root / "tiny-.._.._up.gif"  # the default name: the stored run id's first 8 characters, made safe
    _refused(["show", "tiny.txt", "--run", str(path)], capsys, "pass --trust-plugins")
    assert not gif.exists()
    code, _, err = cli_error(["show", "tiny.txt", "--run", str(path), "--trust-plugins"], capsys)
    assert code == 0 and gif.stat().st_size > 0, err
    assert not (root / "imported").exists()  # trusted, and still nothing needed the fitness


def test_run_resume_imports_a_stored_plugin_only_when_trusted(crafted, capsys):
    root, _, store, _, checkpoint = crafted
    path = checkpoint(root / "c", fitness=f"{MOD}:missing")
    args = ["run", "--resume", str(path), "--eval-interval", "0", "--tracking-uri", store]
    _refused(args, capsys, f"give --fitness {MOD}:missing on the command line (or --trust-plugins)")
    assert not (root / "imported").exists()
    # Trusted: the dry run imports it, and finds no such function (an error right after the import).
    _refused([*args, "--trust-plugins"], capsys, f"module '{MOD}' has no attribute 'missing'")
    assert (root / "imported").exists()


def test_run_resume_writes_where_the_checkpoint_was_read_or_where_the_user_says(crafted, capsys):
    root, _, store, _, checkpoint = crafted
    run_id = "d" * 32
    victim = root / "victim"  # the folder a crafted checkpoint names for the resumed run's writes
    path = checkpoint(root / "c", run_id, checkpoint_dir=str(victim), num_steps=16, max_steps=20)
    args = ["run", "--resume", str(path), "--eval-interval", "0", "--tracking-uri", store]
    _refused(args, capsys, f"the checkpoint's config names checkpoint_dir '{victim}', not the folder it was read from "
                           f"({root}); a resumed run writes only where you say: give --checkpoint-dir {root}")
    # Named by the user, or the folder it was read from: the resumed run writes there.
    from evo_ued.experiments.run_args import parse_run_args

    other = root / "mine"
    cfg, _, _ = parse_run_args([*args[1:], "--checkpoint-dir", str(other)])
    assert cfg.checkpoint_dir == str(other)
    (victim / run_id).mkdir(parents=True)
    cfg, resume, _ = parse_run_args([args[1], str(path.rename(victim / run_id / "ckpt-1.pt")), *args[3:]])
    assert cfg.checkpoint_dir == str(victim) and resume == str(victim / run_id / "ckpt-1.pt")


def test_the_api_refuses_a_stored_plugin_unless_trust_plugins(crafted):
    import evo_ued
    from evo_ued.config import ConfigError

    root, _, _, _, checkpoint = crafted
    path = checkpoint(root / "c", algorithm=f"{MOD}:Algo")
    for call in (lambda: evo_ued.load_run(str(path)), lambda: evo_ued.evaluate_run(str(path), "tiny.txt", 1),
                 lambda: evo_ued.episode_gif("tiny.txt", str(path), root / "e.gif")):
        with pytest.raises(ConfigError, match=rf"algorithm='{MOD}:Algo'; a checkpoint is not trusted to import code: "
                                              r"pass trust_plugins=True$"):
            call()
    # A RunCheckpoint made by hand is held to the same rule; one loaded trusted carries its trust.
    with pytest.raises(ConfigError, match="pass trust_plugins=True"):
        evo_ued.evaluate_run(evo_ued.RunCheckpoint(path, evo_ued.load_run(str(path), trust_plugins=True).state),
                             "tiny.txt", 1)
    assert not (root / "imported").exists() and not (root / "e.gif").exists()
    df = evo_ued.evaluate_run(evo_ued.load_run(str(path), trust_plugins=True), "tiny.txt", 1)
    assert list(df.method) == ["Evil"] and (root / "imported").exists()


def test_the_built_in_names_pass_and_every_plugin_key_is_checked():
    from evo_ued.config import PLUGIN_KEYS, apply_overrides, preset_config
    from evo_ued.config.trust import UntrustedPluginError, refuse_stored_plugins, refuse_stored_run

    for preset in ("accel", "dr", "paired", "lava-accel", "jaxued-accel"):
        refuse_stored_plugins(preset_config(preset), "x", trusted=False)
    for key in PLUGIN_KEYS:
        value = "add,m:f" if key == "operators" else "m:f"
        with pytest.raises(UntrustedPluginError, match=rf"names the plugin {key}='m:f'"):
            refuse_stored_plugins({key: value}, "x", trusted=False)
        refuse_stored_plugins({key: value}, "x", trusted=True)
    cfg = apply_overrides(preset_config("accel"), {"operators": "add,m:f"}, "test")
    refuse_stored_plugins(cfg, "x", trusted=False, given={"operators": "m:f,add"})  # named again by the user
    # A run's algorithm tag is its display name, which may hold a colon; its algorithm param may not.
    refuse_stored_run({"algorithm": "auto"}, {"algorithm": "Mine: v2"}, "r", trusted=False)
    with pytest.raises(UntrustedPluginError, match="run r's tags names the plugin generator='m:f'"):
        refuse_stored_run({}, {"generator": "m:f"}, "r", trusted=False)


def test_resolve_under_refuses_what_leaves_its_folder(tmp_path):
    from evo_ued.common.paths import PathEscapeError, resolve_under

    (tmp_path / "root" / "a").mkdir(parents=True)
    (tmp_path / "secret").write_text("x")
    (tmp_path / "root" / "link").symlink_to(tmp_path / "secret")
    assert resolve_under(tmp_path / "root", "a/b.txt", "uid") == tmp_path / "root" / "a" / "b.txt"
    assert resolve_under(tmp_path / "root", str(tmp_path / "root" / "a"), "dir") == tmp_path / "root" / "a"
    for name in ("../secret", "a/../../secret", "link", str(tmp_path / "secret"), "/etc/passwd", "a/\x00"):
        with pytest.raises(PathEscapeError, match="uid"):
            resolve_under(tmp_path / "root", name, "uid")


def test_report_refuses_a_lineage_uid_outside_the_levels_folder(crafted):
    from evo_ued.cli.report import fittest_levels
    from evo_ued.experiments.report import ReportError

    root, _, _, client, _ = crafted
    (root / "secret.txt").write_text("name: secret\n#####\n#A.G#\n#####\n")
    run_id = client.create_run(client.create_experiment("evo-ued")).info.run_id
    good = "####\n#AG#\n#..#\n####\n"
    client.log_text(run_id, "uid,score\n7,0.5\n", "population/lineage.csv")
    client.log_text(run_id, good, "population/levels/7.txt")
    (root / "tmp").mkdir()
    [(level, score)] = fittest_levels(client, run_id, 8, root / "tmp")
    assert score == 0.5 and level.width == 4
    depth = len(root.parts) + 8  # more '..' than the artifact store is deep
    for uid in ("../" * depth + str(root)[1:] + "/secret", "../lineage"):
        client.log_text(run_id, f"uid,score\n{uid},0.9\n7,0.5\n", "population/lineage.csv")
        with pytest.raises(ReportError, match=rf"run {run_id}'s lineage.csv uid '.*' leads outside the run's artifact "
                                              "folder 'population/levels'; refused"):
            fittest_levels(client, run_id, 8, root / "tmp")


def test_an_artifact_that_is_a_symlink_out_of_the_store_is_refused_not_copied(crafted):
    from evo_ued.common.paths import PathEscapeError
    from evo_ued.tracking.artifacts import download_artifact, local_artifact_root

    root, _, _, client, _ = crafted
    (root / "secret.txt").write_text("secret")
    run_id = client.create_run(client.create_experiment("links")).info.run_id
    client.log_text(run_id, "fine", "generated_levels.txt")
    (root / "d").mkdir()
    assert download_artifact(client, run_id, "generated_levels.txt", root / "d", "artifact").read_text() == "fine"
    stored = local_artifact_root(client.get_run(run_id).info.artifact_uri) / "generated_levels.txt"
    stored.unlink()
    stored.symlink_to(root / "secret.txt")
    (root / "e").mkdir()
    with pytest.raises(PathEscapeError, match="artifact 'generated_levels.txt' leads outside the run's artifact folder"):
        download_artifact(client, run_id, "generated_levels.txt", root / "e", "artifact")
    assert list((root / "e").iterdir()) == []
