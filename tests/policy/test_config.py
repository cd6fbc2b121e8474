import pytest

from motionfield.config import ConfigError, load, validate
from motionfield.policy.config import HEAD_NAMES, PolicyConfig, model_dir


def test_head_names_match_registry():
    from motionfield.policy.model import HEADS

    assert sorted(HEAD_NAMES) == HEADS.names()


@pytest.mark.parametrize("preset", ["smoke", "tiny", "small", "paper"])
def test_presets_validate_with_every_variant(preset):
    p = load(preset=preset).policy
    assert p.height % p.model.multiple == 0 and p.width % p.model.multiple == 0
    for v in p.variants:
        validate({"policy": {"variant": v, **_as_dict(p, drop=("variant",))}}).policy.effective()


def _as_dict(p, drop=()):
    from motionfield.config import to_dict

    return {k: v for k, v in to_dict(p).items() if k not in drop}


def test_variant_overrides_apply_and_name_the_folder():
    p = PolicyConfig(variant="no_masked_noise", task="push", head="diffusion")
    e = p.effective()
    assert p.diffusion.masked_noise and not e.diffusion.masked_noise
    assert e.variant == "no_masked_noise"
    assert e.model_dir() == model_dir("models/policy", "push", "estimator", "diffusion", "no_masked_noise")
    assert e.model_dir() == "models/policy/push/estimator/diffusion-no_masked_noise"
    nm = PolicyConfig(variant="no_mask_aug").effective()
    assert nm.augment.mask is False and nm.diffusion.masked_noise


@pytest.mark.parametrize("policy, needle", [
    ({"head": "vae"}, "policy.head='vae'"),
    ({"variant": "nope"}, "policy.variant='nope'"),
    ({"height": 50}, "policy.height/width"),
    ({"diffusion": {"inference_steps": 0}}, "policy.diffusion.inference_steps=0"),
    ({"optim": {"epochs": 3}}, "policy.optim.steps"),
    ({"augment": {"mask_prob": 1.5}}, "policy.augment.mask_prob=1.5"),
    ({"variants": {"bad": ["diffusion.nonsense=1"]}}, "unknown key policy.diffusion.nonsense"),
    ({"variants": {"bad": ["task=push"]}}, "cannot change"),
    ({"task_overrides": {"track": ["rigid.nonsense=1"]}}, "policy.task_overrides.track"),
    ({"task_overrides": {"track": ["labeler=oracle"]}}, "cannot change"),
    ({"task_overrides": {"track": ["rigid.tilt"]}}, "'dotted.key=value'"),
    ({"optim": {"lr": "fast"}}, "policy.optim.lr"),
    ({"nonsense": 1}, "policy.nonsense"),
])
def test_bad_values_fail_with_one_line(policy, needle):
    with pytest.raises(ConfigError) as e:
        validate({"policy": policy})
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_command_line_variant_definition():
    cfg = load(["policy.variant=slow", "+policy.variants.slow=['optim.lr=1e-5']"], preset="smoke")
    assert cfg.policy.effective().optim.lr == pytest.approx(1e-5)


def test_task_overrides_apply_to_their_task_only_and_before_the_variant():
    ov = {"track": ["rigid.tilt=false", "augment.mask=true", "optim.lr=2e-4"]}
    tr = PolicyConfig(task="track", variant="no_mask_aug", task_overrides=ov).effective()
    assert tr.rigid.tilt is False and tr.optim.lr == pytest.approx(2e-4)
    assert tr.augment.mask is False          # the variant's override comes last
    assert tr.task == "track" and tr.variant == "no_mask_aug" and tr.task_overrides == ov
    ro = PolicyConfig(task="rotate", task_overrides=ov)
    assert ro.effective() is ro and ro.rigid.tilt is True
    with pytest.raises(ConfigError, match=r"^policy\.task_overrides\.track: .*optim\.lr"):
        PolicyConfig(task="track", task_overrides={"track": ["optim.lr=fast"]}).effective()
    with pytest.raises(ConfigError, match=r"^policy\.task_overrides\.track: policy\.horizon=0"):
        PolicyConfig(task="track", variant="no_mask_aug", task_overrides={"track": ["horizon=0"]}).effective()


def test_task_overrides_are_checked_at_load():
    with pytest.raises(ConfigError, match="policy.task_overrides='trak': unknown task"):
        load(["+policy.task_overrides.trak=['rigid.tilt=true']"], preset="smoke")
    with pytest.raises(ConfigError, match=r"policy\.task_overrides\.push: policy\.horizon=0"):
        load(["+policy.task_overrides.push=['horizon=0']"], preset="smoke")
    assert load(["+policy.task_overrides.push=['horizon=2']"], preset="smoke").policy.task_overrides == {
        "push": ["horizon=2"]}


def test_small_preset_keeps_the_tilt_on_track_only_in_its_own_unit():
    from dataclasses import replace

    p = load(preset="small").policy
    tilt = {t: replace(p, task=t).effective().rigid.tilt for t in ("rotate", "track", "push", "wrench", "insert")}
    assert tilt == {"rotate": False, "track": True, "push": False, "wrench": False, "insert": False}
    # the pen's pitch counts in the yaw's 5-deg unit, not the 0.5 deg that keeps the other tasks' tilt noise out
    unit = {t: replace(p, task=t).effective().rigid.rotation_unit_deg for t in ("rotate", "track")}
    assert unit == {"rotate": 0.5, "track": 5.0}
    assert replace(p, task="wrench").effective().train_augment().mirror_prob == 0.0
    assert replace(p, task="push").effective().train_augment().mirror_prob == 0.5


def test_full_variant_is_identity():
    p = PolicyConfig()
    assert p.effective() is p and p.model_name == "gaussian-full"


def test_dvc_matrix_matches_the_config():
    """dvc.yaml's train_policy outs are model_dir() of their matrix items; every planned policy is valid."""
    import yaml

    from motionfield.config import REPO_ROOT, load

    st = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]["train_policy"]
    assert st["matrix"] == {"task": "${pipeline.tasks}", "policy": "${pipeline.policies}"}
    assert st["outs"] == [model_dir("models/policy", "${item.task}", "${item.policy.labeler}",
                                    "${item.policy.head}", "${item.policy.variant}")]
    assert "policy.variant=${item.policy.variant}" in st["cmd"]
    assert "policy" in st["params"]
    assert "data/labels/${item.task}/${item.policy.labeler}" in st["deps"]
    for preset in ("smoke", "tiny", "small", "paper"):
        cfg = load(preset=preset)
        for spec in cfg.pipeline.policies:
            assert spec.head in HEAD_NAMES
            assert spec.variant == "full" or spec.variant in cfg.policy.variants
