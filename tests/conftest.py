import pytest

from selfsup_grasp.sim.scene import SceneSpec, World


@pytest.fixture(scope="module")
def world():
    """One PyBullet world shared by a test module (each scene load resets the simulation)."""
    w = World(SceneSpec.load("random_train5"))
    yield w
    w.close()
