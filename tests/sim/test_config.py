"""The sim / demos / waving configs: presets compose; bad values fail with one line naming the key."""
import pytest

from motionfield.config import ConfigError, load, to_dict
from motionfield.sim.config import CameraConfig, PhysicsConfig, SensorConfig, SimConfig
from motionfield.sim.tasks.insert import InsertConfig
from motionfield.sim.tasks import TASKS


def test_tiny_preset_is_the_default_config():
    assert to_dict(load(preset="tiny").sim) == to_dict(SimConfig())


def test_every_task_has_a_config_and_demo_count():
    cfg = load(preset="tiny")
    for name, cls in TASKS.items():
        assert isinstance(getattr(cfg.sim.tasks, name), cls.config_cls)
        assert cfg.demos.num_demos[name] >= 1


@pytest.mark.parametrize("override, needle", [
    ("demos.task=fly", "demos.task='fly'"),
    ("waving.shapes=[box,teapot]", "waving.shapes='teapot'"),
    ("+sim.tasks.rotate.colour=red", "colour"),
    ("sim.layout_yaw_deg=[30.0,-30.0]", "sim.layout_yaw_deg"),
])
def test_bad_values_fail_with_one_line(override, needle):
    with pytest.raises(ConfigError) as e:
        load([override], preset="smoke")
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("build, needle", [
    (lambda: SensorConfig(flying_prob=2.0), "sim.sensor.flying_prob=2.0"),
    (lambda: PhysicsConfig(contact_timeconst=0.05), "sim.physics.contact_timeconst=0.05"),
    (lambda: CameraConfig(fovy_deg=5.0), "sim.camera.fovy_deg=5.0"),
    (lambda: InsertConfig(clearance_m=0.0), "sim.tasks.insert.clearance_m=0.0"),
    (lambda: SimConfig(fps=400.0), "sim.fps=400.0"),
])
def test_config_checks_name_the_key(build, needle):
    with pytest.raises(ConfigError) as e:
        build()
    assert str(e.value).startswith(needle)
