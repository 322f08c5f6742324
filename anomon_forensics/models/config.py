"""Model configs as plain values for the model file, and back."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, TypeVar

Config = TypeVar("Config", bound="ChannelsConfig")


class ChannelsConfig:
    """For frozen dataclass configs with a ``channels`` tuple: a model file stores lists."""

    def as_dict(self) -> dict[str, Any]:
        values = asdict(self)  # type: ignore[call-overload]
        values["channels"] = list(values["channels"])
        return values

    @classmethod
    def from_dict(cls: type[Config], values: dict[str, Any]) -> Config:
        values = dict(values)
        values["channels"] = tuple(values["channels"])
        return cls(**values)
