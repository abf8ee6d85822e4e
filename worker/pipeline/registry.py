"""A name -> factory table for one kind of pluggable backend (pose models, box segmenters,
point-map sources), so stages pick a backend by its configured name, never by if/elif."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

from worker.pipeline.errors import PipelineError

T = TypeVar("T")


class Registry(Generic[T]):
    """Factories by name.

    Args:
        kind: what the entries are, for the error message ("pose backend").
        error: raised, with that message, for an unknown name.
        load: registers the built-in entries; called before the first look-up (lazily, so
            importing a stage does not import every backend's module).
    """

    def __init__(self, kind: str, error: type[PipelineError], load: Callable[[], None]) -> None:
        self._kind, self._error, self._load = kind, error, load
        self._factories: dict[str, Callable[..., T]] = {}

    def register(self, name: str, factory: Callable[..., T]) -> Callable[..., T]:
        """Make ``create(name, **options)`` build ``factory(**options)``; returns the factory."""
        self._factories[name] = factory
        return factory

    def names(self) -> list[str]:
        self._load()
        return sorted(self._factories)

    def create(self, name: str, **options: Any) -> T:
        """Build the named entry. Raises ``error`` for an unknown name."""
        self._load()
        try:
            factory = self._factories[name]
        except KeyError:
            raise self._error(
                f"Unknown {self._kind} {name!r}; available: {', '.join(sorted(self._factories))}."
            ) from None
        return factory(**options)
