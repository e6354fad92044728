"""Stage k: trials drawn from the previous net's prior; staged runs resume and aggregate."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet
from selfsup_grasp.learners.pinto_gupta.jobs.stages import StagesSpec, prior_policy, run_stages
from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy
from selfsup_grasp.learners.pinto_gupta.train import load_model, save_model
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out


def opinionated_model(path: Path) -> Path:
    """A net whose scores vary a lot between patches (an untrained net's barely do)."""
    torch.manual_seed(3)
    net = GraspNet("small").eval()
    with torch.no_grad():
        net.fc8.weight.mul_(20)
    save_model(net, path, patch_px=65.6, extra={})
    return path


def test_stage_k_samples_by_the_prior(tmp_path):
    model = opinionated_model(tmp_path / "model.pt")
    campaign = CampaignSpec(name="k", scene="random_train1", trials=40, trials_per_scene=10, seed=4,
                            stage=1, policy=prior_policy(model))
    run_campaign(campaign, tmp_path / "c", progress=False)
    net, meta = load_model(model)
    policy = CnnPolicy(net, meta["patch_px"])
    rng = np.random.default_rng(0)
    with TrialStore.open(tmp_path / "c" / DB_NAME, readonly=True) as store:
        t = store.trials()
        assert set(t["policy"]) == {prior_policy(model)} and set(t["model_version"]) == {meta["version"]}
        assert np.all(np.isfinite(t["prior_score"]))
        uniform = []
        for k in store.scene_indices():
            scene = store.scene(k)
            rows, cols = np.nonzero(scene.roi_mask)
            pick = rng.integers(len(rows), size=200)
            uniform.append(policy.score_patches(scene.rgb, np.c_[cols[pick], rows[pick]].astype(float)).ravel())
    executed, baseline = t["prior_score"].mean(), np.concatenate(uniform).mean()
    assert executed > baseline + 0.05, (executed, baseline)


def test_staged_run_aggregates_and_resumes(tmp_path):
    config = tmp_path / "stages.toml"
    config.write_text('name = "s"\nscene = "random_train1"\ntrials = [40, 20]\nepochs = [1, 1]\n'
                      'trials_per_scene = 10\nseed = 2\n'
                      'stage_scenes = ["random_train1", "random_train5"]\n')
    spec = StagesSpec.load(config)
    summaries = run_stages(spec, tmp_path / "run", progress=False)
    assert [s.stage for s in summaries] == [0, 1]
    assert 0 <= summaries[1].hard_negatives <= summaries[1].valid_trials == 20
    meta = load_model(tmp_path / "run" / "stage1" / "model" / "model.pt")[1]
    assert meta["data_weights"] == [1.0, 3.0] and len(meta["trained_on"]) == 2
    with TrialStore.open(tmp_path / "run" / "stage1" / "campaign" / DB_NAME, readonly=True) as store:
        assert len(store.scene(0).objects) == 5  # stage 1 on its own scene: five objects
    again = run_stages(spec, tmp_path / "run", progress=False)  # everything done: reused
    assert again[1].model == summaries[1].model


def test_a_stage_on_two_families_splits_its_trials_and_weights_each_campaign(tmp_path):
    families = ["random_train1", "random_train5"]  # stand-ins for pile_train and packed_train
    stage0 = []
    for i, scene in enumerate(families):
        run_campaign(CampaignSpec(name=f"f{i}", scene=scene, trials=20, trials_per_scene=10, seed=0),
                     tmp_path / scene, progress=False)
        stage0.append(str(tmp_path / scene))
    spec = StagesSpec(name="fam", scene=families, trials=[40, 21], epochs=[1, 1], stage0=stage0)
    summaries = run_stages(spec, tmp_path / "run", progress=False)
    stage1 = tmp_path / "run" / "stage1"
    assert summaries[1].campaigns == (stage1 / "campaign_random_train1", stage1 / "campaign_random_train5")
    counts = []
    for folder, objects in zip(summaries[1].campaigns, (1, 5)):
        with TrialStore.open(folder / DB_NAME, readonly=True) as store:
            counts.append(store.count())
            assert len(store.scene(0).objects) == objects and set(store.trials()["stage"]) == {1}
    assert counts == [11, 10] and summaries[1].valid_trials == 21  # the odd trial to the first family
    assert 0 <= summaries[1].successes <= 21 and summaries[0].valid_trials == 40
    meta = load_model(stage1 / "model" / "model.pt")[1]
    assert meta["data_weights"] == [1.0, 1.0, 3.0, 3.0] and len(meta["trained_on"]) == 4

    trained = str(tmp_path / "run" / "stage0" / "model" / "model.pt")  # a stage 0 trained elsewhere, given
    reused = run_stages(replace(spec, trials=[40], epochs=[1], stage0_model=trained), tmp_path / "again",
                        progress=False)
    assert reused[0].model == Path(trained) and not (tmp_path / "again" / "stage0" / "model").exists()
    assert reused[0].val_balanced_accuracy == load_model(trained)[1]["val"]["balanced_accuracy"]
    with pytest.raises(ConfigError, match=r"stage0_model .*trained on .*not on the stage0 campaigns"):
        run_stages(replace(spec, stage0=stage0[:1], stage0_model=trained), tmp_path / "wrong", progress=False)
    with pytest.raises(ValueError, match="needs the stage0 campaigns"):
        replace(spec, stage0=None, stage0_model=trained)


def test_stages_refuse_the_novel_test_objects(tmp_path):
    for spec in (StagesSpec(name="s", scene="random_test1", trials=[20], epochs=[1]),
                 StagesSpec(name="s", scene="random_train1", trials=[20, 20], epochs=[1, 1],
                            stage_scenes=["random_train1", "random_test5"])):
        with pytest.raises(ConfigError, match="novel test objects"):
            run_stages(spec, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="one scene per stage"):
        StagesSpec(name="s", scene="random_train1", trials=[20, 20], epochs=[1, 1], stage_scenes=["random_train5"])
