"""Waving objects: every primitive family and a mesh folder of unseen shapes build, stay in view, and move."""
import numpy as np
import pytest
import trimesh

from motionfield.sim.config import WavingConfig
from motionfield.sim.waving import SHAPES, WavingScene, top_grasp, wave, wave_plan
from motionfield.simgen.objects import load_mesh_folder


def _plan(scene, cfg, rng):
    w = scene.world
    return wave_plan(rng, cfg, w.T_bc, w.K, (w.h, w.w), scene.object.extents, scene.object.T_og)


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_each_shape_is_held_and_visible(shape, smoke_sim):
    cfg = WavingConfig(shapes=[shape], duration_s=0.5)
    rng = np.random.default_rng(1)
    scene = WavingScene(smoke_sim, cfg, rng)
    plan, kinds = _plan(scene, cfg, rng)
    assert plan.duration >= cfg.duration_s and set(kinds) <= {"translate", "rotate", "both", "hold"}
    frames = wave(scene, plan, seed=1, num_frames=4, fps=smoke_sim.fps)
    assert all(f.masks["object"].sum() > 0 for f in frames)
    assert 0.005 < scene.object.width <= max(cfg.size_m)
    scene.close()


def test_mesh_folder_objects(tmp_path, smoke_sim):
    trimesh.creation.annulus(0.02, 0.05, 0.03).export(tmp_path / "ring.stl")
    trimesh.creation.icosphere(subdivisions=1, radius=0.04).export(tmp_path / "ball.obj")
    fam, report = load_mesh_folder(tmp_path)
    assert len(report.used) == 2
    cfg = WavingConfig(mesh_dirs=[str(tmp_path)], mesh_prob=1.0, duration_s=0.5)
    rng = np.random.default_rng(0)
    scene = WavingScene(smoke_sim, cfg, rng, [fam])
    assert scene.object.family == fam.name
    plan, _ = _plan(scene, cfg, rng)
    frames = wave(scene, plan, seed=0, num_frames=3, fps=smoke_sim.fps)
    assert frames[0].masks["object"].sum() > 0
    scene.close()


def test_top_grasp_closes_across_the_narrow_side():
    T, width = top_grasp(np.array([0.1, 0.04, 0.06]))
    assert width == pytest.approx(0.04)
    np.testing.assert_allclose(T[:3, 1], [0, 1, 0], atol=1e-12)           # jaws close along the object's y
    T, width = top_grasp(np.array([0.03, 0.08, 0.06]))
    assert width == pytest.approx(0.03) and abs(T[0, 1]) == pytest.approx(1.0)
    assert T[2, 3] == pytest.approx(0.03 - 0.012)                         # just below the top face
