"""The parameter-free telemetry gate g_j ∈ [0, 1] that decides where TeAR may correct an action.

Per action index j and channel c ∈ (T, C, V), with onset b_c and signed width w_c (full − onset):

    z_c,j = clip((x_c,j − b_c) / w_c, 0, 1)        g_j = min(1, Σ_c h(z_c,j))

h is the smoothstep 3z² − 2z³ (or the identity for the "linear" shape). Any channel alone can open the gate
fully; inside the nominal band (T ≤ 42 °C, C ≤ 0.60, V ≥ 0.90 by default) g_j is exactly 0. An index whose
telemetry is not finite (a failed read reported as NaN, or ±inf) gets g_j = 0: TeAR never acts on garbage.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from lerobot_tear.tear.configuration_tear import TeARConfig


def smoothstep(z: Tensor) -> Tensor:
    """h(z) = z²(3 − 2z): 0 → 1 on [0, 1] with zero slope at both ends."""
    return z * z * (3.0 - 2.0 * z)


def linear_ramp(z: Tensor) -> Tensor:
    """h(z) = z."""
    return z


RAMPS: dict[str, Callable[[Tensor], Tensor]] = {"smoothstep": smoothstep, "linear": linear_ramp}


def faulty_readings(telemetry: Tensor) -> Tensor:
    """Boolean [..., A] mask of action indices whose (T, C, V) reading has a NaN or ±inf, from [..., A, 3]."""
    # x − x is NaN exactly when x is NaN or ±inf: fewer kernels than `~isfinite(x)` on this hot path.
    return (telemetry - telemetry).isnan().any(dim=-1)


class TelemetryGate(nn.Module):
    """g(telemetry[..., A, 3]) -> [..., A]; no learned parameters, corners are non-persistent buffers."""

    def __init__(
        self,
        onsets: tuple[float, float, float],
        widths: tuple[float, float, float],
        shape: str = "smoothstep",
    ) -> None:
        super().__init__()
        if shape not in RAMPS:
            raise ValueError(f"gate shape {shape!r} is not one of {list(RAMPS)}")
        if any(width == 0.0 for width in widths):
            raise ValueError(f"gate widths {widths} must be non-zero")
        self.shape = shape
        self._ramp = RAMPS[shape]
        self.register_buffer("onsets", torch.tensor(onsets, dtype=torch.float32), persistent=False)
        self.register_buffer("widths", torch.tensor(widths, dtype=torch.float32), persistent=False)

    @classmethod
    def from_config(cls, config: TeARConfig) -> TelemetryGate:
        return cls(config.gate_onsets, config.gate_widths, config.gate_shape)

    def forward(self, telemetry: Tensor, faulty: Tensor | None = None) -> Tensor:
        """Gate per action index. Pass `faulty` (from `faulty_readings`) when it is already computed."""
        if telemetry.shape[-1] != 3:
            raise ValueError(
                f"telemetry's last axis must be (T, C, V) of size 3, got shape {tuple(telemetry.shape)}"
            )
        if faulty is None:
            faulty = faulty_readings(telemetry)
        severity = self.coordinates(telemetry).clamp(0.0, 1.0)
        gate = self._ramp(severity).sum(dim=-1).clamp(max=1.0)
        return gate.masked_fill(faulty, 0.0)

    def coordinates(self, telemetry: Tensor) -> Tensor:
        """Unclipped severity (x_c − b_c)/w_c [..., A, 3]: 0 at each channel's onset, 1 where it is fully open."""
        return (telemetry - self.onsets) / self.widths

    def extra_repr(self) -> str:
        return f"shape={self.shape!r}, onsets={self.onsets.tolist()}, widths={self.widths.tolist()}"
