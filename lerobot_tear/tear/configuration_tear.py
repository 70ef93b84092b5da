"""Configuration of the TeAR adapter: architecture, correction bounds and telemetry gate.

Defaults are the paper's reference adapter (appendix "Hyperparameters and training details"): three pre-LN
encoder layers of width 128 with four heads, FFN 256, GELU, no dropout, α = 0.30, γmax = 0.50 in training and
0.75 at deployment, smoothstep gate with corners 42→55 °C, 0.60→1.00 (current / rated) and 0.90→0.50
(voltage / rated). The config travels with the weights as `config.json`.

The bounds (α, γmax) = (0.30, 0.75) stay the default on the SO-101: swept on the lift task in both worlds
(docs/results.md, "The (α, γmax) and step-scale sweep"), no cell of the 3×3 grid around them is separated from
them at 36 paired episodes per cell.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Final

from lerobot_tear.json_files import read_json_object

TEAR_ADAPTER_TYPE: Final[str] = "tear_adapter"
"""The `"type"` written into `config.json`, so a TeAR adapter checkpoint cannot be mistaken for another."""

CONFIG_FORMAT_VERSION: Final[int] = 1
"""Version of the `config.json` layout; bump it when a field changes meaning."""

GATE_SHAPES: Final[tuple[str, ...]] = ("smoothstep", "linear")
ACTIVATIONS: Final[tuple[str, ...]] = ("gelu", "relu")
TOKEN_TELEMETRY: Final[tuple[str, ...]] = ("raw", "severity")
"""What a token carries of its telemetry: the reading itself (the paper's) or its gate severity coordinates."""
TELEMETRY_CHANNELS: Final[tuple[str, ...]] = ("temperature", "current", "voltage")
"""Order of the telemetry's last axis: T in °C, C = current / rated current, V = voltage / rated voltage."""


@dataclass(frozen=True)
class TeARConfig:
    """Everything needed to rebuild a TeAR adapter (weights excluded).

    Args:
        state_dim: Size of the robot-state vector projected into the state token.
        action_dim: Number of action indices; each gets one (a_j, T_j, C_j, V_j) token.
        d_model: Token width of the Transformer trunk.
        n_layers: Number of pre-LayerNorm encoder layers (a final LayerNorm follows them).
        n_heads: Attention heads; must divide `d_model`.
        ffn_dim: Hidden width of each encoder layer's feed-forward block.
        activation: Feed-forward non-linearity, "gelu" (paper) or "relu".
        dropout: Dropout inside the encoder layers in training mode (paper: 0).
        alpha: Bound α of the additive residual, δ_j = g_j·α·tanh(v_j).
        gamma_max_train: Gain-deviation bound γmax used in train() mode, γ_j = 1 + g_j·γmax·tanh(u_j).
        gamma_max_deploy: γmax used in eval() mode; the paper deploys a larger reach than it trains with.
        temperature_corners_c: (onset, full) of the temperature gate in °C; stress rises with T.
        current_corners: (onset, full) of the current gate, current / rated; stress rises with C.
        voltage_corners: (onset, full) of the voltage gate, voltage / rated; stress rises as V falls.
        gate_shape: Ramp between the corners: "smoothstep" h(z) = 3z² − 2z³ (paper) or "linear".
        passthrough_indices: Action indices that are never corrected (e.g. the SO-101 gripper).
        nominal_telemetry: (T, C, V) fed to a token instead of a non-finite reading, so that one faulty
            sensor does not turn the other indices' corrections into NaN. Must lie in the nominal band.
        token_telemetry: What each (a_j, ·, ·, ·) token carries of its telemetry. "raw" (the paper's token,
            T in °C, C and V as ratios) or "severity" (ours): each channel's gate coordinate
            s_c(x_c − b_c)/w_c (the paper's normalized severity, eq. gate, unclipped), 0 at the gate's onset
            and 1 where it is fully open. Raw °C (≈ 40-75) is tens of times the size of C, V and a
            (≈ 0-1) in the token, and the pre-LayerNorm then normalises that size away: a small adapter
            cannot tell 62 °C from 72 °C, nor heat alone from heat with a sagging supply (docs/results.md,
            "Why the adapter amplifies under heat alone"). Checkpoints without the key are "raw".
        telemetry_inputs: False builds the no-telemetry baseline (TRANSIC-style residual): every token
            sees `nominal_telemetry` instead of the reading, and the gate is always open, since without
            telemetry the adapter cannot know when the arm is nominal.
    """

    state_dim: int
    action_dim: int
    d_model: int = 128
    n_layers: int = 3
    n_heads: int = 4
    ffn_dim: int = 256
    activation: str = "gelu"
    dropout: float = 0.0
    alpha: float = 0.30
    gamma_max_train: float = 0.50
    gamma_max_deploy: float = 0.75
    temperature_corners_c: tuple[float, float] = (42.0, 55.0)
    current_corners: tuple[float, float] = (0.60, 1.00)
    voltage_corners: tuple[float, float] = (0.90, 0.50)
    gate_shape: str = "smoothstep"
    passthrough_indices: tuple[int, ...] = ()
    # The reference code's "healthy" / masked-channel values (30 °C, 0.30, 0.96).
    nominal_telemetry: tuple[float, float, float] = (30.0, 0.30, 0.96)
    token_telemetry: str = "raw"
    telemetry_inputs: bool = True

    def __post_init__(self) -> None:
        for name in ("state_dim", "action_dim", "d_model", "n_layers", "n_heads", "ffn_dim"):
            _check_positive_int(name, getattr(self, name))
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model={self.d_model} must be divisible by n_heads={self.n_heads}")
        _check_choice("activation", self.activation, ACTIVATIONS)
        _check_choice("gate_shape", self.gate_shape, GATE_SHAPES)
        _check_choice("token_telemetry", self.token_telemetry, TOKEN_TELEMETRY)
        _check_fraction("dropout", self.dropout, include_one=False)
        _check_fraction("alpha", self.alpha, reason="actions live in [-1, 1]")
        for name in ("gamma_max_train", "gamma_max_deploy"):
            _check_fraction(name, getattr(self, name), reason="so the gain γ never flips a command's sign")
        # JSON gives lists; store tuples so the config stays hashable and immutable.
        for name in ("temperature_corners_c", "current_corners", "voltage_corners", "nominal_telemetry"):
            object.__setattr__(self, name, _finite_floats(name, getattr(self, name)))
        object.__setattr__(
            self, "passthrough_indices", _as_tuple("passthrough_indices", self.passthrough_indices)
        )
        _check_corners("temperature_corners_c", self.temperature_corners_c, rising=True)
        _check_corners("current_corners", self.current_corners, rising=True)
        _check_corners("voltage_corners", self.voltage_corners, rising=False)
        check_passthrough_indices(self.passthrough_indices, self.action_dim)
        self._check_nominal_telemetry()

    @property
    def gate_onsets(self) -> tuple[float, float, float]:
        """Per-channel (T, C, V) telemetry value where the gate starts to open."""
        return (self.temperature_corners_c[0], self.current_corners[0], self.voltage_corners[0])

    @property
    def gate_widths(self) -> tuple[float, float, float]:
        """Per-channel signed distance from onset to full opening (negative for voltage)."""
        corners = (self.temperature_corners_c, self.current_corners, self.voltage_corners)
        return tuple(full - onset for onset, full in corners)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with the checkpoint `type` and format version first."""
        values = {key: list(v) if isinstance(v, tuple) else v for key, v in asdict(self).items()}
        return {"type": TEAR_ADAPTER_TYPE, "format_version": CONFIG_FORMAT_VERSION, **values}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TeARConfig:
        """Inverse of `to_dict`; rejects other checkpoint types, newer formats and unknown keys."""
        data = dict(data)
        kind = data.pop("type", None)
        if kind != TEAR_ADAPTER_TYPE:
            raise ValueError(f'config "type" is {kind!r}, expected {TEAR_ADAPTER_TYPE!r}')
        version = data.pop("format_version", None)
        if version != CONFIG_FORMAT_VERSION:
            raise ValueError(
                f"config format_version is {version!r}; "
                f"this lerobot_tear reads version {CONFIG_FORMAT_VERSION}"
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown TeARConfig keys {unknown}; known keys are {sorted(known)}")
        missing = [name for name in ("state_dim", "action_dim") if name not in data]
        if missing:
            raise ValueError(f"config is missing required keys {missing}")
        return cls(**data)

    def save(self, path: str | Path) -> None:
        """Write the config as indented JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> TeARConfig:
        """Read a config written by `save`, naming the file in any error."""
        data = read_json_object(path, "TeAR config")
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError) as error:
            raise ValueError(f"TeAR config {path}: {error}") from error

    def _check_nominal_telemetry(self) -> None:
        if len(self.nominal_telemetry) != len(TELEMETRY_CHANNELS):
            raise ValueError(f"nominal_telemetry must be (T, C, V), got {self.nominal_telemetry}")
        for channel, value, onset, width in zip(
            TELEMETRY_CHANNELS, self.nominal_telemetry, self.gate_onsets, self.gate_widths, strict=True
        ):
            if (value - onset) / width > 0.0:
                raise ValueError(
                    f"nominal_telemetry {channel}={value!r} must lie inside the gate's nominal band "
                    f"(onset {onset:g})"
                )


def _check_positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}={value!r} must be a positive integer")


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not one of {list(choices)}")


def _check_fraction(name: str, value: Any, *, reason: str = "", include_one: bool = True) -> None:
    number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not (number and value >= 0.0 and (value <= 1.0 if include_one else value < 1.0)):
        interval = "[0, 1]" if include_one else "[0, 1)"
        raise ValueError(f"{name}={value!r} must be in {interval}" + (f" ({reason})" if reason else ""))


def _as_tuple(name: str, values: Any) -> tuple[Any, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValueError(f"{name} must be a sequence, got {values!r}")
    return tuple(values)


def _finite_floats(name: str, values: Any) -> tuple[float, ...]:
    try:
        numbers = tuple(float(v) for v in _as_tuple(name, values))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers, got {values!r}") from None
    if not all(math.isfinite(v) for v in numbers):
        raise ValueError(f"{name}={numbers} must be finite")
    return numbers


def check_passthrough_indices(indices: Sequence[int], size: int) -> None:
    """Raise ValueError unless `indices` (the action indices left untouched) are distinct ints in [0, size)."""
    for index in indices:
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < size:
            raise ValueError(f"passthrough_indices entry {index!r} is not an action index in [0, {size})")
    if len(set(indices)) != len(indices):
        raise ValueError(f"passthrough_indices {tuple(indices)} has duplicates")


def _check_corners(name: str, corners: tuple[float, ...], *, rising: bool) -> None:
    if len(corners) != 2:
        raise ValueError(f"{name} must be two numbers (onset, full), got {corners}")
    onset, full = corners
    if (full > onset) != rising or full == onset:
        direction = "above" if rising else "below"
        raise ValueError(f"{name}={corners}: the full-opening corner must lie {direction} the onset")
