"""Generated samples: contract shapes and dtypes, geometric consistency, every family and view, determinism."""
import dataclasses

import numpy as np
import pytest
import trimesh

from motionfield.geometry import project, transform_points, twist_exp, unproject
from motionfield.simgen.camera import VIEWS
from motionfield.simgen.config import CameraConfig, MotionConfig, ObjectsConfig, SimgenConfig
from motionfield.simgen.generate import build_families, generate, shard_rng
from motionfield.simgen.objects import BUILTIN_FAMILIES, builtin_family, mesh_problem

H, W = 40, 48
ALL = list(BUILTIN_FAMILIES)


def _cfg(view="object_crop", **kw):
    objects = ObjectsConfig(train_families=ALL, val_families=ALL, test_families=ALL)
    return SimgenConfig(height=H, width=W, camera=CameraConfig(view=view), objects=objects, **kw)


@pytest.fixture(scope="module")
def table():
    return build_families(ObjectsConfig())


@pytest.fixture(scope="module", params=sorted(VIEWS))
def batch(request, table):
    cfg = _cfg(view=request.param)
    out, stats = generate(shard_rng(3, "train", 0), cfg, "train", 24, table)
    return cfg, {k: v.copy() for k, v in out.items()}, stats


def test_contract_shapes_and_dtypes(batch):
    _, out, stats = batch
    n = 24
    spec = {"depth0": ((n, H, W), np.float32), "mask": ((n, H, W), np.bool_), "K": ((n, 3, 3), np.float64),
            "motion": ((n, 3, H, W), np.float32), "flow": ((n, 2, H, W), np.float32),
            "depth1": ((n, H, W), np.float32), "visible": ((n, H, W), np.bool_), "family": ((n,), np.int16),
            "twist": ((n, 6), np.float64), "T": ((n, 4, 4), np.float64)}
    for key, (shape, dtype) in spec.items():
        assert out[key].shape == shape and out[key].dtype == dtype, key
        if out[key].dtype.kind == "f":
            assert np.isfinite(out[key]).all(), key
    assert stats.samples == n
    m = out["mask"]
    assert ((out["depth0"] > 0) == m).all()
    for key in ("motion", "flow"):
        assert (np.moveaxis(out[key], 1, -1)[~m] == 0).all(), key
    assert (out["depth1"][~m] == 0).all() and not out["visible"][~m].any()
    assert m.sum(axis=(1, 2)).min() >= 16
    assert ((out["depth0"][m] > 0.2) & (out["depth0"][m] < 1.0)).all()


def test_motion_flow_and_T_are_consistent_with_the_twist(batch):
    _, out, _ = batch
    np.testing.assert_allclose(out["T"], twist_exp(out["twist"]), atol=1e-12)
    for i in range(len(out["family"])):
        m = out["mask"][i]
        v, u = np.nonzero(m)
        uv = np.stack([u, v], axis=1).astype(np.float64)
        X = unproject(uv, out["depth0"][i][m].astype(np.float64), out["K"][i])
        Y = transform_points(out["T"][i], X)
        np.testing.assert_allclose(out["motion"][i][:, m].T, Y - X, atol=2e-6)
        np.testing.assert_allclose(out["flow"][i][:, m].T, project(Y, out["K"][i]) - uv, atol=5e-3)


def test_steps_are_fractions_of_one_twist(batch):
    cfg, out, _ = batch
    s = cfg.motion.steps
    tw = out["twist"][:s]
    np.testing.assert_allclose(tw, tw[-1][None] * (np.arange(1, s + 1) / s)[:, None], atol=1e-15)
    assert (out["depth0"][:s] == out["depth0"][0]).all()


def test_motion_sizes_cover_tremor_to_centimetres(table):
    out, _ = generate(shard_rng(5, "train", 0), _cfg(), "train", 160, table)
    mag = np.linalg.norm(out["motion"], axis=1)[out["mask"]]
    per_sample = [np.linalg.norm(out["motion"][i], axis=0)[out["mask"][i]].max() for i in range(160)]
    assert min(per_sample) < 0.002 and max(per_sample) > 0.02
    assert mag.max() < 0.2


def test_generate_is_deterministic(table):
    cfg = _cfg()
    a, _ = generate(shard_rng(1, "val", 2), cfg, "val", 8, table)
    a = {k: v.copy() for k, v in a.items()}
    b, _ = generate(shard_rng(1, "val", 2), cfg, "val", 8, table)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    c, _ = generate(shard_rng(1, "val", 3), cfg, "val", 8, table)
    assert not np.array_equal(a["depth0"], c["depth0"])


@pytest.mark.parametrize("name", ALL)
def test_every_family_draws_a_valid_object_in_the_size_range(name):
    fam = builtin_family(name)
    rng = np.random.default_rng(0)
    for _ in range(5):
        shape = fam.sample(rng, (0.04, 0.20))
        ext = shape.extents_m
        assert 0.04 - 1e-9 <= ext.max() <= 0.20 + 1e-9, (name, ext)
        np.testing.assert_allclose(shape.vertices_m.min(0) + shape.vertices_m.max(0), 0.0, atol=1e-9)
        assert mesh_problem(trimesh.Trimesh(shape.vertices_m, shape.faces, process=False)) is None


@pytest.mark.parametrize("name", ALL)
def test_every_family_renders(name, table):
    cfg = dataclasses.replace(_cfg(), objects=ObjectsConfig(train_families=[name]))
    out, _ = generate(shard_rng(0, "train", 0), cfg, "train", 4, table)
    assert out["mask"].sum() > 0 and (out["family"] == table.id(name)).all()


def test_full_view_non_square(table):
    cfg = SimgenConfig(height=24, width=40, camera=CameraConfig(view="full"),
                       motion=MotionConfig(steps=2))
    out, _ = generate(shard_rng(0, "train", 0), cfg, "train", 4, table)
    assert out["depth0"].shape == (4, 24, 40)
    K = out["K"][0]
    assert K[0, 2] == pytest.approx(19.5) and K[1, 2] == pytest.approx(11.5)
