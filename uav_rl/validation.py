"""What every config shares: `ConfigError` and the checks behind it."""

from __future__ import annotations

import math


class ConfigError(ValueError):
    """A bad config value; `field` is the dataclass field's name (e.g. `num_envs`)."""

    def __init__(self, owner: str, field: str, allowed: str, value):
        self.field, self.allowed, self.value = field, allowed, value
        super().__init__(f"{owner}.{field} must be {allowed}; got {value!r}")


def is_real(v) -> bool:
    """A finite int or float, not a bool."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def is_int(v) -> bool:
    """An int, not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def check(owner: str, ok: bool, field: str, allowed: str, value) -> None:
    """ConfigError(owner, field, allowed, value) unless `ok`."""
    if not ok:
        raise ConfigError(owner, field, allowed, value)
