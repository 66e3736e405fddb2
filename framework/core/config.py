"""Parameters of one link-creation configuration (one row of the paper's Table 1)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Literal

from framework.core.errors import ConfigError
from framework.core.yamlfile import short

Method = Literal["ar", "iv"]
METHODS: tuple[str, ...] = ("ar", "iv")
Storage = Literal["dense", "sparse"]
#: How the light state is stored: ``dense`` every front bin of every patch (ALGORITHM.md
#: section 5, the paper's), ``sparse`` directional values only where links need them
#: (docs/spec-choices.md, "Sparse light storage").
STORAGES: tuple[str, ...] = ("dense", "sparse")
SPLIT_RELATIVE_TOLERANCE = 1e-6
MAX_BINS = 4 * 256 ** 2  # k <= 256: the paper's largest count is 256 (k = 8)
MAX_BOUNCES = 1000  # far above any figure's few bounces; a huge count would never end


def parse_amin(value: object, source: str = "command line", key: str = "a_min") -> float:
    """Reads A_min in square metres from a number or a fraction such as ``"1/1024"``.

    Raises:
        ConfigError: the value is not a positive finite number.
    """
    if isinstance(value, bool):
        raise ConfigError(source, key, value, "a positive number of square metres, e.g. 1/1024")
    shown = short(value)
    if not isinstance(value, (int, float, str)):
        raise ConfigError(source, key, shown, "a number or a fraction such as 1/1024")
    try:
        number = float(Fraction(value.strip()) if isinstance(value, str) else value)
    except (ValueError, ZeroDivisionError):
        raise ConfigError(source, key, shown, "a number or a fraction such as 1/1024") from None
    except OverflowError:  # 1e400 as a fraction, or a 400-digit integer
        number = math.inf
    if not math.isfinite(number) or number <= 0:
        raise ConfigError(source, key, shown, "A_min > 0 and finite")
    return number


def check_storage(value: object, source: str = "command line", key: str = "--storage") -> str:
    """Checks that ``value`` is a light storage (``STORAGES``) and returns it.

    Raises:
        ConfigError: naming the observed value and the storages.
    """
    if value not in STORAGES:
        raise ConfigError(source, key, short(value), f"one of {list(STORAGES)}")
    return value


def check_bins(value: object, source: str = "command line", key: str = "bins") -> int:
    """Checks that ``value`` is a bin count n = 4 k^2 (k >= 1) and returns it.

    Raises:
        ConfigError: naming the observed value and the nearest valid counts.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 4 <= value <= MAX_BINS:
        raise ConfigError(source, key, short(value), "an integer n = 4 k^2 with k >= 1 (4, 16, 36, 64, "
                          f"...), at most {MAX_BINS}")
    k = math.isqrt(value // 4)
    if 4 * k * k != value:
        raise ConfigError(source, key, value,
                          f"n = 4 k^2 with k >= 1, e.g. {4 * k * k} or {4 * (k + 1) ** 2}")
    return value


def check_bounces(value: object, source: str = "command line", key: str = "bounces") -> int:
    """Checks a bounce count K: an integer in [0, MAX_BOUNCES].

    Raises:
        ConfigError: naming ``key``.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_BOUNCES:
        raise ConfigError(source, key, short(value), f"an integer in [0, {MAX_BOUNCES}]")
    return value


def format_amin(a_min: float) -> str:
    """Writes A_min as the paper does (``1/1024``) when it is 1/N, else as a number."""
    inverse = 1.0 / a_min
    if abs(inverse - round(inverse)) < 1e-9 * inverse:
        return f"1/{round(inverse)}"
    return f"{a_min:g}"


@dataclass(frozen=True)
class LinkConfig:
    """One configuration: n bins, A_min (m^2), method, push-down rounds m (0-2) and the light's
    storage (``STORAGES``; it changes how the light is kept, not the links or the light)."""

    bins: int
    a_min: float
    method: Method = "ar"
    push_down: int = 0
    storage: Storage = "dense"

    def __post_init__(self) -> None:
        check_bins(self.bins, "LinkConfig", "bins")
        parse_amin(self.a_min, "LinkConfig", "a_min")
        if self.method not in METHODS:
            raise ConfigError("LinkConfig", "method", self.method, f"one of {list(METHODS)}")
        if isinstance(self.push_down, bool) or self.push_down not in (0, 1, 2):
            raise ConfigError("LinkConfig", "push_down", self.push_down, "0, 1 or 2")
        check_storage(self.storage, "LinkConfig", "storage")

    @property
    def k(self) -> int:
        """Bands of z (and half the sectors of phi) per hemisphere: n = 4 k^2."""
        return math.isqrt(self.bins // 4)

    @property
    def front_bins(self) -> int:
        """Bins stored per patch, n / 2."""
        return self.bins // 2

    @property
    def omega_bin(self) -> float:
        """Solid angle of one bin, 4 pi / n (the whole sphere)."""
        return 4.0 * math.pi / self.bins

    def label(self) -> str:
        """Short text such as ``ar n=256 A_min=1/1024``."""
        text = f"{self.method} n={self.bins} A_min={format_amin(self.a_min)}"
        text += f" push-down={self.push_down}" if self.push_down else ""
        return text + (f" storage={self.storage}" if self.storage != "dense" else "")

    def dense(self) -> "LinkConfig":
        """This configuration with the paper's dense light storage (what a sparse light is
        gated against)."""
        return dataclasses.replace(self, storage="dense")
