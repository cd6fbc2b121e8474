"""A tiny name -> class registry (trackers, segmenters, labelers): a new backend is one class + one decorator."""
from __future__ import annotations

from typing import Callable, Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Named backends of one kind. ``@REG.register("lk")`` on a class; ``REG.get("lk")`` -> the class."""

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, type[T]] = {}

    def register(self, name: str) -> Callable[[type[T]], type[T]]:
        def deco(cls: type[T]) -> type[T]:
            if name in self._items and self._items[name] is not cls:
                raise ValueError(f"{self.kind} {name!r} registered twice ({self._items[name].__qualname__}, "
                                 f"{cls.__qualname__})")
            self._items[name] = cls
            return cls
        return deco

    def get(self, name: str) -> type[T]:
        if name not in self._items:
            raise KeyError(f"unknown {self.kind} {name!r}; registered: {sorted(self._items)}")
        return self._items[name]

    def names(self) -> list[str]:
        return sorted(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items
