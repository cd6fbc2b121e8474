"""Task registry: one module per task (its ``Task`` subclass and its config side by side).

A new task is one new module here that decorates its class with ``@register_task`` (plus its config field in
``motionfield.sim.config.TasksConfig``).
"""
from __future__ import annotations

from motionfield.sim.tasks.base import Task

TASKS: dict[str, type[Task]] = {}


def register_task(cls: type[Task]) -> type[Task]:
    """Class decorator: register ``cls`` under ``cls.name``."""
    if cls.name in TASKS and TASKS[cls.name] is not cls:
        raise ValueError(f"task {cls.name!r} registered twice")
    TASKS[cls.name] = cls
    return cls


# Registration by import (order = the order tasks are listed in).
from motionfield.sim.tasks import rotate, track, push, wrench, insert  # noqa: E402,F401
