"""Errors raised by the video readers and writers: one line naming the file and the problem."""
from __future__ import annotations

import os


class VideoFormatError(ValueError):
    """A video file or folder is missing, corrupt or inconsistent (the message names the file)."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):  # picklable across worker processes (joblib / multiprocessing)
        return type(self), (self.path, self.problem)


class VideoFileMissingError(VideoFormatError, FileNotFoundError):
    """A file a video needs does not exist."""
