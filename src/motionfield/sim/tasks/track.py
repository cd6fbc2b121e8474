"""Line tracking (paper sec. 5.2 T2): point a pen-like flashlight at a cable on the table and follow it.

The light spot is where the pen's axis (object +x, out of the lit tip) meets the table plane. Success: the spot
passed within ``lateral_tol_m`` of at least ``min_coverage`` of the cable (in ``bins`` equal arc-length bins)
while the tip was at most ``max_tip_height_m`` above the table and pointing down.

Besides ``coverage``, ``Track.metrics`` says which part of the skill an episode missed: ``max_pitch_deg`` (did the
pen ever point down; the demos pitch it by 40-60 deg), ``closest_tip_m`` (how near the tip came to the cable in
the table's plane, at most ``max_tip_height_m`` above it: did the pen reach the cable at all) and
``spot_on_cable`` (the fraction of the time the pen pointed down with its tip that low that the spot was on the
cable: does it follow the cable once there).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from motionfield.config import check
from motionfield.sim.hand import Move
from motionfield.sim.paths import Curve, Linear, pose, rot_z
from motionfield.sim.scene import GEOM, textured
from motionfield.sim.tasks import register_task
from motionfield.sim.tasks.base import R_TOP_GRASP, Grasp, Layout, Task, planar_pose

NUM_CABLE_SEGMENTS = 12
TRACK_STARTS = ("side", "anywhere")


@dataclass
class TrackConfig:
    """Attributes:
        pen_radius_m / pen_length_m: the flashlight (tip at the object origin, body along -x).
        line_length_m: [low, high] cable length; line_curvature: [low, high] signed curvature (1/m).
        line_radius_m: cable radius.
        pitch_deg: [low, high] downward pitch of the pen while tracking.
        tip_height_m: [low, high] tip height above the table while tracking.
        area_half_m: cable centre uniform in a square of this half side around the look-at point.
        start: where the pen starts (lying, at least ``start_clearance_m`` from the cable): ``side`` = beside
            the cable's first point, across its heading (``start_side_m`` [low, high] away, up to
            ``start_along_m`` along it), so the approach meets the cable at its start and never crosses it; kept
            within ``start_half_m`` of the look-at point or the cable start's own extent per axis where a draw
            allows (1.9% of +-30-deg layouts overstep that bound, by <= 1.6 cm; the pen is still in view at
            frame 0: >= 111 px at 160x120 in 400 small-preset layouts); ``anywhere`` =
            uniform in the square of half side ``start_half_m`` (the rule before session 17: the approach often
            passes over the cable, away from the camera, against the tracing direction, which a policy that
            sees one frame cannot tell from tracing).
        bins, lateral_tol_m, min_coverage, max_tip_height_m: success check.
        track_speed_mps: nominal spot speed along the cable (speed 1).
        durations_s: nominal durations of lift and approach.
    """

    pen_radius_m: float = 0.009
    pen_length_m: float = 0.14
    line_length_m: list[float] = field(default_factory=lambda: [0.16, 0.22])
    line_curvature: list[float] = field(default_factory=lambda: [-4.0, 4.0])
    line_radius_m: float = 0.004
    pitch_deg: list[float] = field(default_factory=lambda: [40.0, 60.0])
    tip_height_m: list[float] = field(default_factory=lambda: [0.02, 0.035])
    area_half_m: float = 0.05
    start: str = "side"
    start_half_m: float = 0.13
    start_clearance_m: float = 0.07
    start_side_m: list[float] = field(default_factory=lambda: [0.08, 0.11])
    start_along_m: float = 0.02
    bins: int = 20
    lateral_tol_m: float = 0.012
    min_coverage: float = 0.9
    max_tip_height_m: float = 0.08
    track_speed_mps: float = 0.12
    durations_s: list[float] = field(default_factory=lambda: [0.5, 1.2])

    def __post_init__(self) -> None:
        k = "sim.tasks.track."
        check(self.pen_radius_m > 0 and self.pen_length_m > 4 * self.pen_radius_m, k + "pen_length_m",
              self.pen_length_m, "must be > 4 pen radii")
        for name in ("line_length_m", "line_curvature", "pitch_deg", "tip_height_m"):
            v = getattr(self, name)
            check(len(v) == 2 and v[0] <= v[1], k + name, v, "must be a [low, high] pair")
        check(self.line_length_m[0] > 0.02, k + "line_length_m", self.line_length_m, "must be > 2 cm")
        check(10.0 <= self.pitch_deg[0] and self.pitch_deg[1] <= 90.0, k + "pitch_deg", self.pitch_deg,
              "must be within [10, 90]")
        check(self.bins >= 2, k + "bins", self.bins, "must be >= 2")
        check(self.start in TRACK_STARTS, k + "start", self.start, f"must be one of {list(TRACK_STARTS)}")
        check(len(self.start_side_m) == 2 and 0 < self.start_side_m[0] <= self.start_side_m[1], k + "start_side_m",
              self.start_side_m, "must be a positive [low, high] pair")
        check(self.start_side_m[1] > self.start_clearance_m, k + "start_side_m", self.start_side_m,
              "its high end must exceed start_clearance_m")
        check(0 < self.min_coverage <= 1, k + "min_coverage", self.min_coverage, "must be in (0, 1]")
        check(self.lateral_tol_m > 0 and self.track_speed_mps > 0, k + "lateral_tol_m/track_speed_mps",
              (self.lateral_tol_m, self.track_speed_mps), "must be > 0")
        check(len(self.durations_s) == 2 and min(self.durations_s) > 0, k + "durations_s", self.durations_s,
              "must be 2 positive durations (lift, approach)")


def cable_points(start_xy, heading: float, curvature: float, length: float, n: int = 41) -> np.ndarray:
    """(n,3) points of a circular arc on the table (z = 0) of given start, heading (rad), curvature, length."""
    s = np.linspace(0.0, length, n)
    if abs(curvature) < 1e-6:
        x, y = s * np.cos(heading), s * np.sin(heading)
    else:
        x = (np.sin(heading + curvature * s) - np.sin(heading)) / curvature
        y = (np.cos(heading) - np.cos(heading + curvature * s)) / curvature
    return np.stack([start_xy[0] + x, start_xy[1] + y, np.zeros(n)], axis=1)


def nearest_on_segments(q: np.ndarray, a: np.ndarray, ab: np.ndarray, len2: np.ndarray) -> tuple[float, int, float]:
    """(squared distance, segment index, fraction along it) of the point nearest to ``q`` (2,) on the segments
    from ``a`` (n,2) along ``ab`` (n,2) of squared lengths ``len2`` (n,) (floored away from 0)."""
    t = np.clip(((q - a) * ab).sum(axis=1) / len2, 0.0, 1.0)
    dist2 = ((a + t[:, None] * ab - q) ** 2).sum(axis=1)
    i = int(np.argmin(dist2))
    return float(dist2[i]), i, float(t[i])


def nearest_on_polyline(p: np.ndarray, points: np.ndarray) -> tuple[float, float]:
    """(distance (m), arc-length fraction in [0,1]) of the polyline point nearest to p (2,) in xy."""
    a, ab = points[:-1, :2], np.diff(points[:, :2], axis=0)
    L = np.linalg.norm(ab, axis=1)
    d2, i, t = nearest_on_segments(np.asarray(p, np.float64)[:2], a, ab, np.maximum(L**2, 1e-12))
    cum = np.concatenate([[0.0], np.cumsum(L)])
    return float(np.sqrt(d2)), float((cum[i] + t * L[i]) / cum[-1])


@register_task
class Track(Task):
    name = "track"
    config_cls = TrackConfig
    relevant = {"object": "object", "target": "line"}

    def build(self, spec: mujoco.MjSpec, obj: mujoco.MjsBody, rng: np.random.Generator) -> None:
        c = self.cfg
        q_x = [0.7071068, 0.0, 0.7071068, 0.0]                 # cylinder axis (z) onto the object x axis
        pen = textured(spec, "pen_mat", rng, base_rgb=[0.3, 0.32, 0.36], cube=True)
        obj.add_geom(name="pen_body", type=GEOM.mjGEOM_CYLINDER, size=[c.pen_radius_m, c.pen_length_m / 2, 0],
                     pos=[-c.pen_length_m / 2, 0, 0], quat=q_x, material=pen, density=600.0)
        obj.add_geom(name="pen_head", type=GEOM.mjGEOM_CYLINDER, size=[c.pen_radius_m * 1.25, 0.008, 0],
                     pos=[-0.008, 0, 0], quat=q_x, rgba=[0.15, 0.15, 0.16, 1.0], density=600.0)
        obj.add_geom(name="pen_lens", type=GEOM.mjGEOM_CYLINDER, size=[c.pen_radius_m * 1.0, 0.0015, 0],
                     pos=[0.0005, 0, 0], quat=q_x, rgba=[1.0, 0.95, 0.6, 1.0], contype=0, conaffinity=0)
        line = spec.worldbody.add_body(name="line")
        mat = textured(spec, "cable_mat", rng, base_rgb=[0.95, 0.45, 0.1], cube=True, contrast=0.3)
        for i in range(NUM_CABLE_SEGMENTS):   # shaped per episode in reset()
            line.add_geom(name=f"cable{i}", type=GEOM.mjGEOM_CAPSULE, size=[c.line_radius_m, 0.01, 0],
                          material=mat, contype=0, conaffinity=0)

    def grasp(self) -> Grasp:
        return Grasp(pose(R_TOP_GRASP, [-0.62 * self.cfg.pen_length_m, 0.0, 0.0]), 2 * self.cfg.pen_radius_m)

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        c = self.cfg
        length = rng.uniform(*c.line_length_m)
        heading = self.draw_yaw(rng)
        curv = rng.uniform(*c.line_curvature)
        mid = self.centre + rng.uniform(-c.area_half_m, c.area_half_m, 2)
        pts = cable_points([0.0, 0.0], heading, curv, length)
        pts[:, :2] += mid - pts[len(pts) // 2, :2]
        if np.dot(pts[-1, :2] - pts[0, :2], self.camera_xy - mid) < 0:
            pts = pts[::-1].copy()     # trace towards the camera: the hand stays behind the pen in view
        p0 = self.pen_start(rng, pts)
        yaw0 = self.draw_yaw(rng)
        tangent = pts[1, :2] - pts[0, :2]
        return Layout(object_start=planar_pose(p0[0], p0[1], 1.25 * c.pen_radius_m + 1e-4, yaw0),
                      info={"points": pts, "heading": float(np.arctan2(tangent[1], tangent[0])),
                            "pitch": np.radians(rng.uniform(*c.pitch_deg)), "tip_h": rng.uniform(*c.tip_height_m)},
                      keepout=np.concatenate([pts[::8, :2], p0[None]]))

    def pen_start(self, rng: np.random.Generator, pts: np.ndarray) -> np.ndarray:
        """(2,) xy of the lying pen at t = 0 for the cable ``pts`` (see ``TrackConfig.start``)."""
        c = self.cfg
        t = pts[1, :2] - pts[0, :2]
        t /= np.linalg.norm(t)
        n = np.array([-t[1], t[0]])
        # within start_half_m of the look-at point, or no farther out than the cable's start (each axis); when
        # no draw is, the clear one that oversteps that bound least (a cable start near the area's corner)
        half = np.maximum(c.start_half_m, np.abs(pts[0, :2] - self.centre))
        p0, best, best_over = None, None, np.inf
        for _ in range(1000):
            if c.start == "side":
                p0 = pts[0, :2] + rng.choice([-1.0, 1.0]) * rng.uniform(*c.start_side_m) * n \
                    + rng.uniform(-c.start_along_m, c.start_along_m) * t
            else:
                p0 = self.centre + rng.uniform(-c.start_half_m, c.start_half_m, 2)
            if nearest_on_polyline(p0, pts)[0] <= c.start_clearance_m:
                continue
            over = float(np.max(np.abs(p0 - self.centre) - half))
            if over <= 0.0:
                return p0
            if over < best_over:
                best, best_over = p0, over
        return p0 if best is None else best

    def moves(self, layout: Layout) -> list[Move]:
        c, info = self.cfg, layout.info
        T0 = layout.object_start
        up = T0.copy()
        up[2, 3] += 0.05
        th, psi = info["pitch"], info["heading"]
        Ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
        R = rot_z(psi) @ Ry
        start = info["points"][0]
        tip = start - R[:, 0] * (info["tip_h"] / np.sin(th))
        T_track = pose(R, tip)
        above = T_track.copy()
        above[2, 3] += 0.03
        curve = Curve(T_track, info["points"])
        end = curve.T1.copy()
        off = end.copy()
        off[2, 3] += 0.04
        d_lift, d_move = c.durations_s
        return [Move(Linear(T0, up), d_lift), Move(Linear(up, above), d_move, free=True),
                Move(Linear(above, T_track), 0.4), Move(curve, curve.length / c.track_speed_mps),
                Move(Linear(end, off), 0.4)]

    def reset(self, world, layout: Layout) -> None:
        super().reset(world, layout)
        pts = layout.info["points"]
        m, line = world.model, world.body_id("line")
        world.model.body_pos[line] = 0.0
        world.model.body_quat[line] = [1.0, 0.0, 0.0, 0.0]
        idx = np.linspace(0, len(pts) - 1, NUM_CABLE_SEGMENTS + 1).round().astype(int)
        for i in range(NUM_CABLE_SEGMENTS):
            a, b = pts[idx[i]], pts[idx[i + 1]]
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"cable{i}")
            d = b - a
            L = float(np.linalg.norm(d))
            m.geom_sameframe[g] = 0          # the geom no longer sits at its body's origin
            m.geom_pos[g] = (a + b) / 2 + [0, 0, self.cfg.line_radius_m]
            m.geom_size[g, 1] = L / 2
            yaw = np.arctan2(d[1], d[0])
            # capsule axis z -> horizontal along d: rotate about y by 90 deg, then about z by yaw
            m.geom_quat[g] = [np.cos(yaw / 2) * 0.7071068, -np.sin(yaw / 2) * 0.7071068,
                              np.cos(yaw / 2) * 0.7071068, np.sin(yaw / 2) * 0.7071068]
        a, ab = pts[:-1, :2], np.diff(pts[:, :2], axis=0)
        self._segments = (a, ab, np.concatenate([[0.0], np.cumsum(np.linalg.norm(ab, axis=1))]))
        self._seg_len2 = np.maximum((ab**2).sum(axis=1), 1e-12)
        self.covered = np.zeros(self.cfg.bins, bool)
        self._max_pitch, self._closest, self._pointing, self._on = -90.0, np.inf, 0, 0   # see metrics()
        self._check(world)

    def on_substep(self, world) -> None:
        self._check(world)

    def _check(self, world) -> None:
        """Mark the cable bin under the light spot (called at every physics step: kept cheap)."""
        b = world.obj
        p = world.data.xpos[b]
        d = world.data.xmat[b, [0, 3, 6]]               # object x axis in the world
        self._max_pitch = max(self._max_pitch, float(np.degrees(np.arcsin(np.clip(-d[2], -1.0, 1.0)))))
        if not 0.0 <= p[2] <= self.cfg.max_tip_height_m:
            return
        self._closest = min(self._closest, self._nearest(p[:2])[0])
        if d[2] > -0.2:
            return
        dist2, i, t = self._nearest(p[:2] + d[:2] * (-p[2] / d[2]))      # the light spot
        self._pointing += 1
        if dist2 <= self.cfg.lateral_tol_m ** 2:
            self._on += 1
            cum = self._segments[2]
            frac = (cum[i] + t * (cum[i + 1] - cum[i])) / cum[-1]
            self.covered[min(int(frac * self.cfg.bins), self.cfg.bins - 1)] = True

    def _nearest(self, q: np.ndarray) -> tuple[float, int, float]:
        """:func:`nearest_on_segments` on this episode's cable."""
        return nearest_on_segments(q, self._segments[0], self._segments[1], self._seg_len2)

    def success(self, world) -> bool:
        return float(self.covered.mean()) >= self.cfg.min_coverage

    def metrics(self, world) -> dict[str, float]:
        """coverage, max_pitch_deg, closest_tip_m (1.0 when the tip never came that low), spot_on_cable (0 when
        the pen never pointed down): see the module's docstring."""
        return {"success": float(self.success(world)), "coverage": float(self.covered.mean()),
                "max_pitch_deg": self._max_pitch, "closest_tip_m": float(min(np.sqrt(self._closest), 1.0)),
                "spot_on_cable": self._on / max(self._pointing, 1)}
