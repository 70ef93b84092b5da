"""Teacher-forced replay: the servo model's channels predicted from a telemetry log's own measurements.

Each channel is driven by the measured values of the others, so a residual points at the physics of that
channel alone (the model-gap workflow screens candidate effects this way before it free-runs them;
free-running replay through the twin is `lerobot_tear.sim.replay.free_running`):

- **current** (electrical): Present_Current = |d·i| with i = (d·V − e(ω))/R(T_w), from the measured duty d
  (Present_Load), supply voltage V and speed ω — algebraic, vectorised over every row at once;
- **voltage** (supply): V_bus = V_source − R_source·(Σ measured currents + idle), through the supply hooks;
- **temperature** (thermal): the thermal network driven by the Joule heat of the measured current, i²·R(T_w),
  with i = Present_Current/|d| where the duty resolves it (|d| ≥ `MIN_DUTY_FOR_CURRENT`) and the electrical
  prediction elsewhere; linear given the heat, so it runs as exact zero-order-hold filters
  (`ThermalNetwork.simulate`), iterated a few times for copper's R(T_w) feedback.

Rows are aligned with the log's; every episode starts from its own first measured temperature. Parameters may
carry a leading candidate axis (`ParameterVector.set_batch(values, layout="replay")`): the predictions then
are `[K, n_rows, n_joints]`, one per candidate, computed in the same call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from lerobot_tear.servo.control_table import duty_from_load
from lerobot_tear.servo.model import OperatingConditions, Readings, ServoModel
from lerobot_tear.servo.thermal import ThermalNetwork

TEACHER_FORCED_CHANNELS = ("current", "voltage", "temperature")
MIN_DUTY_FOR_CURRENT = 0.05
"""Below this |duty| the 6.5 mA Present_Current count cannot resolve the motor current |d·i|/|d|."""
FIXED_POINT_ITERATIONS = 4
"""Passes of the thermal filter that settle copper's R(T_w) feedback (its loop gain is ≈ α·P·R_th ≈ 0.2)."""
THERMAL_CHANNEL_HOOKS = frozenset({"ambient", "resistance", "torque_constant", "back_emf_constant", "back_emf",
                                   "thermal_network"})  # fmt: skip
"""The hooks the thermal channel calls: an effect that implements none of them cannot change its windings."""


@dataclass(frozen=True)
class ReplayInputs:
    """A log's measured channels in SI units, `[n_rows, n_joints]` (times `[n_rows]`)."""

    time_s: np.ndarray
    episode: np.ndarray
    duty: np.ndarray
    velocity_rad_s: np.ndarray
    current_a: np.ndarray
    voltage_v: np.ndarray
    temperature_c: np.ndarray

    @classmethod
    def from_log(cls, log: Any) -> ReplayInputs:
        """From a `lerobot_tear.telemetry.log.TelemetryLog` (degrees/s, duty, A, V, °C as it stores them)."""
        return cls(
            time_s=log.frame["timestamp"].to_numpy(dtype=float),
            episode=log.frame["episode_index"].to_numpy(),
            duty=duty_from_load(log.channel("load")),
            velocity_rad_s=np.radians(log.channel("vel")),
            current_a=log.channel("current"),
            voltage_v=log.channel("voltage"),
            temperature_c=log.channel("temperature"),
        )


@dataclass(frozen=True)
class Prediction:
    """Predicted channels aligned with a log's rows: `channels[name]` is `[n_rows, n_joints]` (or `[K, ...]`)."""

    time_s: np.ndarray
    channels: dict[str, np.ndarray]
    winding_c: np.ndarray | None = None
    """The model's estimate of the (unmeasured) winding temperature, when the thermal channel ran."""
    case_c: np.ndarray | None = None
    """The model's estimate of the case temperature (before any sensing effect), when the thermal channel ran."""
    restart: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """Rows where a free-running segment started from the measured state (not a prediction)."""
    diverged: np.ndarray | None = None
    """Per free-running segment: the model diverged there (its rows are NaN)."""

    def __getitem__(self, channel: str) -> np.ndarray:
        return self.channels[channel]


@dataclass
class _Probe:
    """The state hooks read during replay (what a `ServoBank` holds while stepping), over log rows."""

    winding_c: Any
    case_c: Any
    time_s: Any
    supply_current_a: Any = None
    supply_conductance: Any = 0.0
    torque_constant: Any = None
    back_emf_constant: Any = None
    motor_speed: Any = None
    v_bus: Any = None


def teacher_forced(
    log: Any,
    model: ServoModel,
    channels: Sequence[str] = TEACHER_FORCED_CHANNELS,
    *,
    conditions: OperatingConditions | None = None,
) -> Prediction:
    """Predict `channels` of `log` (a `TelemetryLog` or `ReplayInputs`) with `model`, each teacher-forced.

    `conditions` gives the source voltage and ambient; by default the log's metadata, else the variant's
    nominal supply and 25 °C.
    """
    unknown = set(channels) - set(TEACHER_FORCED_CHANNELS)
    if unknown:
        raise ValueError(f"unknown teacher-forced channels {sorted(unknown)}; choose from {TEACHER_FORCED_CHANNELS}")
    inputs = log if isinstance(log, ReplayInputs) else ReplayInputs.from_log(log)
    if inputs.duty.shape[1] != model.n_servos:
        raise ValueError(f"the log has {inputs.duty.shape[1]} joints, the model {model.n_servos} servos")
    supply_v, ambient_c = _conditions(log, model, conditions)
    t = inputs.time_s[:, None]
    network = model.thermal_network()
    idle = model.motor.idle_current_a

    # thermal first: the electrical channel needs the winding temperature it estimates
    winding, case = _thermal(inputs, model, network, idle, ambient_c)
    out: dict[str, np.ndarray] = {}
    probe = _Probe(winding, case, t)
    sensed_current = _electrical(inputs, model, probe, inputs.voltage_v)
    readings = Readings(np.abs(sensed_current), inputs.voltage_v, case)
    if "voltage" in channels:
        total = inputs.current_a.sum(axis=1, keepdims=True) + model.n_servos * idle
        probe.supply_current_a = total
        v_bus = np.asarray(supply_v, dtype=float)
        for effect in model.effects.implementing("bus_voltage"):
            v_bus = effect.bus_voltage(v_bus, probe)
        readings = replace(readings, voltage_v=np.broadcast_to(v_bus, np.broadcast_shapes(np.shape(v_bus), inputs.duty.shape)))
    for effect in model.effects.implementing("sensed"):
        readings = effect.sensed(readings, probe)
    if "current" in channels:
        out["current"] = np.asarray(readings.current_a)
    if "voltage" in channels:
        out["voltage"] = np.asarray(readings.voltage_v)
    if "temperature" in channels:
        out["temperature"] = np.asarray(readings.temperature_c)
    return Prediction(inputs.time_s, out, winding_c=winding, case_c=case)


def winding_above_case(log: Any, model: ServoModel, *, conditions: OperatingConditions | None = None) -> np.ndarray:
    """[(K,) n_rows, n_joints] how much warmer than its case each winding is [K], row by row: the thermal network
    driven by the measured currents (`teacher_forced`'s thermal channel, each episode from its first reading).

    A log reads only the case (Present_Temperature). A replay restarted from a logged row needs the winding too,
    and it runs kelvins above the case while the motor works: up to 8 K at shoulder_lift in the 5 V
    identification session, where started at the case's reading the restarted motor has a copper resistance
    and torque constant that are too cool (a free-running fit then made the torque constant's temperature
    coefficient twice its true value to make up for it)."""
    prediction = teacher_forced(log, model, ("temperature",), conditions=conditions)
    return np.nan_to_num(np.asarray(prediction.winding_c) - np.asarray(prediction.case_c))


def _conditions(log: Any, model: ServoModel, conditions: OperatingConditions | None) -> tuple[float, float]:
    metadata = getattr(log, "metadata", None)
    supply = conditions.supply_v if conditions and conditions.supply_v is not None else None
    if supply is None and metadata is not None and metadata.supply_voltage_v is not None:
        supply = metadata.supply_voltage_v
    ambient = conditions.ambient_c if conditions else None
    if ambient is None and metadata is not None and metadata.ambient_temperature_c is not None:
        ambient = metadata.ambient_temperature_c
    return (model.variant.nominal_supply_v if supply is None else supply), (25.0 if ambient is None else ambient)


def _electrical(inputs: ReplayInputs, model: ServoModel, probe: _Probe, voltage_v: np.ndarray) -> np.ndarray:
    """Sensed (supply-side) current d·i [A] from measured duty, voltage and speed."""
    return _sensed_current(model, probe, inputs.duty, voltage_v, inputs.velocity_rad_s)


def predicted_sensed_current_a(
    model: ServoModel, duty: Any, voltage_v: Any, velocity_rad_s: Any, winding_c: Any, case_c: Any | None = None
) -> np.ndarray:
    """The electrical channel's sensed current d·(d·V − e(ω))/R(T_w) [A], through the model's hooks: what
    `motor_current_a` falls back on where the duty is too small for Present_Current to resolve i."""
    winding = np.asarray(winding_c, dtype=float)
    probe = _Probe(winding, winding if case_c is None else np.asarray(case_c, dtype=float), 0.0)
    return _sensed_current(model, probe, np.asarray(duty, dtype=float), voltage_v, velocity_rad_s)


def _sensed_current(model: ServoModel, probe: _Probe, duty: np.ndarray, voltage_v: Any, velocity_rad_s: Any) -> np.ndarray:
    resistance, kt = model.motor_constants(probe.winding_c, probe.case_c)
    probe.torque_constant, probe.motor_speed = kt, velocity_rad_s
    probe.back_emf_constant = model.back_emf_constant(probe.winding_c, probe.case_c)
    emf = 0.0
    for effect in model.effects.implementing("back_emf"):
        emf = effect.back_emf(emf, probe)
    return duty * (duty * voltage_v - emf) / resistance


def _thermal(
    inputs: ReplayInputs, model: ServoModel, network: ThermalNetwork, idle_a: float, ambient_c: float
) -> tuple[np.ndarray, np.ndarray]:
    """Winding and case temperatures [(K,) n_rows, n_joints] from the measured currents, episode by episode."""
    candidates = _candidate_count(model)
    shape = inputs.duty.shape if candidates is None else (candidates, *inputs.duty.shape)
    winding, case = np.empty(shape), np.empty(shape)
    for episode in np.unique(inputs.episode):
        rows = np.flatnonzero(inputs.episode == episode)
        w, c = _thermal_episode(inputs, rows, model, network, idle_a, ambient_c, candidates)
        winding[..., rows, :], case[..., rows, :] = w, c
    return winding, case


def _thermal_episode(inputs, rows, model, network, idle_a, ambient_c, candidates):
    """One episode's winding and case temperatures [(K,) rows, n_joints], every candidate's in the same arrays.

    The fixed-point passes run on [K, rows, n_joints] arrays where a candidate axis reaches them (each element
    the arithmetic of its own candidate), and the network filters each candidate's heat with its own network.
    Candidates whose values do not reach the thermal channel (a supply resistance, a sensor offset) share one
    simulation: no input then carries the candidate axis, and the one result is every candidate's."""
    t = inputs.time_s[rows]
    dt = float(np.mean(np.diff(t))) if len(rows) > 1 else 1.0  # mean: ticks on a coarse physics step alternate
    measured = inputs.temperature_c[rows]
    duty = inputs.duty[rows]
    sensed = np.abs(inputs.current_a[rows])
    voltage = inputs.voltage_v[rows]
    n = duty.shape[1]
    probe = _Probe(measured, measured, t[:, None])
    ambient = np.full((len(rows), 1), float(ambient_c))
    for effect in model.effects.implementing("ambient"):
        ambient = effect.ambient(ambient, probe)
    networks = [_network_of(network, k, n) for k in range(candidates)] if candidates else [_network_of(network, None, n)]
    per_network = any(np.ndim(getattr(network, f)) == 3 for f in _NETWORK_FIELDS)
    start = np.stack([measured[0], measured[0]], axis=-1)
    winding = measured.astype(float)
    sub = replace(inputs, duty=duty, velocity_rad_s=inputs.velocity_rad_s[rows], voltage_v=voltage)
    for _ in range(FIXED_POINT_ITERATIONS):
        resistance, _ = model.motor_constants(winding, measured)
        electrical = _electrical(sub, model, _Probe(winding, measured, t[:, None]), voltage)
        motor_current = motor_current_a(duty, sensed, np.nan_to_num(electrical))
        parts = np.broadcast_arrays(motor_current**2 * resistance, voltage * idle_a, ambient, duty)[:3]
        heat = np.nan_to_num(np.stack(parts, axis=-1))  # [(K,) rows, n, 3]
        if heat.ndim == 4 or per_network:
            states = np.stack([net.simulate(start, heat[k] if heat.ndim == 4 else heat, dt) for k, net in enumerate(networks)])
        else:
            states = networks[0].simulate(start, heat, dt)
        winding = states[..., 0]
    if candidates:
        states = np.broadcast_to(states, (candidates, *duty.shape, 2))
    return states[..., 0], states[..., 1]


def motor_current_a(duty: np.ndarray, sensed_current_a: np.ndarray, predicted_sensed_a: Any = 0.0) -> np.ndarray:
    """Motor current |i| [A] from telemetry: Present_Current is the supply-side |d·i|, so i = |I|/|d| where the
    duty resolves it (|d| ≥ `MIN_DUTY_FOR_CURRENT`); elsewhere |predicted d·i|/|d| from a prediction of the
    sensed current (the electrical channel's), and 0 at zero duty. NaN where the readings are missing."""
    duty = np.asarray(duty, dtype=float)
    magnitude = np.abs(duty)
    resolved = magnitude >= MIN_DUTY_FOR_CURRENT
    with np.errstate(divide="ignore", invalid="ignore"):
        current = np.where(resolved, np.abs(sensed_current_a), np.abs(predicted_sensed_a)) / magnitude
    return np.where(duty == 0, 0.0, current)


def _candidate_count(model: ServoModel) -> int | None:
    counts = {
        np.shape(v)[0]
        for c in model.components().values()
        for v in c.parameters().values()
        if np.ndim(v) == 3
    }
    if len(counts) > 1:
        raise ValueError(f"parameters carry different candidate counts {sorted(counts)}")
    return counts.pop() if counts else None


def _network_of(network: ThermalNetwork, candidate: int | None, n: int) -> ThermalNetwork:
    """The network of one candidate, each element shaped [n_servos]."""

    def pick(value: Any) -> Any:
        if value is None:
            return None
        value = np.asarray(value, dtype=float)
        if value.ndim == 3:
            value = value[candidate]
        return np.broadcast_to(value.reshape(-1) if value.size in (1, n) else value, (n,))

    return ThermalNetwork(*(pick(getattr(network, f)) for f in _NETWORK_FIELDS))


_NETWORK_FIELDS = ("c_winding_j_per_k", "r_winding_case_k_per_w", "c_case_j_per_k", "r_case_ambient_k_per_w")
