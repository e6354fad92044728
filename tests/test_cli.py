"""Each CLI command as a subprocess with a tiny budget."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out


def run(*args, check=True):
    return subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", *args], capture_output=True, text=True,
                          check=check, timeout=300)


def test_bench_sim_prints_figures():
    figures = json.loads(run("bench", "sim", "--scenes", "1", "--per-scene", "3", "--json").stdout)
    assert figures["attempts_per_s_reuse"] > 0 and figures["render_ms"] > 0


def test_bench_soak_samples_the_driver_and_each_worker(tmp_path):
    """A two-worker campaign under the soak: rows at its start, middle and end with the driver's
    and both workers' resident memory (what a leak would raise), written as tables too."""
    out = run("bench", "soak", "--every", "0.5", "--out", str(tmp_path / "soak"), "--", "collect", "demo",
              "--out", str(tmp_path / "c"), "--trials", "30", "--workers", "2", "--quiet").stdout
    rows = {line.split("|")[1].strip(): line.split("|")[2:-1] for line in out.splitlines() if line.startswith("| ")}
    assert {"start", "middle", "end", "peak"} <= set(rows)
    assert len(rows["middle"][2].split(" / ")) == 2 and float(rows["peak"][1]) > 50  # two workers, and a driver
    assert int(rows["end"][3]) >= 3 and int(rows["end"][4]) >= 3  # open files: stdin, stdout, stderr at least
    assert (tmp_path / "soak" / "soak.csv").is_file() and (tmp_path / "soak" / "soak_series.csv").is_file()
    failed = run("bench", "soak", check=False)
    assert failed.returncode == 2 and "name the command to run after --" in failed.stderr


def test_labels_and_picture(tmp_path):
    out = tmp_path / "noise"
    result = run("labels", "--attempts", "6", "--per-scene", "3", "--out", str(out))
    assert "label agrees with truth" in result.stdout
    assert (out / "label_noise.md").exists() and (out / "label_noise.csv").exists()
    png = tmp_path / "grasps.png"
    run("picture", "--attempts", "3", "--out", str(png))
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_bad_scene_is_a_clear_error(tmp_path):
    result = run("labels", "--scene", str(tmp_path / "missing.toml"), check=False)
    assert result.returncode == 2 and "no such scene file" in result.stderr
    result = run("labels", "--attempts", "0", check=False)
    assert result.returncode == 2 and "positive integer" in result.stderr


def test_bench_policies_prints_each_policy_with_processing_and_inference():
    out = run("bench", "policies", "--policy", "random", "--policy", "heuristic", "--decisions", "2").stdout
    lines = [line for line in out.splitlines() if line.startswith("| random |") or line.startswith("| heuristic |")]
    assert len(lines) == 2
    for line in lines:
        cells = [c.strip() for c in line.split("|")[2:-1]]
        total, _, processing, _, inference, _, mog, _ = map(float, cells[:8])
        assert total == pytest.approx(processing + inference, abs=0.11) and 0 < mog <= processing


def test_bench_policies_alone_times_each_policy_in_a_process_of_its_own():
    out = run("bench", "policies", "--policy", "heuristic", "--decisions", "2", "--alone").stdout
    line = next(line for line in out.splitlines() if line.startswith("| heuristic |"))
    cells = [c.strip() for c in line.split("|")[2:-1]]
    total, alone, ratio = float(cells[0]), float(cells[8]), float(cells[-1])
    assert alone > 0 and ratio == pytest.approx(total / alone, rel=0.05)  # the table rounds to 0.1 ms
    assert "beside others / alone" in out


def test_bench_choices_gives_each_policy_one_digest_the_same_on_a_second_run(tmp_path):
    """The same-choice check of speed work: the digest is the policy's decisions, not the run."""
    args = ("bench", "choices", "random", "heuristic", "--frames", "2", "--decisions", "3")
    first = json.loads(run(*args).stdout)
    run(*args, "--out", str(tmp_path / "again.json"))
    again = json.loads((tmp_path / "again.json").read_text())
    assert first == again and set(first) == {"random", "heuristic"}
    assert first["random"]["digest"] != first["heuristic"]["digest"] and first["random"]["actions"] == 3


def test_no_pybullet_banner_from_any_process(tmp_path):
    """Commands (and their worker processes) import the simulator quietly: the C-level
    'pybullet build time' line never reaches stdout or stderr."""
    png = tmp_path / "sheet.png"
    for args in (["--help"], ["picture", "--attempts", "1", "--out", str(tmp_path / "p.png")],
                 ["picture", "--policy", "random", "--scenes", "2", "--workers", "2", "--scene", "exact_box_cylinder",
                  "--out", str(png)]):
        result = run(*args)
        assert "pybullet build time" not in result.stdout + result.stderr, args
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_clutter_runs_a_policy_under_the_rule_asked_for(tmp_path):
    result = run("clutter", "--policy", "heuristic", "--scene", "exact_box_cylinder", "--runs", "1",
                 "--max-attempts", "2", "--max-failures", "1", "--quiet", "--out", str(tmp_path))
    rows = [line for line in result.stdout.splitlines() if line.startswith("| 0 |")]
    assert len(rows) == 1 and int(rows[0].split("|")[4]) <= 2  # attempts: within the cap asked for
    assert "cleared" in result.stdout.splitlines()[-1] and (tmp_path / "clutter_removal.md").exists()


def test_labels_pair_two_protocols_on_the_same_grasps(tmp_path):
    result = run("labels", "--scene", "random_train1", "--attempts", "2", "--per-scene", "1", "--against", "fast",
                 "--quiet", "--out", str(tmp_path))
    table = (tmp_path / "protocols.md").read_text()
    assert "| figure | standard | fast |" in table and "labels agree, standard vs fast" in table
    assert (tmp_path / "protocol_differences.md").exists() and "written:" in result.stdout
    assert "(each from its snapshot alone)" in table.splitlines()[0]
    run("labels", "--scene", "random_train1", "--attempts", "1", "--per-scene", "1", "--against", "fast",
        "--warm-contacts", "--quiet", "--out", str(tmp_path / "warm"))
    assert "(contacts warm from the attempt before)" in (tmp_path / "warm" / "protocols.md").read_text()
