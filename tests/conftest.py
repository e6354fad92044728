import contextlib
import io
from types import SimpleNamespace

import pytest

from selfsup_grasp.sim.scene import SceneSpec, World


@pytest.fixture(scope="module")
def world():
    """One PyBullet world shared by a test module (each scene load resets the simulation)."""
    w = World(SceneSpec.load("random_train5"))
    yield w
    w.close()


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray for every test of the Ray backend (each start costs ~10 s); the pool uses
    a Ray that is already up and leaves it running. Its workers can import the test modules
    (workers defined in a test travel by name)."""
    import os
    from pathlib import Path

    ray = pytest.importorskip("ray")
    path = os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def cli():
    """Runs a command in this process, as `subprocess.run` would report it (returncode, stdout,
    stderr): tests/test_cli.py and the SIGKILL tests run commands as processes of their own."""
    from selfsup_grasp.cli import main

    def run(*args: str) -> SimpleNamespace:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exit:  # argparse refuses bad arguments by exiting, code 2
                code = exit.code
        return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())

    return run
