"""The simgen stage end to end: shards + manifest, reader, determinism, sharding, atomicity, bad input."""
import dataclasses
import hashlib
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf

from motionfield.config import REPO_ROOT, ConfigError, load
from motionfield.simgen import pipeline
from motionfield.simgen.config import CameraConfig, MotionConfig, ObjectsConfig, SimgenConfig
from motionfield.simgen.generate import build_families
from motionfield.simgen.objects import MeshFolderError, load_mesh_folder
from motionfield.simgen.shards import (SimgenDataError, SimgenNotFoundError, merge_parts, open_split,
                                       read_manifest)
from motionfield.stage import run_stage

SMALL = ["simgen.height=16", "simgen.width=16", "simgen.num_train=10", "simgen.num_val=4", "simgen.num_test=3",
         "simgen.samples_per_shard=4", "simgen.motion.steps=3"]


def _run(root: Path, *extra: str) -> dict:
    return run_stage("simgen", pipeline.run, overrides=[*SMALL, *extra], preset="smoke", root=root)


class _Ctx:
    """A StageContext stand-in without MLflow (run_stage itself is exercised once, by a slow test)."""

    def __init__(self, root: Path):
        self.root, self.images = root, {}

    def inp(self, rel):
        return self.root / rel

    def out(self, rel):
        return self.root / rel

    def progress(self, iterable=None, **kw):
        from tqdm import tqdm
        return tqdm(iterable, disable=True, **kw)

    def log_image(self, image, name):
        self.images[name] = image


def _run_lib(root: Path, *extra: str) -> tuple[dict, _Ctx]:
    ctx = _Ctx(root)
    return pipeline.run(load([*SMALL, *extra], preset="smoke"), ctx), ctx


def _small(**kw) -> SimgenConfig:
    """The library config equal to the stage's smoke preset + SMALL."""
    return SimgenConfig(height=16, width=16, num_train=10, num_val=4, num_test=3, samples_per_shard=4,
                        motion=MotionConfig(steps=3), **kw)


def _write(out: Path, seed: int = 0, **kw) -> Path:
    """The stage without MLflow: library write_dataset."""
    sc = _small(**kw)
    pipeline.write_dataset(sc, seed, out, build_families(sc.objects))
    return out


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("simgen")
    return root, _write(root / "simgen")


def test_writes_shards_and_manifest(dataset):
    root, out = dataset
    man = read_manifest(out)
    assert man["format_version"] == 1 and man["counts"] == {"train": 10, "val": 4, "test": 3}
    assert (man["height"], man["width"]) == (16, 16)
    assert man["shards"]["train"] == ["shard_00000.npz", "shard_00001.npz", "shard_00002.npz"]
    assert man["shard_sizes"]["train"] == [4, 4, 2]
    assert man["splits"]["test"] == ["torus", "wrench", "mug"]
    assert man["families"]["0"] == "box" and len(man["config_hash"]) == 16
    assert [p.name for p in root.iterdir()] == ["simgen"]  # no temp folders left


@pytest.mark.slow
def test_stage_end_to_end_equals_the_library(dataset, tmp_path):
    _, out = dataset
    metrics = _run(tmp_path)
    assert _digest(tmp_path / "data" / "simgen") == _digest(out)
    assert metrics["count_train"] == 10 and metrics["samples_per_s"] > 0 and metrics["objects"] == 8
    assert [p.name for p in (tmp_path / "data").iterdir()] == ["simgen"]


def test_reader(dataset):
    _, out = dataset
    ds = open_split(out, "train")
    assert len(ds) == 10 and (ds.height, ds.width) == (16, 16)
    s = ds[9]
    assert s["depth0"].shape == (16, 16) and s["motion"].shape == (3, 16, 16) and s["T"].shape == (4, 4)
    with np.load(out / "train" / "shard_00002.npz") as z:
        np.testing.assert_array_equal(s["flow"], z["flow"][1])
    np.testing.assert_array_equal(ds[-1]["depth0"], s["depth0"])
    with pytest.raises(IndexError):
        ds[10]
    test_families = {ds.families[int(open_split(out, "test")[i]["family"])] for i in range(3)}
    assert test_families <= {"torus", "wrench", "mug"}
    assert len(pickle.loads(pickle.dumps(ds))) == 10


def test_reader_errors(dataset, tmp_path):
    _, out = dataset
    with pytest.raises(SimgenNotFoundError, match="manifest.json"):
        open_split(tmp_path, "train")
    bad = tmp_path / "v2"
    bad.mkdir()
    man = read_manifest(out)
    (bad / "manifest.json").write_text(json.dumps({**man, "format_version": 2}))
    with pytest.raises(SimgenDataError, match=r"v2/manifest.json.*format_version 2"):
        open_split(bad, "train")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "manifest.json").write_text(json.dumps({**man, "shards": {**man["shards"], "val": []},
                                                      "shard_sizes": {**man["shard_sizes"], "val": []}}))
    with pytest.raises(SimgenDataError, match="'val' is empty"):
        open_split(empty, "val")
    with pytest.raises(SimgenDataError, match="no split 'nope'"):
        open_split(out, "nope")
    with pytest.raises(SimgenNotFoundError, match="shard_00000.npz"):
        open_split(empty, "train")[0]


def test_same_config_same_bytes_and_seed_changes_them(dataset, tmp_path):
    _, out = dataset
    assert _digest(_write(tmp_path / "a")) == _digest(out)  # library == stage, and reproducible
    other = _digest(_write(tmp_path / "b", seed=1))
    assert other["train/shard_00000.npz"] != _digest(out)["train/shard_00000.npz"]


def test_sharded_jobs_merge_to_the_serial_bytes(dataset, tmp_path):
    _, out = dataset
    parts = [_write(tmp_path / f"job{k}", num_shards=2, shard=k) for k in range(2)]
    assert not (parts[0] / "manifest.json").exists()
    assert {p.name for p in parts[0].rglob("*.npz")} and not (set(_digest(parts[0])) & set(_digest(parts[1])))
    with pytest.raises(SimgenNotFoundError, match="merge"):
        open_split(parts[0], "train")
    with pytest.raises(SimgenNotFoundError, match=r"parts \[1\] of 2 missing"):
        merge_parts(parts[:1], tmp_path / "merged")
    merge_parts(parts, tmp_path / "merged")
    assert _digest(tmp_path / "merged") == _digest(out)


@pytest.mark.slow
def test_workers_give_the_serial_bytes(dataset, tmp_path):
    _, out = dataset
    assert _digest(_write(tmp_path / "w", workers=2)) == _digest(out)


def test_failed_run_leaves_previous_output_untouched(tmp_path, monkeypatch):
    out = _write(tmp_path / "simgen")
    before = _digest(out)
    calls = []

    def boom(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("killed mid-run")
        return real(*a, **k)

    real = pipeline.generate
    monkeypatch.setattr(pipeline, "generate", boom)
    with pytest.raises(RuntimeError, match="killed"):
        _write(out, seed=7)
    assert _digest(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["simgen"]


# ------------------------------------------------------------------------------------------------- bad input

def _write_meshes(folder: Path) -> None:
    folder.mkdir(parents=True)
    trimesh.creation.box(extents=(0.1, 0.05, 0.03)).export(folder / "good.stl")
    trimesh.creation.icosphere(radius=0.2).export(folder / "sub_good.ply")
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    flat.export(folder / "flat.obj")
    (folder / "garbage.glb").write_bytes(b"not a glb at all")
    (folder / "notes.txt").write_text("ignored")


def test_mesh_folder_skips_bad_meshes_with_counts(tmp_path):
    _write_meshes(tmp_path / "m")
    fam, report = load_mesh_folder(tmp_path / "m")
    assert fam.name == "mesh:m" and len(fam.meshes) == 2 and report.used == ["good.stl", "sub_good.ply"]
    assert set(report.skipped) == {"flat.obj", "garbage.glb"} and "flat" in report.skipped["flat.obj"]
    shape = fam.sample(np.random.default_rng(0), (0.04, 0.2))
    assert 0.04 <= shape.extents_m.max() <= 0.2


def test_mesh_folder_without_usable_meshes_is_one_clear_error(tmp_path):
    with pytest.raises(MeshFolderError, match="not a directory"):
        load_mesh_folder(tmp_path / "missing")
    (tmp_path / "e").mkdir()
    with pytest.raises(MeshFolderError, match="no mesh files"):
        load_mesh_folder(tmp_path / "e")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "x.stl").write_bytes(b"\x00" * 10)
    with pytest.raises(MeshFolderError, match=r"bad: none of 1 mesh files is usable"):
        load_mesh_folder(tmp_path / "bad")


def test_stage_with_a_mesh_folder(tmp_path):
    _write_meshes(tmp_path / "meshes" / "ycb")
    metrics, ctx = _run_lib(tmp_path, "simgen.objects.mesh_dirs=[meshes/ycb]",
                            "simgen.objects.test_families=[mesh:ycb]")
    assert ctx.images["simgen/samples.png"].dtype == np.uint8
    assert metrics["mesh_files_skipped"] == 2
    ds = open_split(tmp_path / "data" / "simgen", "test")
    assert {ds.families[int(ds[i]["family"])] for i in range(len(ds))} == {"mesh:ycb"}


def test_stage_fails_before_writing_on_a_bad_mesh_folder(tmp_path):
    (tmp_path / "meshes" / "none").mkdir(parents=True)
    with pytest.raises(MeshFolderError, match="no mesh files"):
        _run_lib(tmp_path, "simgen.objects.mesh_dirs=[meshes/none]")
    assert not (tmp_path / "data").exists()


@pytest.mark.parametrize("build, match", [
    (lambda: SimgenConfig(objects=ObjectsConfig(size_m=[0.04, 0.6])), "object larger than the view"),
    (lambda: SimgenConfig(camera=CameraConfig(distance_m=[0.2, 0.25])), "object larger than the view"),
    (lambda: ObjectsConfig(train_families=["box", "teapot"]), r"unknown families \['teapot'\]"),
    (lambda: CameraConfig(view="fisheye"), "must be one of"),
    (lambda: SimgenConfig(shard=2), r"simgen.shard=2: must be in \[0, simgen.num_shards=1\)"),
    (lambda: MotionConfig(arc_small_m=[0.005, 0.001]), "low <= high"),
    (lambda: SimgenConfig(height=4), "simgen.height=4: must be >= 8"),
    (lambda: SimgenConfig(num_test=5, objects=ObjectsConfig(test_families=[])), "must name a family"),
])
def test_bad_config_is_one_line(build, match):
    with pytest.raises(ConfigError, match=match) as err:
        build()
    assert "\n" not in str(err.value)


def test_bad_config_through_hydra_is_one_line():
    with pytest.raises(ConfigError, match=r"simgen.objects.size_m=\[0.04, 0.6\]: object larger than the view"):
        load(["simgen.objects.size_m=[0.04,0.6]"], preset="smoke")


def test_default_yaml_matches_the_dataclass():
    yaml = OmegaConf.to_container(OmegaConf.load(REPO_ROOT / "conf" / "simgen" / "default.yaml"))
    assert yaml == dataclasses.asdict(SimgenConfig())
    assert dataclasses.asdict(load(preset="tiny").simgen) == dataclasses.asdict(SimgenConfig())


def test_build_families_resolves_mesh_dirs(tmp_path):
    _write_meshes(tmp_path / "ycb")
    cfg = SimgenConfig().objects
    cfg = dataclasses.replace(cfg, mesh_dirs=["ycb"])
    table = build_families(cfg, lambda p: tmp_path / p)
    assert table.names[-1] == "mesh:ycb" and table.id("box") == 0
