"""Per-channel capacity curves ρ(x) ∈ (0, 1] and the (T, C, V) capacity model.

A capacity curve maps one telemetry reading of one joint to the fraction of nominal actuation left: 1 on the
nominal side, falling towards a floor `min_cap` under stress. Temperature (°C) and current (ratio to rated)
stress the actuator as they rise; voltage (ratio to rated) stresses it as it falls.

Families and their reference defaults: the TeAR reference code (GitHub somsagar07/TeAR-Telemetry-Aware-Action-Rectification: `env/thermal_model.py`, `env/telemetry_model.py`
of the reference code); the nominal linear model is the paper's appendix eq. app_capacity.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from enum import StrEnum
from types import MappingProxyType
from typing import Any, ClassVar, Final, Self

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import expit

STRESS_CHANNELS: Final[tuple[str, str, str]] = ("T", "C", "V")
"""Column order of every telemetry array `[..., 3]`: temperature °C, current/rated, voltage/rated."""


class Direction(StrEnum):
    """Which way a reading moves as actuator stress grows."""

    RISING = "rising"
    """Stress grows with the reading (temperature, current)."""
    FALLING = "falling"
    """Stress grows as the reading falls (voltage)."""

    @property
    def sign(self) -> int:
        return 1 if self is Direction.RISING else -1


CHANNEL_DIRECTIONS: Final[Mapping[str, Direction]] = MappingProxyType(
    {"T": Direction.RISING, "C": Direction.RISING, "V": Direction.FALLING}
)


def _check_min_cap(min_cap: float, family: str) -> None:
    if not 0.0 < min_cap <= 1.0:
        raise ValueError(f"{family} curve: min_cap must be in (0, 1], got {min_cap!r}")


class CapacityCurve(ABC):
    """One channel's capacity ρ(x) ∈ [min_cap, 1], vectorised over any array shape."""

    family: ClassVar[str]
    """Name under which `to_dict` / `curve_from_dict` store the family."""
    min_cap: float

    @property
    @abstractmethod
    def direction(self) -> Direction:
        """Which way the reading moves as stress grows."""

    @abstractmethod
    def __call__(self, x: ArrayLike) -> np.ndarray:
        """Capacity at readings `x` (any shape `np.asarray` accepts), as a float64 array of that shape."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters, with the family under `"family"`."""
        return {"family": self.family, **asdict(self)}


@dataclass(frozen=True)
class _Ramp(CapacityCurve):
    """A curve that is 1 up to `onset`, `min_cap` beyond `full`, and shaped by `_shape(u)` in between.

    u = clip((x − onset)/(full − onset), 0, 1) is the stress progress; `full < onset` makes the curve
    falling-direction (voltage).
    """

    onset: float
    full: float
    min_cap: float

    def __post_init__(self) -> None:
        if self.onset == self.full:
            raise ValueError(f"{self.family} curve: onset and full must differ, both are {self.onset!r}")
        _check_min_cap(self.min_cap, self.family)

    @property
    def direction(self) -> Direction:
        return Direction.RISING if self.full > self.onset else Direction.FALLING

    def __call__(self, x: ArrayLike) -> np.ndarray:
        progress = np.clip((np.asarray(x, dtype=float) - self.onset) / (self.full - self.onset), 0.0, 1.0)
        return self._shape(progress)

    @abstractmethod
    def _shape(self, progress: np.ndarray) -> np.ndarray:
        """Capacity at stress progress u ∈ [0, 1]; 1 at u = 0 and `min_cap` at u = 1."""


@dataclass(frozen=True)
class Linear(_Ramp):
    """ρ = 1 − (1 − min_cap)·u: the paper's nominal model (appendix eq. app_capacity)."""

    family: ClassVar[str] = "linear"

    def _shape(self, progress: np.ndarray) -> np.ndarray:
        return 1.0 - (1.0 - self.min_cap) * progress


@dataclass(frozen=True)
class Polynomial(_Ramp):
    """ρ = 1 − (1 − min_cap)·u^degree (reference default degree 2)."""

    family: ClassVar[str] = "polynomial"
    degree: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.degree < 1:
            raise ValueError(f"polynomial curve: degree must be >= 1, got {self.degree!r}")

    def _shape(self, progress: np.ndarray) -> np.ndarray:
        return 1.0 - (1.0 - self.min_cap) * progress**self.degree


@dataclass(frozen=True)
class Sin(_Ramp):
    """ρ = min_cap + (1 − min_cap)·½(1 + cos 3πu): non-monotone, the worst-case family mismatch (d5bd21f)."""

    family: ClassVar[str] = "sin"

    def _shape(self, progress: np.ndarray) -> np.ndarray:
        return self.min_cap + (1.0 - self.min_cap) * 0.5 * (1.0 + np.cos(3.0 * np.pi * progress))


def _check_rate(k: float, family: str) -> None:
    if not k > 0.0:
        raise ValueError(f"{family} curve: k must be > 0, got {k!r}")


@dataclass(frozen=True)
class Exponential(CapacityCurve):
    """ρ = max(min_cap, e^(−k·s)) with stress s = max(0, ±(x − onset)), sign from `direction`."""

    family: ClassVar[str] = "exponential"
    onset: float
    k: float
    min_cap: float
    direction: Direction = Direction.RISING  # type: ignore[assignment]

    def __post_init__(self) -> None:
        _check_rate(self.k, self.family)
        _check_min_cap(self.min_cap, self.family)
        object.__setattr__(self, "direction", Direction(self.direction))

    def __call__(self, x: ArrayLike) -> np.ndarray:
        stress = np.maximum(self.direction.sign * (np.asarray(x, dtype=float) - self.onset), 0.0)
        return np.maximum(self.min_cap, np.exp(-self.k * stress))


@dataclass(frozen=True)
class Sigmoid(CapacityCurve):
    """ρ = max(min_cap, 1/(1 + e^(±k·(x − midpoint)))): 0.5 at the midpoint, never exactly 1."""

    family: ClassVar[str] = "sigmoid"
    midpoint: float
    k: float
    min_cap: float
    direction: Direction = Direction.RISING  # type: ignore[assignment]

    def __post_init__(self) -> None:
        _check_rate(self.k, self.family)
        _check_min_cap(self.min_cap, self.family)
        object.__setattr__(self, "direction", Direction(self.direction))

    def __call__(self, x: ArrayLike) -> np.ndarray:
        stress = self.direction.sign * (np.asarray(x, dtype=float) - self.midpoint)
        return np.maximum(self.min_cap, expit(-self.k * stress))


@dataclass(frozen=True)
class Kinky(CapacityCurve):
    """Piecewise-linear through (breakpoints, values), held at the end values outside, floored at min_cap.

    Models staged derating (motor protection thresholds); breakpoints ascend, so a rising-direction curve
    has values falling from 1.
    """

    family: ClassVar[str] = "kinky"
    breakpoints: tuple[float, ...]
    values: tuple[float, ...]
    min_cap: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "breakpoints", tuple(float(b) for b in self.breakpoints))
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        if len(self.breakpoints) < 2 or len(self.breakpoints) != len(self.values):
            raise ValueError(
                f"kinky curve: need >= 2 breakpoints and one value each, "
                f"got breakpoints={self.breakpoints} values={self.values}"
            )
        if np.any(np.diff(self.breakpoints) <= 0):
            raise ValueError(f"kinky curve: breakpoints must strictly ascend, got {self.breakpoints}")
        if not all(0.0 < v <= 1.0 for v in self.values):
            raise ValueError(f"kinky curve: values must be in (0, 1], got {self.values}")
        if self.values[0] == self.values[-1]:
            raise ValueError(f"kinky curve: end values must differ to define a direction, got {self.values}")
        _check_min_cap(self.min_cap, self.family)

    @property
    def direction(self) -> Direction:
        return Direction.RISING if self.values[0] > self.values[-1] else Direction.FALLING

    def __call__(self, x: ArrayLike) -> np.ndarray:
        return np.maximum(self.min_cap, np.interp(np.asarray(x, dtype=float), self.breakpoints, self.values))


CURVE_FAMILIES: Final[Mapping[str, type[CapacityCurve]]] = MappingProxyType(
    {cls.family: cls for cls in (Linear, Exponential, Sigmoid, Polynomial, Kinky, Sin)}
)


def curve_from_dict(data: Mapping[str, Any]) -> CapacityCurve:
    """Rebuild a curve from `CapacityCurve.to_dict` output."""
    params = dict(data)
    family = params.pop("family", None)
    if family not in CURVE_FAMILIES:
        raise ValueError(f"unknown capacity-curve family {family!r}; known: {sorted(CURVE_FAMILIES)}")
    try:
        return CURVE_FAMILIES[family](**params)
    except TypeError as error:
        raise ValueError(f"bad parameters for a {family} curve {params}: {error}") from None


@dataclass(frozen=True)
class CapacityModel:
    """The three channel curves of an actuator: ρ_T(temperature), ρ_C(current), ρ_V(voltage).

    Every joint uses the same triple (the reference's `granularity="single"`).
    """

    T: CapacityCurve
    C: CapacityCurve
    V: CapacityCurve

    def __post_init__(self) -> None:
        for channel, curve in zip(STRESS_CHANNELS, self.curves):
            if not isinstance(curve, CapacityCurve):
                raise TypeError(f"CapacityModel.{channel} must be a CapacityCurve, got {curve!r}")
            if curve.direction is not CHANNEL_DIRECTIONS[channel]:
                raise ValueError(
                    f"CapacityModel.{channel} must be a {CHANNEL_DIRECTIONS[channel]} curve, "
                    f"got a {curve.direction} one: {curve}"
                )

    @property
    def curves(self) -> tuple[CapacityCurve, CapacityCurve, CapacityCurve]:
        return (self.T, self.C, self.V)

    def channel_capacities(self, telemetry: ArrayLike) -> np.ndarray:
        """Per-channel capacities `[..., 3]` (ρ_T, ρ_C, ρ_V) from telemetry `[..., 3]` (T, C, V)."""
        readings = np.asarray(telemetry, dtype=float)
        if readings.shape[-1:] != (3,):
            raise ValueError(f"telemetry must have a last axis of 3 (T, C, V), got shape {readings.shape}")
        return np.stack([curve(readings[..., i]) for i, curve in enumerate(self.curves)], axis=-1)

    def capacity(self, telemetry: ArrayLike) -> np.ndarray:
        """Combined capacity ρ_T·ρ_C·ρ_V `[...]` from telemetry `[..., 3]`."""
        return np.prod(self.channel_capacities(telemetry), axis=-1)

    def at_floor(self, telemetry: ArrayLike) -> np.ndarray:
        """Boolean `[...]`: some channel's capacity is at its curve's floor `min_cap` (for the servo model's
        curves, `physical_capacity_model`: the overheat cut or the protection current, where the firmware
        unloads or limits the motor)."""
        floors = np.array([curve.min_cap for curve in self.curves])
        return (self.channel_capacities(telemetry) <= floors).any(axis=-1)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """JSON-ready `{"T": {...}, "C": {...}, "V": {...}}`, e.g. a calibrated model file."""
        return {channel: curve.to_dict() for channel, curve in zip(STRESS_CHANNELS, self.curves)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Mapping[str, Any]]) -> Self:
        """Rebuild from `to_dict` output."""
        if set(data) != set(STRESS_CHANNELS):
            raise ValueError(
                f"a capacity model needs exactly the channels {STRESS_CHANNELS}, got {sorted(data)}"
            )
        return cls(**{channel: curve_from_dict(data[channel]) for channel in STRESS_CHANNELS})


REFERENCE_MODELS: Final[Mapping[str, CapacityModel]] = MappingProxyType(
    {
        "linear": CapacityModel(
            T=Linear(43.0, 75.0, 0.05),
            C=Linear(0.60, 1.00, 0.10),
            V=Linear(0.90, 0.50, 0.10),
        ),
        "exponential": CapacityModel(
            T=Exponential(43.0, 0.08, 0.05),
            C=Exponential(0.60, 5.0, 0.10),
            V=Exponential(0.90, 5.0, 0.10, Direction.FALLING),
        ),
        "sigmoid": CapacityModel(
            T=Sigmoid(59.0, 0.2, 0.05),
            C=Sigmoid(0.80, 12.0, 0.10),
            V=Sigmoid(0.70, 12.0, 0.10, Direction.FALLING),
        ),
        "polynomial": CapacityModel(
            T=Polynomial(43.0, 75.0, 0.05),
            C=Polynomial(0.60, 1.00, 0.10),
            V=Polynomial(0.90, 0.50, 0.10),
        ),
        "kinky": CapacityModel(
            T=Kinky((20.0, 45.0, 55.0, 65.0, 80.0), (1.00, 1.00, 0.70, 0.30, 0.05), 0.05),
            C=Kinky((0.00, 0.55, 0.70, 0.85, 1.10), (1.00, 1.00, 0.65, 0.30, 0.10), 0.10),
            V=Kinky((0.40, 0.55, 0.70, 0.85, 1.10), (0.10, 0.30, 0.60, 1.00, 1.00), 0.10),
        ),
        "sin": CapacityModel(
            T=Sin(43.0, 75.0, 0.05),
            C=Sin(0.60, 1.00, 0.10),
            V=Sin(0.90, 0.50, 0.10),
        ),
    }
)
"""Each family with the reference code's per-channel defaults (reference code `env/thermal_model.py`, `env/telemetry_model.py`), as `--env-curve` uses."""

NOMINAL: Final[CapacityModel] = REFERENCE_MODELS["linear"]
"""The paper's nominal linear model: T 43→75 °C floor 0.05; C 0.60→1.00 floor 0.10; V 0.90→0.50 floor 0.10."""
