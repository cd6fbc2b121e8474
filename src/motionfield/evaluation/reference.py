"""A policy that needs no training: the simulator's true motion field towards the demonstrated path.

It answers ``predict`` like a trained policy (a motion field on the object mask), from privileged simulator
state: the object's next pose on the episode's demonstrated path (``env.plan``, the path the human would take
for this layout, without the demonstrator's corrections) relative to its current pose. Used as the loop's upper
bound (method ``ground_truth``), by the tests (does the loop solve a task when the field is right?) and by the
control-rate benchmark's sanity check.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from motionfield.geometry import depth_to_points, invert, transform_points
from motionfield.policy.policy import Observation as PolicyObservation
from motionfield.policy.policy import PolicyInputError, PolicyOutput


class GroundTruthFieldPolicy:
    """F = [Z, T_o P - P] on the object pixels with a depth measurement, where
    ``T_o = T_cb T_bo(t + lookahead) T_bo(now)^-1 T_bc`` (camera frame) moves the object from its current pose
    to the demonstrated path's pose ``lookahead_frames`` frames ahead of the episode clock.

    env: a ``sim.env.TaskEnv`` (read each call: ``object_pose()``, ``plan``, ``time``, ``fps``, ``T_bc``).
    """

    def __init__(self, env: Any, lookahead_frames: float = 1.0):
        self.env = env
        self.lookahead_frames = float(lookahead_frames)

    @property
    def horizon_frames(self) -> float:
        """Frames ahead the field reaches (the loop executes ``min(1, gain / horizon_frames)`` of it per step)."""
        return self.lookahead_frames

    def object_motion(self) -> np.ndarray:
        """T_o (4,4): the camera-frame motion from the current object pose to the path's next pose."""
        env = self.env
        T_bo = env.object_pose()
        T_next = env.plan.pose(env.time + self.lookahead_frames / env.fps)
        T_bc = env.T_bc
        return invert(T_bc) @ T_next @ invert(T_bo) @ T_bc

    def predict(self, obs: PolicyObservation, seed: int = 0) -> PolicyOutput:
        del seed
        obs.validate()
        mask = np.asarray(obs.mask_object, bool)
        valid = mask & (obs.depth > 0)
        if not valid.any():
            raise PolicyInputError("object mask has no depth measurement")
        P0 = depth_to_points(obs.depth, obs.K)[valid]
        field = np.zeros((4, *mask.shape), np.float32)
        field[0][valid] = obs.depth[valid]
        field[1:, valid] = (transform_points(self.object_motion(), P0) - P0).T.astype(np.float32)
        return PolicyOutput(field=field, mask=mask.copy())
