"""The comparison, end to end on a tiny file: cached episodes, the report's numbers against the
stored attempts, and the page as a person sees it in headless Chromium."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.resources import resolve
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.pipeline.compare import CompareSpec, cell_key, run_comparison, slug

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

RANDOM_POLICIES = """
[[policies]]
name = "random planar"
spec = "random"

[[policies]]
name = "random SE(3)"
spec = "random-pose"
"""

TINY = """
name = "tiny comparison"
thumbnails = 2
""" + RANDOM_POLICIES + """
[[tables]]
scene = "exact_box_cylinder"
runs = 1
seed = 7000

[[tables]]
scene = "random_test1"
runs = 2
seed = 5000
kind = "single"
"""

TINY_GIGA = """
name = "tiny GIGA protocol"
rule = "giga"
thumbnails = 2
ceiling_points = 1
ceiling_tilted = 4
""" + RANDOM_POLICIES + """
[[tables]]
scene = "pile_test"
runs = 2
seeds = 2
seed = 9000

[[tables]]
scene = "packed_test"
runs = 1
seeds = 2
seed = 9000
"""


@pytest.fixture(scope="module")
def giga(tmp_path_factory):
    root = tmp_path_factory.mktemp("giga")
    (root / "giga.toml").write_text(TINY_GIGA)
    spec = CompareSpec.load(root / "giga.toml")
    run_comparison(spec, root / "out", progress=False, pool=2)
    return spec, root / "out"


def _episodes(out, method: str, scene: str) -> list[dict]:
    cells = sorted((out / "cells" / slug(method)).glob(f"{scene}_*_clutter/*.json"), key=lambda c: int(c.stem))
    return [json.loads(c.read_text())["episode"] for c in cells]


def test_giga_rounds_end_as_vgn_ends_them(giga):
    """A round ends at a clear table, when no grasp is found, or at the second failure in a row."""
    _, out = giga
    ends = []
    for method in ("random planar", "random SE(3)"):
        for scene, rounds in (("pile_test", 4), ("packed_test", 2)):
            episodes = _episodes(out, method, scene)
            assert len(episodes) == rounds
            for e in episodes:
                ends.append(e["end"])
                outcomes = [a["success"] for a in e["attempts"] if a["executed"]]
                pairs = [not a and not b for a, b in zip(outcomes, outcomes[1:])]
                if e["end"] == "consecutive failures":
                    assert pairs[-1] and not any(pairs[:-1]), outcomes
                else:
                    assert e["end"] in ("cleared", "nothing to grasp") and not any(pairs), (e["end"], outcomes)
    assert "consecutive failures" in ends


def test_giga_table_pools_each_seed(giga):
    """GSR and DR of each seed pool its rounds (GIGA's code); the table gives mean +- std."""
    _, out = giga
    rows = {(r["table"].split(" (")[0], r["method"]): r for r in csv.DictReader(open(out / "giga.csv"))
            if not r["method"].startswith("ceiling")}
    assert len(rows) == 4
    for (scene, method), row in rows.items():
        episodes = _episodes(out, method, scene)
        half = len(episodes) // 2
        gsr, dr = [], []
        for group in (episodes[:half], episodes[half:]):
            executed = [a for e in group for a in e["attempts"] if a["executed"]]
            gsr.append(100 * sum(a["success"] for a in executed) / max(1, len(executed)))
            dr.append(100 * sum(e["objects"] - e["objects_left"] - e["fell_off"] for e in group)
                      / sum(e["objects"] for e in group))
        assert row["GSR % (mean +- std over seeds)"] == f"{np.mean(gsr):.1f} +- {np.std(gsr):.1f}"
        assert row["DR % (mean +- std over seeds)"] == f"{np.mean(dr):.1f} +- {np.std(dr):.1f}"
        tilts = [a["approach_tilt_deg"] for e in episodes for a in e["attempts"] if a["success"]]
        assert row["successes from the side (approach tilted > 30 deg)"] == (
            f"{sum(t > 30 for t in tilts)} / {len(tilts)}" if tilts else "-")
    assert (out / "tilt.png").read_bytes()[:4] == b"\x89PNG"


def test_the_ceiling_is_swept_on_the_rounds_the_methods_met(giga):
    """Each clutter table's ceiling rows (planar, then SE(3): planar or tilted) sweep the first
    scene of the very rounds every method met (the same objects placed), and each method's DR is
    given as a share of the widest, seed by seed."""
    _, out = giga
    rows = list(csv.DictReader(open(out / "giga.csv")))
    share_column = "DR as % of the ceiling (the widest swept; mean +- std over seeds)"
    for scene, rounds in (("pile_test", 4), ("packed_test", 2)):
        mine = [r for r in rows if r["table"].startswith(scene)]
        planar, se3 = [r for r in mine if r["method"].startswith("ceiling")]
        assert (planar, se3) == tuple(mine[-2:]) and "planar" in planar["method"] and "SE(3)" in se3["method"]
        swept = [json.loads(c.read_text()) for c in
                 sorted((out / "cells" / "ceiling").glob(f"{scene}_*_clutter/*.json"), key=lambda c: int(c.stem))]
        assert len(swept) == rounds and all(0 <= s["planar"] <= s["any_pose"] <= s["objects"] for s in swept)
        groups = [swept[:rounds // 2], swept[rounds // 2:]]

        def ceiling_dr(which: str) -> np.ndarray:
            return np.array([100 * sum(s[which] for s in g) / sum(s["objects"] for s in g) for g in groups])

        for row, which in ((planar, "planar"), (se3, "any_pose")):
            dr = ceiling_dr(which)
            assert row["DR % (mean +- std over seeds)"] == f"{dr.mean():.1f} +- {dr.std():.1f}"
        for method in ("random planar", "random SE(3)"):
            episodes = _episodes(out, method, scene)
            assert [e["objects"] for e in episodes] == [s["objects"] for s in swept]
            dr = np.array([100 * sum(e["objects"] - e["objects_left"] - e["fell_off"] for e in g)
                           / sum(e["objects"] for e in g) for g in (episodes[:rounds // 2], episodes[rounds // 2:])])
            share = 100 * dr / ceiling_dr("any_pose")
            row = next(r for r in mine if r["method"] == method)
            assert row[share_column] == f"{share.mean():.1f} +- {share.std():.1f}"
    table = (out / "comparison.md").read_text()
    assert table.count("ceiling, planar") == 2 and table.count("ceiling, SE(3)") == 2


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    (root / "tiny.toml").write_text(TINY)
    spec = CompareSpec.load(root / "tiny.toml")
    run_comparison(spec, root / "out", progress=False)
    return spec, root / "out"


def test_the_report_says_what_the_stored_attempts_say(comparison):
    spec, out = comparison
    with open(out / "comparison.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    for row in rows:
        scene, kind = row["table"].split(" (")[0], "single" if "single" in row["table"] else "clutter"
        cells = sorted((out / "cells" / slug(row["method"])).glob(f"{scene}_*_{kind}/*.json"))
        assert cells
        episodes = [json.loads(c.read_text())["episode"] for c in cells]
        attempts = [a for e in episodes for a in e["attempts"] if a["executed"]]
        if kind == "clutter":
            assert row["success"] == str(Rate(sum(a["success"] for a in attempts), len(attempts)))
            removed = sum(e["objects"] - e["objects_left"] - e["fell_off"] for e in episodes)
            assert row["completion"] == str(Rate(removed, sum(e["objects"] for e in episodes)))
        else:  # one grasp per scene: successes / scenes
            assert len(episodes) == 2 and all(len(e["attempts"]) == 1 for e in episodes)
            assert row["success"] == str(Rate(sum(a["success"] for a in attempts), len(episodes)))
    assert sum(r["paired vs best"] == "best" for r in rows) == 2
    taxonomy = list(csv.DictReader(open(out / "taxonomy.csv")))
    assert all(int(t["attempts"]) == sum(int(v.split(" ")[0]) for k, v in t.items()
                                         if k not in ("table", "method", "attempts")) for t in taxonomy)


def test_a_rerun_reuses_every_episode(comparison):
    spec, out = comparison
    cells = sorted((out / "cells").rglob("*.json"))
    stamps = [c.stat().st_mtime_ns for c in cells]
    run_comparison(spec, out, progress=False)
    assert [c.stat().st_mtime_ns for c in cells] == stamps


def test_a_model_refit_in_the_same_place_is_a_new_cell(comparison, tmp_path):
    """A cell's key holds the content of the files and folders its policy loads: a model file
    or a folder of fitted baselines rewritten in place makes its cells stale."""
    spec, _ = comparison
    table = spec.tables[0]
    folder, model = tmp_path / "baselines", tmp_path / "model.pt"
    folder.mkdir()
    (folder / "svm.pkl").write_bytes(b"first fit")
    model.write_bytes(b"first net")
    keys = [cell_key(spec, f"svm:{folder}", table), cell_key(spec, f"cnn:{model}", table)]
    assert None not in keys[0]["files"] + keys[1]["files"]
    (folder / "svm.pkl").write_bytes(b"second fit")
    model.write_bytes(b"second net")
    assert cell_key(spec, f"svm:{folder}", table) != keys[0] and cell_key(spec, f"cnn:{model}", table) != keys[1]
    assert cell_key(spec, "random", table)["files"] == []


def test_an_edited_scene_file_is_a_new_cell(comparison, tmp_path):
    """A cell's key holds its scene file's content, not only its name: an edited scene makes
    the episodes (and a table's cells) made on it stale."""
    spec, _ = comparison
    scene = tmp_path / "scene.toml"
    scene.write_text(resolve("envs", "random_test1").read_text())
    table = replace(spec.tables[0], scene=str(scene))
    before = cell_key(spec, "random", table)
    scene.write_text(scene.read_text().replace("max_attempts", "# edited\nmax_attempts"))
    assert cell_key(spec, "random", table) != before


def test_a_missing_path_is_named(tmp_path):
    (tmp_path / "bad.toml").write_text(TINY.replace('spec = "random"', 'spec = "cnn:{stage0}"'))
    spec = CompareSpec.load(tmp_path / "bad.toml")
    with pytest.raises(ConfigError, match=r"names 'stage0', which \[paths\] lacks"):
        run_comparison(spec, tmp_path / "out", progress=False)


def test_ceiling_frames_name_where_they_come_from(tmp_path):
    (tmp_path / "frames.toml").write_text(TINY.replace('name = ', 'ceiling_points = 1\nceiling_frames = 4\nname = ', 1))
    with pytest.raises(ConfigError, match="ceiling_frames = 4 needs ceiling_frames_from"):
        CompareSpec.load(tmp_path / "frames.toml")


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.mark.parametrize("which", ["comparison", "giga"])
def test_the_page_in_headless_chromium(which, tmp_path, request):
    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium; .ci/run does): the report page "
                    "was not opened in a browser")
    _, out = request.getfixturevalue(which)
    page = (out / "report.html").resolve().as_uri()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000"]
    dom = subprocess.run([browser, *flags, "--dump-dom", page], capture_output=True, text=True, timeout=120).stdout
    loaded, total = map(int, re.search(r'data-images="(\d+)/(\d+)"', dom).groups())
    pictures = (out / "report.html").read_text().count('src="pictures/')
    charts = 2 if which == "giga" else 1  # the bars (and GIGA's: the tilt histogram)
    assert total == charts + pictures and pictures >= 4 and loaded == total  # every chart and attempt picture
    assert dom.count("<tr>") >= 1 + 4 + 1 + 4 and 'class="main"' in dom and "random SE(3)" in dom
    assert ('class="giga"' in dom) == (which == "giga")
    shot = tmp_path / "report.png"
    subprocess.run([browser, *flags, f"--screenshot={shot}", "--window-size=1300,1800", page], capture_output=True,
                   timeout=120)
    assert shot.read_bytes()[:4] == b"\x89PNG" and shot.stat().st_size > 20_000


@pytest.mark.parametrize("pool", ["2 workers", "ray"])
def test_any_pool_gives_the_same_episodes(comparison, tmp_path, pool, request, monkeypatch):
    """Episodes run on the pool (2 local processes, one SIGKILLed on the comparison's second
    task; or Ray actors, whose deaths test_workers, the campaign and the label set cover at a
    minute each) equal those run in this process."""
    from selfsup_grasp.pipeline.workers import KILL_TASK, Pool

    if pool != "ray":
        monkeypatch.setenv(KILL_TASK, "1")
    spec, out = comparison
    if pool == "ray":
        request.getfixturevalue("ray_local")
    run_comparison(spec, tmp_path / "out", progress=False, pool=Pool(2, "ray" if pool == "ray" else "local"))
    _assert_same_episodes(out, tmp_path / "out")
    assert (tmp_path / "out" / "comparison.md").read_text() != ""


def test_a_policy_is_built_once_for_all_its_tables(comparison, tmp_path, monkeypatch):
    """The comparison's tasks are one list, policy by policy: a process builds each policy (loads
    its model) once, whatever the tables, and gets the same episodes."""
    from selfsup_grasp.pipeline import robot_tests
    from selfsup_grasp.policies.registry import PolicySpec

    built: list[str] = []
    build = PolicySpec.build
    monkeypatch.setattr(PolicySpec, "build", lambda self: built.append(self.text) or build(self))
    robot_tests._SHARED_POLICIES.clear()
    spec, out = comparison
    run_comparison(spec, tmp_path / "out", progress=False, pool=1)
    assert sorted(built) == sorted(p.spec for p in spec.policies) and len(spec.tables) == 2
    _assert_same_episodes(out, tmp_path / "out")


def _assert_same_episodes(out, other) -> None:
    """Every episode cell of `out` is in `other`, the same but for its timings."""
    cells = sorted((out / "cells").rglob("*.json"))
    assert cells
    for cell in cells:
        episode, same = (json.loads(p.read_text())["episode"] for p in (cell, other / cell.relative_to(out)))
        for record in (episode, same):
            for attempt in record["attempts"]:
                attempt.pop("processing_ms"), attempt.pop("inference_ms")
        assert same == episode, cell


def test_a_model_refit_in_place_is_built_again(tmp_path, monkeypatch):
    """A process keeps a built policy for its next job only while what it loads is unchanged."""
    from selfsup_grasp.pipeline.robot_tests import shared_policy
    from selfsup_grasp.policies.registry import PolicySpec, parse_spec

    model = tmp_path / "model.pt"
    model.write_bytes(b"first net")
    monkeypatch.setattr(PolicySpec, "build", lambda self: object())
    spec = parse_spec(f"cnn:{model}")
    first = shared_policy(spec)
    assert shared_policy(spec) is first
    model.write_bytes(b"second net")
    assert shared_policy(spec) is not first
