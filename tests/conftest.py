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
    a Ray that is already up and leaves it running."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
