import mlflow
import numpy as np
import pytest

from motionfield.estimator.model import MotionFieldEstimator
from motionfield.estimator.pipeline import resume_key, run
from motionfield.simgen.shards import SimgenDataError, SimgenNotFoundError
from motionfield.stage import run_stage
from tests.estimator.fake import fake_sample, write_fake_dataset

COUNTS = {"train": 16, "val": 8, "test": 0}


@pytest.mark.slow
def test_stage_trains_writes_checkpoints_and_logs_to_mlflow(tmp_path):
    write_fake_dataset(tmp_path / "data/simgen", COUNTS)
    metrics = run_stage("train_estimator", run, ["estimator.train.figures=1"], preset="smoke", root=tmp_path)
    assert np.isfinite(metrics["val_motion_epe_mm"]) and metrics["train_steps"] == 4
    out = tmp_path / "models/estimator"
    assert sorted(p.name for p in out.iterdir()) == ["best.pt", "last.pt", "metrics.json"]
    assert not (tmp_path / "models/estimator_resume").exists()
    model = MotionFieldEstimator.load(out / "best.pt")
    from motionfield.estimator.model import read_checkpoint

    assert read_checkpoint(out / "best.pt")["data"]["height"] == 32
    s = fake_sample(np.random.default_rng(0), 32, 32)
    flow = np.concatenate([s["flow"], (s["depth1"] - s["depth0"])[None]])
    d, m = model.predict(s["depth0"], flow, s["mask"], s["K"])
    assert d.shape == (32, 32) and m.shape == (3, 32, 32) and np.isfinite(m).all()

    run_id = mlflow.search_runs(experiment_names=["motionfield"],
                                filter_string="tags.stage = 'train_estimator'").iloc[0]["run_id"]
    client = mlflow.MlflowClient()
    hist = client.get_metric_history(run_id, "train/loss")
    assert [h.step for h in hist][:2] == [1, 2] and all(np.isfinite(h.value) for h in hist)
    for key in ("train/loss_depth", "train/loss_motion", "val/motion_epe_mm", "val/depth_mae_mm"):
        assert client.get_metric_history(run_id, key), key
    arts = {a.path for a in client.list_artifacts(run_id)} | {
        a.path for d in ("estimator", "val", "augment") for a in client.list_artifacts(run_id, d)}
    assert {"estimator/best.pt", "val/epoch_001.png", "augment/transforms.png"} <= arts


def test_bad_datasets_fail_with_one_clear_error(tmp_path, smoke_cfg):
    from motionfield.stage import StageContext

    def ctx(root):
        return StageContext(stage="train_estimator", repo_root=root, out_root=root, quiet=True)

    with pytest.raises(SimgenNotFoundError, match="no simgen manifest"):
        run(smoke_cfg, ctx(tmp_path))
    write_fake_dataset(tmp_path / "v2/data/simgen", COUNTS, format_version=2)
    with pytest.raises(SimgenDataError, match="format_version 2"):
        run(smoke_cfg, ctx(tmp_path / "v2"))
    write_fake_dataset(tmp_path / "empty/data/simgen", {"train": 16, "val": 0, "test": 0})
    with pytest.raises(SimgenDataError, match="split 'val' is empty"):
        run(smoke_cfg, ctx(tmp_path / "empty"))
    assert not (tmp_path / "models").exists()


def test_resume_key_ignores_logging_knobs_but_not_content(smoke_cfg):
    import copy

    man = {"config_hash": "a", "counts": {"train": 1}}
    k = resume_key(smoke_cfg, man, 1)
    c = copy.deepcopy(smoke_cfg)
    c.estimator.train.num_workers = 3
    c.estimator.train.log_every_steps = 7
    assert resume_key(c, man, 1) == k
    c.estimator.optim.lr = 1e-5
    assert resume_key(c, man, 1) != k
    assert resume_key(smoke_cfg, {**man, "config_hash": "b"}, 1) != k
    assert resume_key(smoke_cfg, man, 2) != k


@pytest.mark.slow
def test_ablation_stage_trains_one_child_run_per_variant_in_the_paper_parameterisation(tmp_path):
    from motionfield.estimator.model import read_checkpoint
    from motionfield.estimator.pipeline import run_ablation

    write_fake_dataset(tmp_path / "data/simgen", COUNTS)
    metrics = run_stage("train_estimator_ablation", run_ablation,
                        ["eval_estimator.ablation.variants=[none,coords]", "estimator.train.figures=0"],
                        preset="smoke", root=tmp_path)
    root = tmp_path / "models/estimator_ablation"
    assert sorted(p.name for p in root.iterdir()) == ["coords", "none", "variants.json"]
    for v in ("none", "coords"):
        cfg = read_checkpoint(root / v / "best.pt")["config"]["estimator"]
        assert cfg["intrinsics_map"] == v and cfg["train"]["epochs"] == 1
        assert cfg["norm"]["flow_scaling"] == "pixels" and cfg["norm"]["motion_base"] == "none"
        assert np.isfinite(metrics[f"{v}/val_motion_epe_mm"])
    runs = mlflow.search_runs(experiment_names=["motionfield"],
                              filter_string="tags.stage = 'train_estimator_ablation'")
    assert sorted(runs["tags.intrinsics_map"].dropna()) == ["coords", "none"]
    assert runs["tags.mlflow.parentRunId"].dropna().nunique() == 1


def test_ablation_stage_without_variants_writes_only_the_folder(tmp_path):
    from motionfield.estimator.pipeline import run_ablation

    assert run_stage("train_estimator_ablation", run_ablation, ["eval_estimator.ablation.variants=[]"],
                     preset="smoke", root=tmp_path) == {}
    assert [p.name for p in (tmp_path / "models/estimator_ablation").iterdir()] == ["variants.json"]
