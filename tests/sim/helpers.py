"""Small scenes for the camera and sensor tests: the base scene plus one body, holder parked out of view."""
import numpy as np

from motionfield.sim.scene import add_box, add_holder, base_spec
from motionfield.sim.world import World

PARKED = np.array([[1.0, 0, 0, 0.5], [0, 1.0, 0, 0], [0, 0, 1.0, 3.0], [0, 0, 0, 1.0]])


def world_with_box(sim_cfg, size_full, rgba=(0.8, 0.2, 0.2, 1.0)) -> World:
    """A World whose only relevant object is a static box named "box" (moved with ``World.place``)."""
    rng = np.random.default_rng(0)
    spec = base_spec(sim_cfg, rng)
    add_holder(spec, sim_cfg.physics)
    body = spec.worldbody.add_body(name="box", pos=[0.5, 0.0, 0.0])
    add_box(body, size_full, rgba=list(rgba))
    return World(spec, sim_cfg, {"box": "box"})
