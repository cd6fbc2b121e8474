import dataclasses
from pathlib import Path

import pytest
import yaml

from motionfield import config as C
from motionfield.estimator import augment as A
from motionfield.estimator.config import TRANSFORM_FIELDS, AugmentConfig, EstimatorConfig


def test_every_transform_block_has_a_registered_transform_and_back():
    inst = AugmentConfig()
    fields = [f.name for f in dataclasses.fields(AugmentConfig) if dataclasses.is_dataclass(getattr(inst, f.name))]
    assert set(TRANSFORM_FIELDS) == set(A.TRANSFORMS) == set(fields) - {"track_end_depth"}  # the final step


def _keys(d, prefix=""):
    out = set()
    for k, v in d.items():
        out.add(prefix + k)
        if isinstance(v, dict):
            out |= _keys(v, prefix + k + ".")
    return out


def test_default_yaml_lists_every_field_and_equals_the_dataclass_defaults():
    from omegaconf import OmegaConf

    y = yaml.safe_load((Path(C.CONF_DIR) / "estimator" / "default.yaml").read_text())
    d = OmegaConf.to_container(OmegaConf.structured(EstimatorConfig))
    assert _keys(y) == _keys(d)
    assert y == d


@pytest.mark.parametrize("preset", ["smoke", "tiny", "paper"])
def test_presets_validate(preset):
    cfg = C.load(preset=preset)
    assert cfg.estimator.model.base_channels % cfg.estimator.model.group_size == 0


@pytest.fixture(scope="module")
def composed():
    return C.compose(preset="smoke")


@pytest.mark.parametrize("key, value, needle", [
    ("estimator.intrinsics_map", "polar", "estimator.intrinsics_map='polar'"),
    ("estimator.augment.depth_white.prob", 1.5, "estimator.augment.depth_white.prob=1.5"),
    ("estimator.augment.depth_mask_iter.area", [0.2, 0.1], "estimator.augment.depth_mask_iter.area"),
    ("estimator.model.base_channels", 12, "estimator.model.base_channels=12"),
    ("estimator.model.separate_up_blocks", 9, "estimator.model.separate_up_blocks=9"),
    ("estimator.optim.lr", 0.0, "estimator.optim.lr=0"),
    ("estimator.norm.flow_scaling", "metres", "estimator.norm.flow_scaling='metres'"),
    ("estimator.augment.depth_white.sigma", 1.0, "sigma"),
])
def test_bad_values_fail_with_one_line(composed, key, value, needle):
    from omegaconf import OmegaConf

    cfg = composed.copy()
    OmegaConf.set_struct(cfg, False)
    OmegaConf.update(cfg, key, value, force_add=True)
    with pytest.raises(C.ConfigError) as e:
        C.validate(cfg)
    assert needle in str(e.value) and "\n" not in str(e.value)
