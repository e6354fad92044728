"""Each table from one file, on tiny campaigns: cells are computed once and reused."""

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.pinto_gupta.jobs.sections import (
    CnnSettings,
    DataSizeSettings,
    HeadsSettings,
    RobotSettings,
    StageTests,
)
from selfsup_grasp.pipeline.tables import AblationSpec, run_table

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

CAMPAIGN = 'name = "{name}"\nscene = "{scene}"\ntrials = {trials}\ntrials_per_scene = 10\nseed = {seed}\n'


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("abl")
    (tmp / "s0.toml").write_text(CAMPAIGN.format(name="s0", scene="random_train1", trials=40, seed=1))
    (tmp / "novel.toml").write_text(CAMPAIGN.format(name="novel", scene="random_test1", trials=60, seed=2))
    (tmp / "stages.toml").write_text('name = "st"\nscene = "random_train1"\ntrials = [40, 20]\nepochs = [1, 1]\n'
                                     'trials_per_scene = 10\nseed = 3\n')
    return tmp


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    """One output folder for the module's tables, as a user's: cells one table made (the stage-0
    campaign, the test set, the stage-0 nets) are reused by the next, never recomputed."""
    return tmp_path_factory.mktemp("tables")


def spec(files: Path, table: str, shared_head: bool = False, **extra) -> AblationSpec:
    """A tiny table; `extra` names its other sections (robot=RobotSettings(...)) as its file would."""
    cnn = CnnSettings(stage0=str(files / "s0.toml"), testset=str(files / "novel.toml"),
                      stages=str(files / "stages.toml"), test_size=20, oracle_points=2, epochs=1,
                      shared_head=shared_head)
    return AblationSpec(table=table, variant="tiny", sections={"cnn": cnn, **extra})


def test_methods_and_stages_tables_share_cells(files, out):
    header, rows = run_table(spec(files, "methods", shared_head=True), out, progress=False)
    names = [r[0] for r in rows]
    assert names[:5] == ["heuristic", "HoG + kNN", "HoG + SVM", "CNN stage 0", "CNN stage 0, one shared head"]
    assert names[5].startswith("CNN after")
    assert all("%" in r[1] for r in rows) and rows[3][3] == "76.9%"
    model = out / "cells" / "stages" / "stage1" / "model" / "model.pt"
    stamp = model.stat().st_mtime
    tests = StageTests(policy_trials=20, grasps=3, grasps_scene="random_test1", grasps_seed=5000)
    header, stage_rows = run_table(spec(files, "stages", stage_tests=tests), out, progress=False)
    assert [r[0] for r in stage_rows] == [0, 1] and model.stat().st_mtime == stamp  # reused, not retrained
    assert "McNemar" in stage_rows[1][2] and stage_rows[0][2] == "-"
    assert "its prior's grasp success, novel objects" in header and all("/20)" in r[6] for r in stage_rows)
    assert all("/3)" in r[7] for r in stage_rows) and "McNemar" in stage_rows[1][8]
    assert stage_rows[0][9] == "random" and "/20)" in stage_rows[1][9]  # stage 1's own 20 net-chosen trials
    policy = [out / "cells" / "policy_test" / f"stage{k}" for k in (0, 1)]
    with (TrialStore.open(policy[0] / DB_NAME, readonly=True) as a,
          TrialStore.open(policy[1] / DB_NAME, readonly=True) as b):
        assert a.trials("1")["seed"].tolist() == b.trials("1")["seed"].tolist()  # the same scenes for every stage
        assert set(a.trials("1")["stage"]) == {0} and set(b.trials("1")["object_split"]) == {"test"}
    assert (out / "stages" / "table.md").read_text().startswith("# stages (tiny)")
    assert "paper" in (out / "stages" / "report.md").read_text()
    assert (out / "methods" / "table.md").exists()


def test_data_size_table_plots_the_curve(files, out):
    _, rows = run_table(spec(files, "data_size", data_size=DataSizeSettings([10, 30])), out, progress=False)
    assert [r[0] for r in rows] == [10, 30]
    assert (out / "data_size" / "plot.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "data_size" / "table.csv").read_text().splitlines()[0] == "training points,test accuracy (ours),paper"


def test_the_shared_head_is_a_curve_beside_the_18_heads_and_a_column_of_the_robot_table(files, out):
    header, rows = run_table(spec(files, "data_size", data_size=DataSizeSettings([10, 30]), shared_head=True),
                             out, progress=False)
    assert header == ["training points", "test accuracy, 18 heads", "test accuracy, shared head", "paper"]
    assert [r[0] for r in rows] == [10, 30] and all("%" in r[1] and "%" in r[2] for r in rows)
    robot = RobotSettings(trials=2, clutter_runs=1, scenes=["random_test1"], seed=5000,
                          clutter_scene="exact_box_cylinder", clutter_seed=7000, ours="rerank=1")
    header, rows = run_table(spec(files, "robot", robot=robot, shared_head=True), out, progress=False)
    assert header[4:6] == ["shared head, ours (rerank=1)", "shared vs 18 heads, ours (paired)"]
    assert "/2)" in rows[0][4] and "McNemar" in rows[0][5] and "/1)" in rows[1][4]
    assert all(len(r) == len(header) for r in rows)


def test_the_heads_table_pairs_each_net_with_the_18_heads(files, out):

    heads = HeadsSettings(sizes=[10], scenes=["random_test1"], seed=5000, trials=2, clutter_scene="exact_box_cylinder",
                          clutter_seed=7000, clutter_runs=1)
    header, rows = run_table(spec(files, "heads", heads=heads), out, progress=False)
    names = [r[0] for r in rows]
    assert names == ["18 heads (the paper)", "shared head", "18 heads, no rotation augmentation",
                     "shared head, no half-turn augmentation", "18 heads (the paper): data-size curve",
                     "shared head: data-size curve"]
    assert rows[0][2] == "-" and all("McNemar" in r[2] for r in rows[1:4])  # paired against the 18 heads
    assert "/2)" in rows[1][6] and rows[2][6] == "-"  # the robot tests: the first two nets only
    assert rows[4][-1].startswith("10: ") and all(len(r) == len(header) for r in rows)


def test_robot_table(files, out):
    robot = RobotSettings(trials=2, clutter_runs=1, scenes=["random_test1"], seed=5000,
                          clutter_scene="exact_box_cylinder", clutter_seed=7000,
                          ours="rerank=1&smooth=0.5&avoid_failures=1")
    header, rows = run_table(spec(files, "robot", robot=robot), out, progress=False)
    assert header[1].startswith("paper's choice") and header[2] == "ours (rerank=1&smooth=0.5&avoid_failures=1)"
    assert rows[0][0].startswith("random_test1: one grasp per scene") and "/2)" in rows[0][1] and "/2)" in rows[0][4]
    assert "McNemar" in rows[0][3] and "/2)" in rows[0][5]  # the oracle sweep on the same two scenes
    assert rows[1][0] == "exact_box_cylinder: tables cleared, 1 runs" and "/1)" in rows[1][1]
    names = [r[0].split(": ", 1)[1] for r in rows[2:]]
    assert names == ["objects removed (completion)", "grasp success (successes / attempts)", "mean attempts to clear",
                     "runs ended by", "objects fallen off / left out of reach"]
    assert "/2)" in rows[2][1] and rows[2][5].endswith("/2) at the start")  # two objects placed


def test_every_table_kind_is_registered_and_a_missing_setting_is_named(files, tmp_path):
    with pytest.raises(ConfigError, match=r"table 'robot' \(tiny\) needs 'robot' in its file"):
        run_table(spec(files, "robot"), tmp_path, progress=False)
    (tmp_path / "bad.toml").write_text('table = "robot"\nvariant = "small"\n[cnn]\nstage0 = "a"\ntestset = "b"\n'
                                       '[robot]\nscenes = ["random_test1"]\nseed = 1\nclutter_scene = "c"\n'
                                       'clutter_seed = 2\nours = "rerank=1"\nrobot_trials = 5\n')
    with pytest.raises(ConfigError, match=r"bad.toml.robot: unknown key 'robot_trials'"):
        AblationSpec.load(tmp_path / "bad.toml")
    (tmp_path / "kind.toml").write_text('table = "robots"\nvariant = "small"\n')
    with pytest.raises(ConfigError, match=r"kind.toml: table 'robots' is not a table kind \(aggregation, .*robot,"):
        AblationSpec.load(tmp_path / "kind.toml")


def test_a_table_file_names_its_cnn_keys_in_their_section_and_the_command_line_may_set_any(tmp_path):
    from selfsup_grasp.core.config import ConfigError

    (tmp_path / "old.toml").write_text('table = "methods"\nvariant = "small"\nstage0 = "a.toml"\n')
    with pytest.raises(ConfigError, match=r"old.toml: 'stage0' is no longer a key: .*\[cnn\] stage0 = "):
        AblationSpec.load(tmp_path / "old.toml")
    spec = AblationSpec.load("ablations/methods", "tiny", {"cnn.stage0_dir": "runs/s0", "cnn.test_size": "40"})
    assert (spec.section("cnn").stage0_dir, spec.section("cnn").test_size, spec.section("cnn").epochs) == (
        "runs/s0", 40, 1)  # the tiny variant beneath, the command line over it
    with pytest.raises(ConfigError, match=r"--set nosuch.key=1: name a section's key"):
        AblationSpec.load("ablations/methods", None, {"nosuch.key": "1"})


S4G_LABELS = 'name = "{name}"\nscene = "{scene}"\nscenes = 3\nseed = {seed}\n' \
             '[labels]\ngeometry = "{geometry}"\nmax_pairs = 24\n'


def test_s4g_tables_share_their_label_sets_and_nets(files, tmp_path, out):
    from selfsup_grasp.learners.s4g.jobs.tables import S4GSettings

    for name, scene, seed, geometry in (("tr", "random_train1", 1, "amodal"), ("vis", "random_train1", 1, "visible"),
                                        ("val", "random_test1", 2, "amodal")):
        (tmp_path / f"{name}.toml").write_text(S4G_LABELS.format(name=name, scene=scene, seed=seed, geometry=geometry))
    s4g = S4GSettings(labels=str(tmp_path / "tr.toml"), scenes=3, val=str(tmp_path / "val.toml"), val_scenes=2,
                      robot_seed=5000, robot_scenes=["random_test1"], robot_trials=2, epochs=1,
                      visible_labels=str(tmp_path / "vis.toml"), ablation_scenes=2, ablation_scene="random_test1",
                      ablation_trials=2)
    header, rows = run_table(spec(files, "s4g_robot", s4g=s4g), out, progress=False)
    rows_robot = rows
    assert header[1:4] == ["S4G", "random SE(3)", "CNN stage 0"]
    assert all("/2)" in cell for cell in rows[0][1:4]) and "McNemar" in rows[0][4] and "McNemar" in rows[0][5]
    assert "rotation" in rows[1][1] and "translation" in rows[1][1]
    main = out / "cells" / "s4g_amodal_3" / "model.pt"
    stamp = main.stat().st_mtime
    _, rows = run_table(spec(files, "s4g_ablations", s4g=s4g), out, progress=False)
    assert main.stat().st_mtime == stamp  # the main net is reused, not retrained
    assert len(rows) == 5 and all("/2)" in r[1] for r in rows) and "McNemar" in rows[1][2]
    assert (out / "cells" / "s4g_visible_2" / "model.pt").exists()

    # made elsewhere (a reproduction's own steps): the same label sets and net, reused, not remade
    made = tmp_path / "made"
    for name in ("s4g_labels", "s4g_amodal_3"):
        shutil.copytree(out / "cells" / name, made / name)
    (made / "s4g_amodal_3" / "heldout").rename(made / "heldout_made_here")  # a net's folder holds no cell of ours
    label_sets = {p.name: p for p in (made / "s4g_labels").iterdir()}
    reused = replace(s4g, labels_dir=str(label_sets["tr"]), val_dir=str(label_sets["val"]),
                     model=str(made / "s4g_amodal_3" / "model.pt"))
    before = sorted(p.name for p in (out / "cells").iterdir())
    _, again = run_table(spec(files, "s4g_robot", s4g=reused), out, progress=False)
    assert again == rows_robot and not (made / "s4g_amodal_3" / "heldout").exists()
    assert sorted(p.name for p in (out / "cells").iterdir()) == sorted(before + ["s4g_heldout"])
    with pytest.raises(ConfigError, match=r"holds 2 scenes of 'val'; the table wants 3 of 'tr'"):
        run_table(spec(files, "s4g_robot", s4g=replace(reused, labels_dir=str(label_sets["val"]))), out,
                  progress=False)
