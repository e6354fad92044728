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
