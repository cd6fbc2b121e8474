"""Recording stages: human-hand demonstrations per task (``record_demos``) and the robot waving set
(``record_waving``), written as project-format videos (``motionfield.video.io.write_video``).

Every video carries rgb, sensor depth, clean depth, intrinsics, fps, ``T_bc``, masks and camera-frame poses of
the task-relevant objects (never the hand or gripper), and meta (task, seed, episode, agent, success, ...).
Output folders are written atomically; the same config and seed give the same videos.
"""
from __future__ import annotations

import logging
import time
import zlib
from typing import Any

import numpy as np

from motionfield.config import to_dict
from motionfield.io import atomic_path, save_json
from motionfield.media import colorize
from motionfield.sim.env import TaskEnv, make_task
from motionfield.sim.world import Observation
from motionfield.video.io import write_video
from motionfield.video.types import Video

log = logging.getLogger("motionfield.sim")
MANIFEST = "manifest.json"


def episode_seed(run_seed: int, purpose: str, task: str, index: int, attempt: int = 0) -> int:
    """A 31-bit episode seed for (run seed, purpose such as "demos" / "waving" / "eval", task, index, attempt);
    different purposes never share episodes."""
    ss = np.random.SeedSequence([int(run_seed), zlib.crc32(purpose.encode()), zlib.crc32(task.encode()),
                                 int(index), int(attempt)])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def to_video(frames: list[Observation], fps: float, name: str, meta: dict[str, Any],
             extra_poses: dict[str, np.ndarray] | None = None) -> Video:
    """Stack observations (T frames) into a ``Video``; ``extra_poses``: name -> (T,4,4) more ground truth."""
    names = list(frames[0].masks)
    poses = {k: np.stack([f.poses[k] for f in frames]) for k in frames[0].poses}
    poses.update(extra_poses or {})
    return Video(rgb=np.stack([f.rgb for f in frames]), depth=np.stack([f.depth for f in frames]),
                 K=frames[0].K.copy(), fps=float(fps), name=name,
                 masks={k: np.stack([f.masks[k] for f in frames]) for k in names}, poses=poses,
                 depth_clean=np.stack([f.depth_clean for f in frames]), T_bc=frames[0].T_bc.copy(), meta=meta)


def record_demo(env: TaskEnv, seed: int, name: str, episode: int) -> Video:
    """One human-hand demonstration of ``env``'s task for episode ``seed`` (success recorded in meta)."""
    frames = [env.reset(seed, agent="hand")]
    while not env.demo_done:
        frames.append(env.step_demo())
    meta = {"task": env.name, "seed": int(seed), "episode": int(episode), "agent": "hand",
            "success": env.success(), "metrics": env.metrics(), "plan_duration_s": env.plan.duration,
            "T_og": env.T_og.tolist()}
    return to_video(frames, env.fps, name, meta)


def preview(video: Video, max_depth: float = 1.0) -> np.ndarray:
    """(T,H,3W,3) uint8 frames: rgb | sensor depth | clean depth (no measurement = black)."""
    def depth_rgb(d: np.ndarray) -> np.ndarray:
        return colorize(d, vmin=0.2, vmax=max_depth, cmap="turbo", mask=d > 0)
    return np.stack([np.concatenate([video.rgb[t], depth_rgb(video.depth[t]), depth_rgb(video.depth_clean[t])],
                                    axis=1) for t in range(video.num_frames)])


def video_stats(video: Video, name: str = "object") -> dict[str, float]:
    """Mask coverage and sensor holes on the object: fractions averaged over frames."""
    m = video.masks[name]
    px = m.sum(axis=(1, 2))
    holes = ((video.depth == 0) & m).sum(axis=(1, 2))
    vis = px > 0
    return {"object_visible_frac": float(vis.mean()),
            "object_pixels_mean": float(px.mean()),
            "object_hole_frac": float((holes[vis] / px[vis]).mean()) if vis.any() else 0.0}


# ------------------------------------------------------------------------------------------------ stages
def record_successful_demo(env: TaskEnv, run_seed: int, index: int, retries_left: int) -> tuple[Video, list]:
    """Demo ``index`` of ``env``'s task: the first seed (attempt 0, 1, ...) whose demo passes the success check.

    Returns (video, failed attempts as dicts); raises RuntimeError after ``retries_left`` failures.
    """
    failed: list[dict] = []
    for attempt in range(retries_left + 1):
        seed = episode_seed(run_seed, "demos", env.name, index, attempt)
        video = record_demo(env, seed, f"{env.name}_{index:04d}", index)
        if video.meta["success"]:
            video.meta["attempt"] = attempt
            return video, failed
        failed.append({"episode": index, "seed": seed, "metrics": video.meta["metrics"]})
        log.warning("record_demos[%s]: demo %d seed %d failed its check %s; retrying with the next seed",
                    env.name, index, seed, video.meta["metrics"])
    raise RuntimeError(f"record_demos[{env.name}]: failed demos exceed demos.max_retries (last: {failed[-1]})")


def run_demos(cfg: Any, ctx: Any) -> dict[str, float]:
    """Stage ``record_demos``: ``cfg.demos.num_demos[task]`` successful demos of ``cfg.demos.task``."""
    dcfg = cfg.demos
    task, n = dcfg.task, int(dcfg.num_demos[dcfg.task])
    env = make_task(task, cfg.sim)
    out = ctx.out(dcfg.out_dir) / task
    failed, episodes = [], []
    t0 = time.perf_counter()
    with atomic_path(out, is_dir=True) as tmp:
        for i in ctx.progress(range(n), desc=f"record_demos[{task}]", total=n):
            video, fails = record_successful_demo(env, cfg.run.seed, i, dcfg.max_retries - len(failed))
            failed += fails
            write_video(video, tmp / video.name, rgb_codec=dcfg.rgb_codec)
            episodes.append({"name": video.name, "seed": video.meta["seed"], "attempt": video.meta["attempt"],
                             "num_frames": video.num_frames, "duration_s": video.num_frames / video.fps,
                             **video_stats(video)})
            if i < dcfg.log_videos:
                ctx.log_video(preview(video), f"demos/{video.name}.mp4", fps=video.fps)
        save_json(tmp / MANIFEST, {"stage": "record_demos", "task": task, "num_demos": n, "retries": len(failed),
                                   "failed": failed, "episodes": episodes, "fps": float(cfg.sim.fps),
                                   "sim": to_dict(cfg.sim), "demos": to_dict(dcfg), "run_seed": cfg.run.seed})
    env.close()
    elapsed = time.perf_counter() - t0
    frames = sum(e["num_frames"] for e in episodes)
    log.info("record_demos[%s]: %d demos (%d frames, %d retries) in %.1f s -> %s", task, n, frames, len(failed),
             elapsed, out)
    return {"num_demos": float(n), "retries": float(len(failed)), "frames": float(frames),
            "mean_duration_s": float(np.mean([e["duration_s"] for e in episodes])),
            "object_hole_frac": float(np.mean([e["object_hole_frac"] for e in episodes])),
            "object_visible_frac": float(np.mean([e["object_visible_frac"] for e in episodes])),
            "seconds_per_demo": elapsed / n}


def run_waving(cfg: Any, ctx: Any) -> dict[str, float]:
    """Stage ``record_waving``: ``cfg.waving.num_videos`` videos of the robot waving random objects."""
    from motionfield.sim.waving import WavingScene, wave, wave_plan
    from motionfield.simgen.objects import load_mesh_folder

    wcfg, sim = cfg.waving, cfg.sim
    families = [load_mesh_folder(ctx.inp(d))[0] for d in wcfg.mesh_dirs]
    out = ctx.out(wcfg.out_dir)
    n_frames = int(round(wcfg.duration_s * sim.fps)) + 1
    entries, stats = [], []
    t0 = time.perf_counter()
    with atomic_path(out, is_dir=True) as tmp:
        for i in ctx.progress(range(wcfg.num_videos), desc="record_waving", total=wcfg.num_videos):
            seed = episode_seed(cfg.run.seed, "waving", "waving", i)
            rng = np.random.default_rng(seed)
            scene = WavingScene(sim, wcfg, rng, families)
            w = scene.world
            plan, kinds = wave_plan(rng, wcfg, w.T_bc, w.K, (w.h, w.w), scene.object.extents, scene.object.T_og)
            frames = wave(scene, plan, seed, n_frames, sim.fps)
            T_cg = np.stack([w.T_cb @ f.T_bg for f in frames])
            name = f"wave_{i:04d}"
            meta = {"seed": seed, "episode": i, "agent": "robot", "object_family": scene.object.family,
                    "object_extents_m": scene.object.extents.tolist(), "grasp_width_m": scene.object.width,
                    "T_og": scene.object.T_og.tolist(), "moves": kinds, "task": "waving"}
            video = to_video(frames, sim.fps, name, meta, extra_poses={"gripper": T_cg})
            scene.close()
            write_video(video, tmp / name, rgb_codec=wcfg.rgb_codec)
            s = video_stats(video)
            stats.append(s)
            entries.append({"name": name, "seed": seed, "family": scene.object.family, **s})
            if i < wcfg.log_videos:
                ctx.log_video(preview(video), f"waving/{name}.mp4", fps=video.fps)
        save_json(tmp / MANIFEST, {"stage": "record_waving", "num_videos": wcfg.num_videos, "videos": entries,
                                   "num_frames": n_frames, "sim": to_dict(sim), "waving": to_dict(wcfg),
                                   "run_seed": cfg.run.seed})
    elapsed = time.perf_counter() - t0
    log.info("record_waving: %d videos in %.1f s -> %s", wcfg.num_videos, elapsed, out)
    return {"num_videos": float(wcfg.num_videos), "frames": float(n_frames * wcfg.num_videos),
            "object_hole_frac": float(np.mean([s["object_hole_frac"] for s in stats])),
            "object_visible_frac": float(np.mean([s["object_visible_frac"] for s in stats])),
            "seconds_per_video": elapsed / wcfg.num_videos}
