import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "passive")


@pytest.fixture
def make_scene():
    """`make_scene(**overrides)`: the tests' one mini scene (tests/_scenes.py) as a validated
    Scene, any key overridden (`packing__porosity=0.3` or `**{"packing.porosity": 0.3}`)."""
    from _scenes import make_scene

    return make_scene
