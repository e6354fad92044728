"""A regular (non-editable) wheel works from any folder: the env, named scenes and experiments, collect."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # builds and installs a wheel: `make test-fast` leaves it out

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, str]:
    """The wheel built from this checkout, installed alone into a fresh folder; an environment
    whose Python finds selfsup_grasp there first (its dependencies come from this venv)."""
    root = tmp_path_factory.mktemp("wheel")
    # Built from a copy: a build in place rewrites the checkout's selfsup_grasp.egg-info, whose
    # entry points every process started from the checkout reads (a half-written one hides the
    # learners' plugins from a test running beside this one), and leaves build/lib behind, where a
    # moved module would linger into the next wheel.
    source = root / "source"
    shutil.copytree(REPO, source, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".ruff_cache"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(root / "dist"), str(source)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    wheel = next((root / "dist").glob("selfsup_grasp-*.whl"))
    target = root / "site"
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                              str(wheel)], capture_output=True, text=True)
    assert install.returncode == 0, install.stderr
    return dict(os.environ, PYTHONPATH=str(target), PATH=f"{target / 'bin'}{os.pathsep}{os.environ['PATH']}")


def run(code_or_args, env, cwd: Path) -> subprocess.CompletedProcess:
    args = [sys.executable, "-c", code_or_args] if isinstance(code_or_args, str) else code_or_args
    return subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=300)


def test_the_wheel_carries_the_env_scenes_and_experiments(installed, tmp_path):
    result = run("""
import gymnasium as gym, numpy as np, selfsup_grasp
from selfsup_grasp.core.resources import shipped_names
from selfsup_grasp.pipeline.campaign import CampaignSpec
from selfsup_grasp.sim.scene import SceneSpec
assert 'site' in selfsup_grasp.__file__, selfsup_grasp.__file__
env = gym.make("selfsup_grasp/TabletopGrasp-v0")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0], np.float32))
assert isinstance(info["success"], bool)
env.close()
scenes, experiments = shipped_names("envs"), shipped_names("experiments")
for name in scenes:
    SceneSpec.load(name)
assert "random_train5" in scenes and "demo" in experiments and "ablations/methods" in experiments
CampaignSpec.load("demo"); CampaignSpec.load("experiments/novel_test.toml")
print(len(scenes), len(experiments))
""", installed, tmp_path)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.split()[0]) >= 7


def test_the_installed_command_collects_by_name_and_by_path(installed, tmp_path):
    result = run(["selfsup-grasp", "collect", "demo", "--out", "by_name", "--trials", "20", "--workers", "1",
                  "--quiet"], installed, tmp_path)
    assert result.returncode == 0, result.stderr
    assert "+20 trials" in result.stdout and (tmp_path / "by_name" / "trials.sqlite").is_file()
    mine = tmp_path / "mine.toml"
    mine.write_text('name = "mine"\nscene = "random_train1"\ntrials = 5\ntrials_per_scene = 5\n')
    result = run(["selfsup-grasp", "collect", str(mine), "--out", "by_path", "--quiet"], installed, tmp_path)
    assert result.returncode == 0, result.stderr
    result = run(["selfsup-grasp", "collect", "no_such_campaign", "--out", "x"], installed, tmp_path)
    assert result.returncode == 2 and "no shipped experiment of that name" in result.stderr
