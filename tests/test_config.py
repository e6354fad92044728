from pathlib import Path

import pytest

from selfsup_grasp.core.config import ConfigError, load_toml
from selfsup_grasp.core.resources import shipped_dir
from selfsup_grasp.sim.scene import SceneSpec


@pytest.mark.parametrize("path", sorted(shipped_dir("envs").glob("*.toml")), ids=lambda p: p.stem)
def test_every_scene_file_loads(path):
    spec = SceneSpec.load(path)
    assert spec.name == path.stem


def test_unknown_key_names_file_and_key(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[camera]\nwidht = 10\n')
    with pytest.raises(ConfigError, match=r"bad\.toml\.camera: unknown key 'widht'"):
        SceneSpec.load(bad)


@pytest.mark.parametrize("key", ["workers = 2", 'backend = "ray"'])
def test_a_pool_in_an_experiment_file_says_where_it_went(tmp_path: Path, key: str):
    """How a job runs is the command's (--workers, --backend), so that no file's results depend
    on it; a file written before says so, by name, rather than 'unknown key'."""
    from selfsup_grasp.pipeline.campaign import CampaignSpec

    old = tmp_path / "old.toml"
    old.write_text(f'name = "old"\nscene = "random_train1"\ntrials = 10\n{key}\n')
    with pytest.raises(ConfigError, match=rf"old\.toml: '{key.split()[0]}' says how to run a job.*--workers"):
        CampaignSpec.load(old)


def test_a_retired_campaign_key_says_what_replaced_it(tmp_path: Path):
    """A stage-k chooser is one policy spec now (`cnn-prior:MODEL?samples=N`): a file written with
    the old `policy = "prior"` and `model = ...` is told so by name."""
    from selfsup_grasp.pipeline.campaign import CampaignSpec

    old = tmp_path / "old.toml"
    old.write_text('name = "old"\nscene = "random_train1"\ntrials = 10\npolicy = "prior"\nmodel = "m.pt"\n')
    with pytest.raises(ConfigError, match=r"old\.toml: 'model' is no longer a key: .*cnn-prior:MODEL\?samples=800"):
        CampaignSpec.load(old)


def test_wrong_type_names_the_field(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[objects]\ncount = [1, "five"]\n')
    with pytest.raises(ConfigError, match=r"objects\.count\[1\]: expected an integer"):
        SceneSpec.load(bad)


def test_invalid_value_is_explained(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[objects]\nsplit = "novel"\n')
    with pytest.raises(ConfigError, match="'novel' is not one of 'train', 'test'"):
        SceneSpec.load(bad)


def test_bad_toml_and_missing_file(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        SceneSpec.load(bad)
    with pytest.raises(ConfigError, match="no such scene"):
        SceneSpec.load(tmp_path / "nothing.toml")


def test_exact_scene_file_builds_its_objects(world):
    import dataclasses
    spec = SceneSpec.load("exact_box_cylinder")
    assert [o.shape for o in spec.exact_objects] == ["box", "cylinder"]
    assert spec.exact_objects[0].size == (0.04, 0.12, 0.05)
    scratch = dataclasses.replace(world.spec, exact_objects=spec.exact_objects)
    world.spec, saved = scratch, world.spec
    try:
        import numpy as np
        world.sample_scene(np.random.default_rng(0))
        assert [o.spec.shape for o in world.objects] == ["box", "cylinder"]
    finally:
        world.spec = saved


def test_bad_exact_object_names_its_index(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[exact_objects]]\nshape = "cube"\nsize = [0.1]\n')
    with pytest.raises(ConfigError, match=r"exact_objects\[0\]\.shape: 'cube' is not one of"):
        SceneSpec.load(bad)


@pytest.mark.parametrize("path", sorted(shipped_dir("experiments").glob("**/*.toml")), ids=lambda p: p.stem)
def test_every_experiment_file_loads(path):
    from selfsup_grasp.learners.pinto_gupta.jobs.stages import StagesSpec
    from selfsup_grasp.pipeline.campaign import CampaignSpec
    from selfsup_grasp.pipeline.reproduce import Plan
    from selfsup_grasp.pipeline.tables import AblationSpec
    if path.stem == "paper_figures":
        from selfsup_grasp.pipeline.tables import paper_figures, table_kinds
        assert set(paper_figures()) == set(table_kinds())
    elif path.parent.name == "ablations":
        spec = AblationSpec.load(path)
        stage0 = spec.section("cnn").stage0
        assert spec.variant == "small" and (stage0 is None or CampaignSpec.load(stage0).trials >= 20000)
        for variant in load_toml(path).get("variants", {}):
            assert AblationSpec.load(path, variant).variant == variant
    elif path.parent.name == "reproduce" and not path.stem.startswith("stages_"):
        from selfsup_grasp.pipeline.reproduce import Plan
        assert len(Plan.load(path).steps) >= 5  # a chapter makes what it reads from nothing
    elif path.stem.startswith("stages_") and path.parent.name == "s4g":
        from selfsup_grasp.learners.s4g.jobs.stages import S4GStagesSpec
        spec = S4GStagesSpec.load(path)
        # the small budget of physical attempts (3 stages, 15,000 in all), or issue 47's scale (10,000 a stage)
        assert (len(spec.trials) == 3 and sum(spec.trials) <= 15000) or min(spec.trials) >= 10000
    elif path.stem.startswith("stages_"):
        assert len(StagesSpec.load(path).trials) >= 2
    elif path.parent.name == "compare" or path.name == "compare.toml":  # the latter: a result's own, beside it
        from dataclasses import replace

        from selfsup_grasp.pipeline.compare import CompareSpec
        spec = CompareSpec.load(path)
        if path.stem.startswith("headline"):  # its [paths] come from the reproduce steps (--path NAME=...)
            given = {token.split("=")[0] for step in Plan.load("tiny").steps
                     for token in step.run.split() if "={" in token}
            spec = replace(spec, paths={**spec.paths, **{name: f"runs/{name}" for name in given}})
        # s4g_small: the S4G rows and their ceilings only
        full = path.stem in ("quick", "small", "paper", "headline", "headline_giga")
        least = 9 if full else 1 if path.stem.endswith("_remade") or path.parent.name != "compare" else (
            2 if spec.reference and path.stem.startswith("cnn_") else 4)
        # *_remade: rows of another, remade; a result's own file: the rows it adds; cnn_*: one net's two
        # ways of deciding, paired against its reference
        if spec.rule == "giga":  # GIGA's protocol: 5 seeds of rounds on the pile and packed families, novel objects
            rounds = [t for t in spec.tables if t.kind == "clutter"]  # single-object tables may sit beside
            assert {t.scene for t in rounds} == {"pile_test", "packed_test"} and all(t.seeds == 5 for t in rounds)
            assert all(t.kind == "single" for t in spec.tables if t not in rounds)
            # GIGA's paper: 100 rounds a seed; ours 20; a chapter's sitting 10 (the headline's paper variant: 20)
            sitting = path.stem in ("headline_giga", "cnn_dense_families")
            assert {t.runs for t in rounds} == {100 if "paper" in path.stem else 10 if sitting else 20}
        else:
            assert {t.kind for t in spec.tables} == {"clutter", "single"}
        assert len(spec.policies) >= least
        assert all(spec.fill(p.spec) for p in spec.policies)  # every {path} is given
    elif path.parent.name == "s4g":
        from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec
        assert LabelSetSpec.load(path).scene_spec().name
    elif path.parent.name == "gpd":
        from selfsup_grasp.learners.gpd.jobs.candidate_labels import CandidateLabelSpec
        assert SceneSpec.load(CandidateLabelSpec.load(path).scene).name
    else:
        assert CampaignSpec.load(path).scene_spec().name


def test_a_table_without_its_paper_figures_is_named():
    from selfsup_grasp.pipeline.tables import figures_of

    assert "notes" in figures_of("methods") and "CNN stage 0" in figures_of("methods")["paper"]
    with pytest.raises(ConfigError, match=r"paper_figures\.toml: no \[my_table\]"):
        figures_of("my_table")


def test_fields_added_later_leave_old_identities_as_they_were():
    """A scene or object source that does not use the layout families, capsules or fitted meshes
    has the identity it had before they existed: stores and cached cells made then still match."""
    from selfsup_grasp.core.config import to_dict
    from selfsup_grasp.sim.scene import SceneSpec

    old = to_dict(SceneSpec.load("random_train5"))
    assert "layout" not in old and not {"primitives", "fit_width"} & set(old["objects"])
    new = to_dict(SceneSpec.load("pile_train"))
    assert new["layout"]["family"] == "pile" and new["objects"]["fit_width"] == 0.05
