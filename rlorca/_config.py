"""Loading frozen parameter dataclasses from plain mappings, rejecting unknown keys."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def from_mapping(cls: type[T], values: Mapping[str, Any]) -> T:
    """Build the dataclass ``cls`` from ``values``; a misspelled key is an error, not a no-op."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(
            f"unknown {cls.__name__} key(s) {unknown}; valid keys are {sorted(names)}"
        )
    return cls(**values)


def to_mapping(obj: Any) -> dict[str, Any]:
    """The dataclass ``obj`` as a plain dict (the inverse of :func:`from_mapping`)."""
    return dataclasses.asdict(obj)
