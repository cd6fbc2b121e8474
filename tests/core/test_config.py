from pathlib import Path

import pytest
import yaml

from motionfield import config as C


def test_presets_compose_and_validate():
    for preset in ("smoke", "tiny", "small", "ablations", "paper"):
        cfg = C.load(preset=preset)
        assert cfg.run.preset == preset


def test_ablations_preset_is_tiny_plus_every_ablation():
    tiny, abl = C.load(preset="tiny"), C.load(preset="ablations")
    assert tiny.pipeline.imaps == [] and tiny.pipeline.methods == ["ours", "direct"]
    assert abl.pipeline.imaps == abl.eval_estimator.ablation.variants == ["full", "coords", "inv_focal", "none"]
    assert set(abl.pipeline.methods) > set(tiny.pipeline.methods)
    assert abl.estimator == tiny.estimator and abl.demos == tiny.demos
    # the paper's heads at the tiny scale: ours / direct with diffusion and the whole-field output
    from dataclasses import replace

    assert abl.policy == replace(tiny.policy, output="field", head="diffusion")
    assert tiny.policy.head == "gaussian"            # a standalone train_policy trains what `evaluate` loads
    assert tiny.evaluate.methods["ours"].head == "gaussian" and abl.evaluate.methods["ours"].head == "diffusion"
    assert abl.evaluate.methods["direct"].head == "diffusion"


def test_committed_params_equal_default_composition(tmp_path):
    """`dvc repro` uses params.yaml; it must equal what `dvc exp run` composes from conf/."""
    out = C.dump_params(tmp_path / "params.yaml")
    assert yaml.safe_load(out.read_text()) == yaml.safe_load(C.PARAMS_FILE.read_text()), (
        "params.yaml is stale: run `python -m motionfield.config dump-params`")


def test_params_yaml_is_a_valid_config():
    cfg = C.validate(yaml.safe_load(C.PARAMS_FILE.read_text()))
    assert cfg.run.preset == "tiny"


@pytest.mark.parametrize("override, needle", [
    ("+run.nonsense=1", "run.nonsense"),
    ("+nonsense=1", "nonsense"),
    ("run.seed=-1", "run.seed=-1"),
    ("run.seed=abc", "run.seed"),
    ("run.device=tpu", "run.device='tpu'"),
    ("run.no_such_key=1", "no_such_key"),          # Hydra's own composition errors
    ("run.seed", "run.seed"),                      # an override without a value
])
def test_bad_values_fail_with_one_line_naming_the_key(override, needle):
    with pytest.raises(C.ConfigError) as e:
        C.load([override], preset="smoke")
    msg = str(e.value)
    assert needle in msg and "\n" not in msg


def test_roundtrip_dict():
    cfg = C.load(preset="smoke")
    assert C.from_dict(C.to_dict(cfg)) == cfg


def test_every_group_has_a_default_yaml():
    conf = Path(C.CONF_DIR)
    for name in C.groups():
        assert (conf / name / "default.yaml").exists(), f"conf/{name}/default.yaml missing"
