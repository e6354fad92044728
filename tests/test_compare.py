"""The comparison, end to end on a tiny file: cached episodes, the report's numbers against the
stored attempts, and the page as a person sees it in headless Chromium."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess

import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.pipeline.compare import CompareSpec, run_comparison, slug

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

TINY = """
name = "tiny comparison"
thumbnails = 2

[[policies]]
name = "random planar"
spec = "random"

[[policies]]
name = "random SE(3)"
spec = "random-pose"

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


def test_a_missing_path_is_named(tmp_path):
    (tmp_path / "bad.toml").write_text(TINY.replace('spec = "random"', 'spec = "cnn:{stage0}"'))
    spec = CompareSpec.load(tmp_path / "bad.toml")
    with pytest.raises(ConfigError, match=r"names 'stage0', which \[paths\] lacks"):
        run_comparison(spec, tmp_path / "out", progress=False)


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def test_the_page_in_headless_chromium(comparison, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium; .ci/run does): the report page "
                    "was not opened in a browser")
    _, out = comparison
    page = (out / "report.html").resolve().as_uri()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000"]
    dom = subprocess.run([browser, *flags, "--dump-dom", page], capture_output=True, text=True, timeout=120).stdout
    loaded, total = map(int, re.search(r'data-images="(\d+)/(\d+)"', dom).groups())
    pictures = len(list((out / "pictures").rglob("*.png")))
    assert total == 1 + pictures and pictures >= 4 and loaded == total  # the chart and every attempt picture
    assert dom.count("<tr>") >= 1 + 4 + 1 + 4 and 'class="main"' in dom and "random SE(3)" in dom
    shot = tmp_path / "report.png"
    subprocess.run([browser, *flags, f"--screenshot={shot}", "--window-size=1300,1800", page], capture_output=True,
                   timeout=120)
    assert shot.read_bytes()[:4] == b"\x89PNG" and shot.stat().st_size > 20_000


@pytest.mark.parametrize("pool", ["2 workers", "ray"])
def test_any_pool_gives_the_same_episodes(comparison, tmp_path, pool, request):
    """Episodes run on the pool (2 local processes, or Ray actors) equal those run in this process."""
    from selfsup_grasp.pipeline.workers import Pool

    spec, out = comparison
    if pool == "ray":
        request.getfixturevalue("ray_local")
    run_comparison(spec, tmp_path / "out", progress=False, pool=Pool(2, "ray" if pool == "ray" else "local"))
    for cell in sorted((out / "cells").rglob("*.json")):
        other = tmp_path / "out" / cell.relative_to(out)
        episode, same = json.loads(cell.read_text())["episode"], json.loads(other.read_text())["episode"]
        for record in (episode, same):
            for attempt in record["attempts"]:
                attempt.pop("processing_ms"), attempt.pop("inference_ms")
        assert same == episode, cell
    assert (tmp_path / "out" / "comparison.md").read_text() != ""
