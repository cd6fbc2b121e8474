"""How real the simulated depth sensor is: the figures of a public real RealSense recording of a
static small block at ~0.53 m (640x480), measured the same way on the simulator; optionally the README picture.

    python benchmarks/sim_sensor.py [--frames 20] [--png docs/img/sim_depth.png] [--gallery docs/img/sim_tasks.png]

Real D435: interior |error| median 1 mm, p90 2 mm, p99 4 mm; frame-to-frame dz std ~2 mm; ~10%
of the object's pixels read 0 (15% in a 3-pixel edge band); edge pixels: p99 deviation ~10 cm, ~1.5% > 1 cm off.
"""
from __future__ import annotations

import argparse
import copy
import sys
import warnings


def static_block(cfg, size=(0.06, 0.04, 0.04)):
    """A World with a textured block at the look-at point and the holder parked out of view."""
    import numpy as np

    from motionfield.sim.paths import pose
    from motionfield.sim.scene import add_box, add_holder, base_spec, textured
    from motionfield.sim.world import World

    rng = np.random.default_rng(0)
    spec = base_spec(cfg, rng)
    add_holder(spec, cfg.physics)
    body = spec.worldbody.add_body(name="block")
    add_box(body, list(size), pos=[0, 0, size[2] / 2], material=textured(spec, "block_mat", rng, [0.25, 0.4, 0.8]))
    world = World(spec, cfg, {"block": "block"})
    look = cfg.camera.look_at
    world.reset(pose(np.eye(3), [0.5, 0.0, 3.0]), seed=0,
                bodies={"block": pose(np.eye(3), [look[0], look[1], 0.0])})
    return world


def measure(world, frames: int) -> dict[str, float]:
    import cv2
    import numpy as np

    obs = [world.render() for _ in range(frames)]
    mask = obs[0].masks["block"]
    inner = cv2.erode(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    band = mask & ~inner                                             # 3-pixel band inside the silhouette
    D = np.stack([o.depth for o in obs])
    C = obs[0].depth_clean
    valid = D > 0
    with warnings.catch_warnings():                                  # pixels that never read (shadows) -> NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(np.where(valid, D, np.nan), axis=0)       # per-pixel temporal median
    dev = np.abs(D - med)[valid & inner[None]]
    both = valid[1:] & valid[:-1] & inner[None]
    dz = (D[1:] - D[:-1])[both]
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~cv2.erode(
        mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)   # pixels on the depth edge
    edge_dev = np.abs(D - C[None])[valid & ring[None]]
    return {
        "block_depth_m": float(np.median(C[mask])),
        "interior_abs_dev_median_mm": 1e3 * float(np.median(dev)),
        "interior_abs_dev_p90_mm": 1e3 * float(np.percentile(dev, 90)),
        "interior_abs_dev_p99_mm": 1e3 * float(np.percentile(dev, 99)),
        "frame_to_frame_dz_std_mm": 1e3 * float(dz.std()),
        "object_zero_frac": float((~valid & mask[None]).sum() / (frames * mask.sum())),
        "edge_band_zero_frac": float((~valid & band[None]).sum() / (frames * band.sum())),
        "edge_dev_p99_mm": 1e3 * float(np.percentile(edge_dev, 99)),
        "edge_off_by_1cm_frac": float((edge_dev > 0.01).mean()),
    }


def picture(path: str) -> None:
    """RGB | clean depth | sensor depth | sensor - clean, for a static block and a moving demo frame."""
    import numpy as np

    from motionfield.io import atomic_path
    from motionfield.media import colorize, image_grid
    from motionfield.sim.config import SimConfig
    from motionfield.sim.env import make_task

    cfg = SimConfig()
    cfg.camera.width, cfg.camera.height = 256, 192
    env = make_task("rotate", cfg)
    env.reset(seed=3, agent="hand")
    obs = None
    for _ in range(int(0.4 * env.num_demo_frames)):
        obs = env.step_demo()
    rows = []
    for o in (static_block(cfg).render(), obs):
        lo, hi = np.percentile(o.depth_clean, [1, 99])
        err = np.where(o.depth > 0, o.depth - o.depth_clean, np.nan)
        err_rgb = colorize(np.nan_to_num(err), -0.01, 0.01, cmap="coolwarm", mask=o.depth > 0)
        rows.append([o.rgb, colorize(o.depth_clean, lo, hi, cmap="turbo"),
                     colorize(o.depth, lo, hi, cmap="turbo", mask=o.depth > 0), err_rgb])
    from PIL import Image

    grid = Image.fromarray(image_grid(rows)).quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                                      dither=Image.Dither.NONE)   # ~4x smaller file
    with atomic_path(path) as tmp:
        grid.save(tmp, format="PNG", optimize=True)
    env.close()


def gallery(path: str) -> None:
    """The five tasks mid-demonstration: the human hand (top row) and the robot gripper (bottom row)."""
    import numpy as np
    from PIL import Image

    from motionfield.io import atomic_path
    from motionfield.media import image_grid
    from motionfield.sim.config import SimConfig
    from motionfield.sim.env import make_task
    from motionfield.sim.tasks import TASKS

    cfg = SimConfig()
    cfg.camera.width, cfg.camera.height = 224, 168
    rows: list[list[np.ndarray]] = [[], []]
    for name in TASKS:
        env = make_task(name, cfg)
        for row, agent in zip(rows, ("hand", "robot")):
            env.reset(seed=1, agent=agent)
            stop = int(0.6 * env.num_demo_frames)
            for k in range(1, stop + 1):
                obs = env.step_demo() if agent == "hand" else env.step_to(env.demo_target(k / env.fps))
            row.append(obs.rgb)
        env.close()
    img = Image.fromarray(image_grid(rows)).quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                                     dither=Image.Dither.NONE)
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG", optimize=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--png", default="", help="also write the clean-vs-sensor depth picture here")
    ap.add_argument("--gallery", default="", help="also write the task gallery picture here")
    args = ap.parse_args(argv)
    import motionfield  # noqa: F401  (MUJOCO_GL before mujoco)
    from motionfield.sim.config import SimConfig

    cfg = SimConfig()
    cfg.camera.width, cfg.camera.height = 640, 480
    cfg.camera.distance_m = 0.55                                 # block top ~0.53 m from the camera
    figures = measure(static_block(copy.deepcopy(cfg)), args.frames)
    if args.png:
        picture(args.png)
        print(f"# wrote {args.png}", file=sys.stderr)
    if args.gallery:
        gallery(args.gallery)
        print(f"# wrote {args.gallery}", file=sys.stderr)
    for k, v in figures.items():
        print(f"{k}: {v:.3f} {'mm' if k.endswith('_mm') else ('m' if k.endswith('_m') else 'fraction')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
