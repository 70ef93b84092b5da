"""What the forecast believes before it sees a servo heat: the servo model's network with a spread on it.

The network's case node (`thermal_rc`: C_case, R_case→ambient) sets where a servo settles and how fast.
Each gets a log-normal prior centred on the model's value, as wide as the 95 % interval its provenance
records (a calibrated-model file's fit), or `ThermalPrior.parameter_spread` when it records none (a
nominal or user value), never narrower than `parameter_spread_floor` (a fit describes the arm it was fitted
on; another arm, mounting or room differs by more). The forecast represents the prior by a Gauss–Hermite
quadrature over the two (`members`): each member is one network, weighted by its quadrature weight.

Two further unknowns are estimated as states, since the telemetry informs them continuously:

- the **heat gain** k, a factor on the Joule heat i²·R(T) computed from the measured current: the 6.5 mA
  Present_Current LSB and the 12 V winding's R25 are both unverified (the public SO-101 load sweep's own
  notes call its current "uncalibrated register units"), so k starts at 1 with `heat_gain_spread`;
- the **ambient offset** b, added to the room temperature: the room is rarely measured at the arm, and the
  board's idle heat (V·I_idle) is an estimate, which shifts every equilibrium the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lerobot_tear.servo.model import ServoModel

NETWORK_PARAMETERS = ("thermal_rc.c_case_j_per_k", "thermal_rc.r_case_ambient_k_per_w")
"""The servo-model parameters the forecast treats as uncertain, in quadrature order."""
Z95 = 1.959964
"""The standard normal's 97.5 % quantile: a 95 % interval spans ±Z95 standard deviations."""


@dataclass(frozen=True)
class ThermalPrior:
    """How uncertain the forecast is about a servo before telemetry arrives; spreads are 95 % factors
    (×/÷) or half-widths."""

    parameter_spread: float = 1.5
    """95 % factor of a network parameter whose provenance gives no interval (nominal values): the public
    estimates of the SO-101 servo's case span 40–60 J/K and 20–35 K/W, about ×/÷ 1.2–1.3, widened for mountings."""
    parameter_spread_floor: float = 1.25
    """Narrowest 95 % factor a fitted interval is taken as: a fit's interval describes the runs it was fitted
    on; fits of the same servo on different runs of the load sweep differ by about ×/÷ 1.1 (C_case 62–75 J/K
    leaving out one run each), and another session or mounting by more."""
    heat_gain_spread: float = 2.0
    """95 % factor of the heat gain k on the Joule heat computed from the measured current."""
    ambient_spread_c: float = 6.0
    """95 % half-width of the ambient offset b [K]: room temperature and idle heat."""
    current_per_k_sd: float = 0.0025
    """Standard deviation [1/K] of the present load's current rise per kelvin around the servo model's held-torque
    rise (kt_derating, +0.12 %/K): ours, as wide as the load sweep's 800 g hold (~+0.4 %/K) is from it, so that
    a heat-up teaches it (`lerobot_tear.health.sensitivity`)."""
    quadrature_points: int = 5
    """Gauss–Hermite points per network parameter (members = points²)."""

    def __post_init__(self) -> None:
        for name in ("parameter_spread", "parameter_spread_floor", "heat_gain_spread"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 1.0):
                raise ValueError(f"{name} is a 95 % factor (×/÷), so it must be above 1, got {value!r}")
        if not (math.isfinite(self.current_per_k_sd) and self.current_per_k_sd >= 0.0):
            raise ValueError(f"current_per_k_sd must be a non-negative number per kelvin, got {self.current_per_k_sd!r}")
        if not (math.isfinite(self.ambient_spread_c) and self.ambient_spread_c > 0.0):
            raise ValueError(f"ambient_spread_c must be a positive number of kelvin, got {self.ambient_spread_c!r}")
        if isinstance(self.quadrature_points, bool) or not isinstance(self.quadrature_points, int) or not 1 <= self.quadrature_points <= 9:
            raise ValueError(f"quadrature_points must be a whole number from 1 to 9, got {self.quadrature_points!r}")

    @property
    def heat_gain_sd(self) -> float:
        """Standard deviation of k (a Gaussian state around 1)."""
        return (self.heat_gain_spread - 1.0 / self.heat_gain_spread) / (2.0 * Z95)

    @property
    def ambient_sd_c(self) -> float:
        return self.ambient_spread_c / Z95


@dataclass(frozen=True)
class Members:
    """The quadrature over the network parameters, per joint: `values[name]` is `[n_joints, n_members]`."""

    values: dict[str, np.ndarray]
    log_weights: np.ndarray
    """[n_members] log quadrature weights (the prior), the same for every joint."""
    log_sd: dict[str, np.ndarray]
    """Per parameter, [n_joints] standard deviation of its logarithm, and where it came from in `sources`."""
    sources: dict[str, list[str]]

    @property
    def count(self) -> int:
        return self.log_weights.shape[0]


def members(model: ServoModel, joints: Sequence[str], prior: ThermalPrior) -> Members:
    """The prior's quadrature members for each of `joints` (servos of `model`)."""
    components = model.components()
    nodes, weights = np.polynomial.hermite_e.hermegauss(prior.quadrature_points)
    weights = weights / weights.sum()
    grids = np.meshgrid(*(nodes for _ in NETWORK_PARAMETERS), indexing="ij")
    log_weights = np.log(np.prod(np.meshgrid(*(weights for _ in NETWORK_PARAMETERS), indexing="ij"), axis=0)).ravel()
    index = [model.servo_names.index(joint) for joint in joints]
    values, log_sd, sources = {}, {}, {}
    for qualified, grid in zip(NETWORK_PARAMETERS, grids, strict=True):
        prefix, _, name = qualified.partition(".")
        component = components[prefix]
        spec = component.parameter_specs()[name]
        centre = np.broadcast_to(np.asarray(component.parameters()[name], dtype=float), (model.n_servos,))[index]
        sd, source = _log_sd(component.provenance(name).interval_95, index, model.n_servos, prior)
        spread = np.exp(np.log(centre)[:, None] + sd[:, None] * grid.ravel()[None, :])
        values[qualified] = np.clip(spread, spec.min, spec.max)  # a member never leaves the parameter's bounds
        log_sd[qualified], sources[qualified] = sd, source
    return Members(values, log_weights, log_sd, sources)


def _log_sd(interval: object, index: list[int], n_servos: int, prior: ThermalPrior) -> tuple[np.ndarray, list[str]]:
    """Standard deviation of log(value) per joint: from a fitted 95 % interval, else the default spread."""
    floor = math.log(prior.parameter_spread_floor) / Z95
    default = math.log(prior.parameter_spread) / Z95
    if interval is None:
        return np.full(len(index), default), ["no interval recorded: default spread"] * len(index)
    bounds = np.asarray(interval, dtype=float)
    bounds = np.broadcast_to(bounds, (n_servos, 2))[index] if bounds.ndim == 1 else bounds[index]
    with np.errstate(divide="ignore", invalid="ignore"):
        sd = (np.log(bounds[:, 1]) - np.log(bounds[:, 0])) / (2.0 * Z95)
    known = np.isfinite(sd) & (sd > 0)
    out = np.where(known, np.maximum(sd, floor), default)
    return out, ["fitted 95 % interval" if k else "no interval for this servo: default spread" for k in known]
