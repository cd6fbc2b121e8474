"""Offscreen rendering of one model through named cameras, with as few GPU/CPU rasteriser passes as possible.

One colour pass gives RGB; one segmentation pass gives geom ids *and* z-depth from the same depth buffer
(``mujoco.Renderer`` needs a separate pass for each). On the CPU (Mesa llvmpipe) each pass costs a few ms at
160x120, so a frame (RGB + seg/depth + the stereo partner's depth) is three passes.
"""
from __future__ import annotations

import mujoco
import numpy as np


class SceneRenderer:
    """Renders ``model`` at ``height`` x ``width``; keep one per model and reuse it (GL context + textures)."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, shadows: bool = False):
        self.model, self.height, self.width = model, height, width
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom))
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)
        extent = model.stat.extent
        self._near = float(model.vis.map.znear * extent)
        self._far = float(model.vis.map.zfar * extent)

    def _update(self, data: mujoco.MjData, cam_id: int) -> None:
        self._cam.fixedcamid = cam_id
        mujoco.mjv_updateScene(self.model, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL,
                               self._scene)

    def _linear_depth(self, raw: np.ndarray) -> np.ndarray:
        """Depth buffer values (reversed: 1 at the near plane, 0 at the far plane) -> z-depth in metres."""
        n, f = self._near, self._far
        return (n * f / (raw.astype(np.float64) * (f - n) + n)).astype(np.float32)

    def rgb(self, data: mujoco.MjData, cam_id: int) -> np.ndarray:
        """(H,W,3) uint8 colour image from camera ``cam_id``."""
        self._gl.make_current()
        self._update(data, cam_id)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._ctx)
        return np.flipud(self._rgb).copy()

    def seg_depth(self, data: mujoco.MjData, cam_id: int, with_seg: bool = True
                  ) -> tuple[np.ndarray | None, np.ndarray]:
        """(geom ids (H,W) int32 with -1 = no geom, or None; z-depth (H,W) float32 metres) from one pass."""
        self._gl.make_current()
        self._update(data, cam_id)
        flags = self._scene.flags
        saved = (flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR])
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._rect, self._scene, self._ctx)
            mujoco.mjr_readPixels(self._rgb if with_seg else None, self._depth, self._rect, self._ctx)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = saved
        depth = np.flipud(self._linear_depth(self._depth)).copy()
        if not with_seg:
            return None, depth
        return np.flipud(self._decode_seg(self._rgb)).copy(), depth

    def _decode_seg(self, rgb: np.ndarray) -> np.ndarray:
        """ID colours -> geom ids (H,W) int32 (-1 where no geom was drawn)."""
        c = rgb.astype(np.int32)
        segid = c[..., 0] + (c[..., 1] << 8) + (c[..., 2] << 16)          # 0 = background, else segid + 1
        n = self._scene.ngeom
        lut = np.full(n + 2, -1, np.int32)
        for i in range(n):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        return lut[np.clip(segid, 0, n + 1)]

    def close(self) -> None:
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._gl.free()
            self._ctx = None
