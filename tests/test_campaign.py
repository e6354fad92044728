"""Campaigns: crash-safe resume, worker-count independence, clear errors on bad input."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.trial_store import DB_NAME, SCHEMA_VERSION, StoreError, TrialStore
from selfsup_grasp.learners.s4g.labels import REJECTS
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.pipeline.workers import KILL_TASK, Pool

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

CONFIG = """
name = "tiny"
scene = "random_train1"
trials = {trials}
trials_per_scene = 10
seed = 11
"""
COMPARED = [c for c in ("trial_id", "scene_index", "trial_index", "u", "v", "x", "y", "z", "theta", "angle_bin",
                        "success", "valid", "lifted_truth", "gap", "roi_index", "object_split")]


def config(tmp_path: Path, trials: int = 40) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(CONFIG.format(trials=trials))
    return path


def stored(folder: Path) -> dict:
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        t = store.trials()
        assert store.integrity() == "ok"
    return {c: t[c] for c in COMPARED}


def assert_same(a: dict, b: dict) -> None:
    for c in COMPARED:
        assert np.array_equal(a[c], b[c]), c


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted 40-trial campaign with one worker."""
    tmp = tmp_path_factory.mktemp("ref")
    run_campaign(CampaignSpec.load(config(tmp)), tmp / "run", progress=False)
    return stored(tmp / "run")


def test_campaign_stores_what_was_asked(reference):
    assert len(reference["trial_id"]) == 40
    assert list(reference["trial_id"]) == list(range(40))  # no gaps, no duplicates
    assert set(reference["object_split"]) == {"train"}
    assert np.all((reference["theta"] >= 0) & (reference["theta"] < np.pi))


def test_two_workers_give_the_same_trials(tmp_path, reference, monkeypatch):
    """... even when one of them is SIGKILLed on the job's second scene (the OOM killer): its
    scene is rerun on a fresh worker, and no trial is lost or stored twice."""
    monkeypatch.setenv(KILL_TASK, "1")
    run_campaign(CampaignSpec.load(config(tmp_path)), tmp_path / "two", progress=False, pool=2)
    assert_same(stored(tmp_path / "two"), reference)


def test_resume_tops_up_without_duplicates(tmp_path, reference):
    campaign = CampaignSpec.load(config(tmp_path))
    run_campaign(replace(campaign, trials=15), tmp_path / "run", progress=False)  # one scene and a half
    assert len(stored(tmp_path / "run")["trial_id"]) == 15
    again = run_campaign(campaign, tmp_path / "run", progress=False)
    assert again.added == 25
    assert_same(stored(tmp_path / "run"), reference)
    assert run_campaign(campaign, tmp_path / "run", progress=False).added == 0


@pytest.mark.parametrize("kind", ["planar", "se3"])
def test_sigkill_then_rerun_loses_and_duplicates_nothing(tmp_path, kind, request, cli):
    """Killed part-way through a scene, then rerun: the same trials as an uninterrupted campaign
    (the module's reference of the same seed and length), none lost and none twice."""
    trials = 40 if kind == "planar" else 30
    cfg = config(tmp_path, trials) if kind == "planar" else pose_config(tmp_path, trials)
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", "collect", str(cfg), "--out", str(out),
                             "--workers", "1", "--quiet"], start_new_session=True, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    count = 0
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
        try:
            with TrialStore.open(out / DB_NAME, readonly=True) as store:  # a reader beside the writer
                count = store.count()
        except StoreError:
            continue
        if count >= 5:
            break
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 0 < count < trials, "the campaign was not caught part-way"
    interrupted = stored(out)
    assert 0 < len(interrupted["trial_id"]) < trials
    result = cli("collect", str(cfg), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    resumed = stored(out)
    assert list(resumed["trial_id"]) == list(range(trials))
    assert "resume" in (out / "log.txt").read_text()
    if kind == "planar":
        assert_same(resumed, request.getfixturevalue("reference"))
    else:  # the poses and the judge's verdicts too
        planar, poses, fingerprint = request.getfixturevalue("pose_reference")
        assert_same(resumed, planar)
        _, resumed_poses, resumed_fingerprint = stored_poses(out)
        for c in POSE_COMPARED:
            assert np.array_equal(resumed_poses[c], poses[c]), c
        assert resumed_fingerprint == fingerprint


def test_two_processes_on_one_store_finish_with_each_trial_once(tmp_path, reference):
    """Two `collect` commands started together on the same folder (a user's second terminal):
    both end well and the store holds the reference's trials, each once."""
    cfg, out = config(tmp_path), tmp_path / "shared"
    procs = [subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", "collect", str(cfg), "--out", str(out),
                               "--workers", "1", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    errors = [proc.communicate(timeout=300)[1] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0], errors
    assert_same(stored(out), reference)


def test_sigterm_stops_the_workers_and_keeps_every_whole_scene(tmp_path, reference, cli):
    """SIGTERM to the driver of a two-worker campaign (what a scheduler sends): it ends with 130,
    its workers gone with it, the scenes stored so far whole; a rerun completes the reference."""
    cfg, out = config(tmp_path), tmp_path / "stopped"
    proc = subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", "collect", str(cfg), "--out", str(out),
                             "--workers", "2", "--quiet"], start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline, count = time.time() + 300, 0
    while time.time() < deadline and proc.poll() is None and count == 0:
        time.sleep(0.05)
        try:
            with TrialStore.open(out / DB_NAME, readonly=True) as store:
                count = store.count()
        except StoreError:
            continue
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in stderr, stderr
    deadline, alive = time.time() + 15, ["?"]
    while alive and time.time() < deadline:  # the workers, and the fork server once it sees its parent gone
        time.sleep(0.2)
        alive = subprocess.run(["pgrep", "-s", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert alive == [], f"processes left running: {alive}"
    assert 0 < len(stored(out)["trial_id"]) < 40 and len(stored(out)["trial_id"]) % 10 == 0  # whole scenes
    assert cli("collect", str(cfg), "--out", str(out), "--quiet").returncode == 0
    assert_same(stored(out), reference)


def test_a_disk_that_fills_part_way_is_named_and_the_campaign_resumes_to_the_same_trials(tmp_path, reference, cli):
    """A file-size limit (what a full disk does to a growing store) stops the driver with an
    error naming the store's file; what it holds is whole scenes, and a rerun with room completes
    the reference."""
    import resource

    def limited() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))  # a few scenes' images and trials

    cfg, out = config(tmp_path), tmp_path / "full"
    proc = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", "collect", str(cfg), "--out", str(out),
                           "--workers", "1", "--quiet"], preexec_fn=limited, capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert f"{out / DB_NAME}: could not write" in proc.stderr and "resumes" in proc.stderr
    kept = len(stored(out)["trial_id"])
    assert 0 < kept < 40 and kept % 10 == 0
    assert cli("collect", str(cfg), "--out", str(out), "--workers", "1", "--quiet").returncode == 0
    assert_same(stored(out), reference)


def snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_bad_config_key_and_trial_count(tmp_path, cli):
    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.format(trials=10) + "trails_per_scene = 3\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: unknown key 'trails_per_scene'"):
        CampaignSpec.load(bad)
    bad.write_text(CONFIG.format(trials=0))
    with pytest.raises(ConfigError, match="trials must be > 0"):
        CampaignSpec.load(bad)
    bad.write_text(CONFIG.format(trials=10) + "[roi]\nvar_threshold = 'high'\n")
    with pytest.raises(ConfigError, match=r"roi\.var_threshold: expected a number"):
        CampaignSpec.load(bad)
    result = cli("collect", str(config(tmp_path)), "--out", str(tmp_path / "x"), "--trials", "0")
    assert result.returncode == 2 and "positive integer" in result.stderr


def test_a_folder_of_another_campaign_is_refused_untouched(tmp_path, cli):
    campaign = replace(CampaignSpec.load(config(tmp_path)), trials=5)
    out = tmp_path / "run"
    run_campaign(campaign, out, progress=False)
    before = snapshot(out)
    with pytest.raises(StoreError, match=r"different config \(seed: 12 here, 11 in the store\)"):
        run_campaign(replace(campaign, seed=12), out, progress=False)
    result = cli("collect", str(config(tmp_path)), "--out", str(out), "--seed", "12")
    assert result.returncode == 2 and "different config" in result.stderr
    assert snapshot(out) == before


def test_a_folder_that_is_not_a_campaign_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="holds no campaign store"):
        run_campaign(CampaignSpec.load(config(tmp_path, trials=5)), tmp_path, progress=False)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_other_schema_version_and_corrupt_db_are_refused_untouched(tmp_path, cli):
    campaign = replace(CampaignSpec.load(config(tmp_path)), trials=5)
    out = tmp_path / "run"
    run_campaign(campaign, out, progress=False)
    db = sqlite3.connect(out / DB_NAME)
    with db:
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    db.close()
    before = snapshot(out)
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}"):
        run_campaign(campaign, out, progress=False)
    assert snapshot(out) == before

    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / DB_NAME).write_bytes(b"this is not a database" * 100)
    before = snapshot(corrupt)
    result = cli("collect", str(config(tmp_path)), "--out", str(corrupt))
    assert result.returncode == 2 and "not a readable trial store" in result.stderr
    result = cli("stats", str(corrupt))
    assert result.returncode == 2 and "not a readable trial store" in result.stderr
    assert snapshot(corrupt) == before


SCHEMA_COLUMNS = {2: ("processing_ms", "inference_ms"),
                  3: ("grasp_kind", "rotvec_x", "rotvec_y", "rotvec_z", "failure_kind", "analytic_verdict",
                      "analytic_score")}
"""The trial columns each schema added."""


@pytest.mark.parametrize("version", [1, 2])
def test_an_older_store_is_read_as_it_is_and_migrated_when_resumed(tmp_path, version):
    campaign = replace(CampaignSpec.load(config(tmp_path)), trials=10)
    out = tmp_path / "run"
    run_campaign(campaign, out, progress=False)
    fingerprint = TrialStore.open(out / DB_NAME, readonly=True).fingerprint()
    db = sqlite3.connect(out / DB_NAME)
    with db:  # what a store of that schema looked like: none of the later columns
        for later in range(version + 1, SCHEMA_VERSION + 1):
            for column in SCHEMA_COLUMNS[later]:
                db.execute(f"ALTER TABLE trials DROP COLUMN {column}")
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(version),))
    db.close()
    with TrialStore.open(out / DB_NAME, readonly=True) as store:
        t = store.trials()
        assert store.meta("schema_version") == str(version) and store.fingerprint() == fingerprint
        assert set(t["grasp_kind"]) == {"planar"} and np.all(np.isnan(t["rotvec_x"]))
        assert np.all(t["processing_ms"] == 0) == (version == 1)
    run_campaign(replace(campaign, trials=20), out, progress=False)  # opened for writing: migrated, then resumed
    with TrialStore.open(out / DB_NAME, readonly=True) as store:
        t = store.trials()
        assert store.meta("schema_version") == str(SCHEMA_VERSION) and len(t["trial_id"]) == 20
        assert np.all(t["processing_ms"][10:] > 0) and np.all(t["failure_kind"][10:] != "")
        assert set(t["grasp_kind"]) == {"planar"} and np.all(np.isnan(t["analytic_score"]))


def test_stats_export_and_report(tmp_path, cli):
    out = tmp_path / "run"
    result = cli("collect", str(config(tmp_path, trials=20)), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    for name in ("summary.md", "summary.csv", "stats.json", "config.json", "log.txt", "contact_sheet.png",
                 "roi_scene_00000.png"):
        assert (out / name).exists(), name
    stats = __import__("json").loads(cli("stats", str(out), "--json").stdout)
    assert stats["trials"] == 20 and sum(b["n"] for b in stats["per_angle_bin"]) == stats["valid"]
    result = cli("export", str(out), "--csv", str(tmp_path / "t.csv"), "--npz", str(tmp_path / "t.npz"),
                 "--where", "valid = 1")
    assert result.returncode == 0, result.stderr
    bad = cli("export", str(out), "--csv", str(tmp_path / "bad.csv"), "--where", "bogus = 1")
    assert bad.returncode == 2 and "not a valid filter" in bad.stderr and not (tmp_path / "bad.csv").exists()
    arrays = np.load(tmp_path / "t.npz")
    assert len(arrays["trial_id"]) == stats["valid"]
    assert (tmp_path / "t.csv").read_text().splitlines()[0].startswith("trial_id,scene_index")
    with TrialStore.open(out / DB_NAME, readonly=True) as store:
        scene = store.scene(0)
    assert scene.rgb.dtype == np.uint8 and scene.depth.dtype == np.float32
    assert 0.5 < float(np.median(scene.depth)) < 0.75  # metres: the table at 0.7 m
    assert scene.roi_mask.any()


def test_ray_backend_gives_the_same_trials(tmp_path, reference, ray_local, monkeypatch):
    monkeypatch.setenv(KILL_TASK, "2")  # an actor killed on the third scene changes nothing either
    run_campaign(CampaignSpec.load(config(tmp_path)), tmp_path / "ray", progress=False, pool=Pool(2, "ray"))
    assert_same(stored(tmp_path / "ray"), reference)


DEMO_40_FINGERPRINTS = {
    "d2877bf1e938b95ebf5edf6de52354dc437a451201a7be488fd46ac216e0a314",
    # The same code (d7e60dd) and package versions on an AMD EPYC with AVX2 and no AVX-512
    # (2026-12-16). The cause is not pinned down (floating-point kernels that libraries pick by
    # CPU at run time are the likely one: a settle follows the last bit). A change of ours that
    # moves a trial still gives a third value.
    "df5ab83fa6b4ac11c6a95b1c73e37436048822231c6834e9718539982f39df76",
}
"""The first 40 trials of the demo campaign (seed 0), as collected before the Policy-seam redesign
(df0527a) and after it: ids, grasps, labels, truth and gripper readings, on each kind of machine
seen so far."""


def test_the_demo_campaign_collects_the_trials_it_always_did(tmp_path):
    campaign = replace(CampaignSpec.load("demo"), trials=40)
    run_campaign(campaign, tmp_path / "demo", progress=False)
    with TrialStore.open(tmp_path / "demo" / DB_NAME, readonly=True) as store:
        assert store.count() == 40
        assert store.fingerprint() in DEMO_40_FINGERPRINTS


POSE_CONFIG = CONFIG + """policy = "random-pose?max_tilt=30"
judge = "s4g-verdict"
"""
POSE_COMPARED = ("grasp_kind", "rotvec_x", "rotvec_y", "rotvec_z", "analytic_verdict", "analytic_score",
                 "failure_kind")


def pose_config(tmp_path: Path, trials: int) -> Path:
    path = tmp_path / "pose.toml"
    path.write_text(POSE_CONFIG.format(trials=trials))
    return path


def stored_poses(folder: Path) -> tuple[dict, dict, str]:
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        t = store.trials()
        return {c: t[c] for c in COMPARED}, {c: t[c] for c in POSE_COMPARED}, store.fingerprint()


@pytest.fixture(scope="module")
def pose_reference(tmp_path_factory):
    """An uninterrupted 30-trial SE(3) campaign, judged by S4G's labeller, with one worker."""
    tmp = tmp_path_factory.mktemp("pose")
    run_campaign(CampaignSpec.load(pose_config(tmp, 30)), tmp / "run", progress=False)
    return stored_poses(tmp / "run")


def test_an_se3_campaign_stores_poses_and_the_judges_verdict(pose_reference):
    planar, pose, _ = pose_reference
    assert list(planar["trial_id"]) == list(range(30))
    assert set(pose["grasp_kind"]) == {"pose"} and np.all(np.isfinite(pose["rotvec_x"]))
    assert set(pose["analytic_verdict"]) <= set(REJECTS) and len(set(pose["analytic_verdict"])) > 1
    feasible = pose["analytic_verdict"] == "feasible"
    assert np.all(pose["analytic_score"][feasible] > 0) and np.all(pose["analytic_score"][~feasible] == 0)
    assert np.all((planar["theta"] >= 0) & (planar["theta"] < np.pi))
    assert set(pose["failure_kind"][planar["success"] == 1]) <= {"lifted", "two objects grasped"}


def test_an_se3_campaign_is_the_same_on_two_workers_and_after_a_resume(tmp_path, pose_reference):
    two = CampaignSpec.load(pose_config(tmp_path, 30))
    run_campaign(replace(two, trials=15), tmp_path / "two", progress=False, pool=2)  # stopped half-way through a scene
    run_campaign(two, tmp_path / "two", progress=False, pool=2)
    planar, pose, fingerprint = stored_poses(tmp_path / "two")
    assert_same(planar, pose_reference[0])
    for c in POSE_COMPARED:
        assert np.array_equal(pose[c], pose_reference[1][c]), c
    assert fingerprint == pose_reference[2]


def test_the_fingerprint_covers_a_pose_trials_rotation(tmp_path, pose_reference):
    campaign = replace(CampaignSpec.load(pose_config(tmp_path, 30)), trials=10)
    run_campaign(campaign, tmp_path / "run", progress=False)
    with TrialStore.open(tmp_path / "run" / DB_NAME) as store:
        before = store.fingerprint()
        with store.db:
            store.db.execute("UPDATE trials SET rotvec_z = rotvec_z + 1e-9 WHERE trial_id = 3")
        assert store.fingerprint() != before


def test_a_campaign_with_an_unknown_policy_or_judge_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="unknown policy 'nosuch'"):
        replace(CampaignSpec.load(config(tmp_path)), policy="nosuch:x")
    with pytest.raises(ConfigError, match="no learner provides privileged 'no-such-truth'"):
        replace(CampaignSpec.load(config(tmp_path)), judge="no-such-truth")


@pytest.mark.slow
def test_the_fingerprint_command_reproduces_the_demo_campaigns_print(tmp_path):
    """`selfsup-grasp fingerprints` (the refactors' check of every kind of result) run for its
    first print, from nothing through the command line: the demo campaign's."""
    import json
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", "fingerprints", str(tmp_path / "work"),
                          "--first", "1", "--out", str(tmp_path / "prints.json")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    prints = json.loads((tmp_path / "prints.json").read_text())
    assert list(prints) == ["demo campaign, 40 trials"] and prints["demo campaign, 40 trials"] in DEMO_40_FINGERPRINTS
