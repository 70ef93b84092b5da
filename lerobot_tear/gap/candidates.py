"""The candidates: the servo model's registered effects, each as a hypothesis the data can test.

Every effect in the registry is a candidate (`lerobot_tear.servo.effect.registered_effects`, a user's own
included): its `channels` (where a fit must show an improvement), the physical bounds of its parameters,
and the way it is screened. Which parameters to fit, which settings to try, whether a value per joint makes
sense, which effects it aliases with and its **discriminating regressor** live in this module, in a table
keyed by effect name (`PROFILES`), not in the effect classes: an effect owns its physics, while how to find
it in a log — which rows show it, which regime separates it from its look-alikes — is the analysis's
knowledge, and keeping it here means an effect (a user's especially) needs nothing extra to be a candidate.
Register a profile for your own effect with `register_profile("name", EffectProfile(...))`; without one it
still is a candidate, with a generic screen: all its free parameters fitted, the screening engine chosen from
the hook points it implements, training blocks spread evenly instead of ranked by a regressor.

A regressor is a function of the measured channels only, [rows, joints]: where the effect acts and how
strongly (e.g. supply sag: the arm's total current; latency: the goal's speed; backlash: the rows around a
load reversal). It ranks the training blocks a free-running fit uses and is what the report plots each
accepted effect's residual against.

Engines: an effect whose hooks all act on the electrical, supply, thermal or sensing side is screened
teacher-forced (current, voltage and temperature predicted from the other measurements: milliseconds for
many candidates); any other is screened free-running on the training blocks its regressor ranks highest.
A payload and the torque constant's derating are fitted and validated by the static torque balance of the holds
("static_hold", `lerobot_tear.gap.statics`): a weight, or a motor that needs more current per N·m as it warms,
shows in a hold's load and current, not in the hold's motion (a replayed hold restarts where the gears' friction
holds it, whatever the torque).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lerobot_tear.gap.data import EFFECT_CHANNELS, GapData
from lerobot_tear.gap.replay import clone
from lerobot_tear.servo.effect import registered_effects
from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.so101 import PITCH_JOINTS

Regressor = Callable[[GapData], np.ndarray]
TEACHER_FORCED_HOOKS = frozenset({"bus_voltage", "resistance", "heat", "ambient", "thermal_network", "sensed", "back_emf"})
"""Hook points whose effect the teacher-forced channels (current, voltage, temperature) see directly."""
THERMAL_HOOKS = frozenset({"resistance", "heat", "ambient", "thermal_network", "sensed"})
HOLD_SPEED_DEG_S = 2.0


# --- regressors: functions of the measured channels only ------------------------------------------------------------


def _episode_time(data: GapData) -> np.ndarray:
    t, e = data.time_s, data.episode_index
    first = {int(k): t[np.flatnonzero(e == k)[0]] for k in np.unique(e)}
    return t - np.array([first[int(k)] for k in e])


def _smoothed(values: np.ndarray, data: GapData, tau_s: float) -> np.ndarray:
    """First-order low-pass of [rows, joints] `values`, restarted at each episode."""
    out = np.empty_like(values, dtype=float)
    t, e = data.time_s, data.episode_index
    state = None
    for i in range(len(values)):
        if i == 0 or e[i] != e[i - 1]:
            state = np.zeros(values.shape[1])
            dt = 0.0
        else:
            dt = t[i] - t[i - 1]
        a = dt / (tau_s + dt) if dt > 0 else 0.0
        state = state + a * (values[i] - state)
        out[i] = state
    return out


def total_current(data: GapData) -> np.ndarray:
    total = np.nansum(data.channel("current"), axis=1, keepdims=True)
    return np.broadcast_to(total, data.channel("current").shape)


def current_times_warming(data: GapData) -> np.ndarray:
    return data.channel("current") * (data.channel("temperature") - 25.0)


def held_load_times_warming(data: GapData) -> np.ndarray:
    return holding(data) * np.abs(data.channel("load")) * (data.channel("temperature") - 25.0)


def slow_heat(data: GapData) -> np.ndarray:
    return _smoothed(data.channel("current") ** 2, data, 600.0)


def fast_heat(data: GapData) -> np.ndarray:
    current = data.channel("current") ** 2
    return _smoothed(current, data, 15.0) - _smoothed(current, data, 600.0)


def elapsed(data: GapData) -> np.ndarray:
    return np.broadcast_to(_episode_time(data)[:, None], data.channel("current").shape)


def near_current_limit(data: GapData, model: ServoModel | None = None) -> np.ndarray:
    limits = np.array([_protection_current(data, j) for j in data.joints])
    return np.clip(data.channel("current") / limits - 0.8, 0.0, None)


def _protection_current(data: GapData, joint: str) -> float:
    from lerobot_tear.telemetry.quality import ServoLimits

    return ServoLimits.for_arm(data.conditions.variant).protection_current_a[joint]


def high_duty(data: GapData) -> np.ndarray:
    return np.clip(np.abs(data.channel("load")) - 0.2, 0.0, None) + (data.channel("status") & 0x20 > 0)


def speed(data: GapData) -> np.ndarray:
    return np.abs(data.channel("vel"))


def velocity(data: GapData) -> np.ndarray:
    return data.channel("vel")


def moving(data: GapData) -> np.ndarray:
    """True where a joint turns faster than a hold's speed (per row and joint)."""
    return np.abs(data.channel("vel")) > HOLD_SPEED_DEG_S


def moving_direction(data: GapData) -> np.ndarray:
    return np.where(moving(data), np.sign(data.channel("vel")), 0.0)


def loaded_motion(data: GapData) -> np.ndarray:
    """|duty| where the joint moves: the torque its gears transmit in motion (a hold's is set by the friction band)."""
    return np.where(moving(data), np.abs(data.channel("load")), 0.0)


def friction_power(data: GapData) -> np.ndarray:
    """|duty × velocity| low-passed over 10 min: the work the gears turn into heat, on the case's time scale."""
    return _smoothed(np.abs(data.channel("load") * data.channel("vel")), data, 600.0)


def velocity_times_warming(data: GapData) -> np.ndarray:
    return data.channel("vel") * (data.channel("temperature") - 25.0)


def load_reversals(data: GapData, window_s: float = 0.3) -> np.ndarray:
    """1 within `window_s` of a sign change of the measured duty (|duty| > 0.02 on both sides), else 0."""
    load = data.channel("load")
    sign = np.where(np.abs(load) > 0.02, np.sign(load), 0.0)
    out = np.zeros(load.shape)
    t, e = data.time_s, data.episode_index
    for j in range(load.shape[1]):
        nz = np.flatnonzero(sign[:, j])
        flips = nz[1:][(sign[nz[1:], j] != sign[nz[:-1], j]) & (e[nz[1:]] == e[nz[:-1]])]
        for row in flips:
            out[np.abs(t - t[row]) <= window_s, j] = 1.0
    return out


def holding(data: GapData) -> np.ndarray:
    """1 where a joint is at rest and its goal is not moving."""
    goal_speed = np.abs(np.gradient(data.channel("goal_pos"), axis=0)) / max(data.period_s, 1e-9)
    return ((np.abs(data.channel("vel")) < HOLD_SPEED_DEG_S) & (goal_speed < HOLD_SPEED_DEG_S)).astype(float)


def held_load(data: GapData) -> np.ndarray:
    return holding(data) * np.abs(data.channel("load"))


def goal_speed(data: GapData) -> np.ndarray:
    return np.gradient(data.channel("goal_pos"), axis=0) / max(data.period_s, 1e-9)


def tracking_error(data: GapData) -> np.ndarray:
    return data.channel("goal_pos") - data.channel("pos")


def constant(data: GapData) -> np.ndarray:
    return np.ones(data.channel("current").shape)



# --- profiles ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EffectProfile:
    """How the analysis treats one effect (see the module docstring)."""

    regressor: Regressor | None = None
    regressor_name: str = ""
    """What the regressor is, for the report (e.g. "total current [A]")."""
    parameters: tuple[str, ...] | None = None
    """The effect's parameters to fit (default: all its free ones); the others keep their values."""
    separate_parameters: bool = False
    """Each parameter is its own candidate (a sensor offset on current is not one on voltage)."""
    settings: tuple[dict[str, str], ...] = ({},)
    """Settings to try, each its own candidate (e.g. which joint a payload hangs from)."""
    per_joint: bool = False
    """After the shared value is accepted, a value per joint is tried as a refinement."""
    aliases: tuple[str, ...] = ()
    """Effects it is near-aliased with (the report says whether the data separate them, and by what)."""
    separating_regime: str = ""
    """The regime that tells it from its aliases."""
    engine: str | None = None
    """"teacher_forced" or "free_running"; default from the hook points."""
    engines: dict[str, str] = field(default_factory=dict)
    """Per parameter (with `separate_parameters`), the engine."""
    parameter_channels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Per parameter (with `separate_parameters`), the log channels it claims (default: the effect's)."""
    requires: tuple[str, ...] = ()
    """Channels that must be measured for the data to test it at all."""
    rest_torque_free: bool = False
    """With the static engine: each joint's torque of rest above the gears' back-driven edge is fitted alongside
    (`HoldBalance`'s `rest_fitted_on`), so only how the held duty changes as the servo warms identifies the effect
    (a payload's constant torque would alias with it)."""
    derived: Callable[[dict[str, float]], tuple[str, float, str]] | None = None
    """A quantity the data identify better than the parameters (name, value, unit), e.g. a payload's torque."""


PROFILES: dict[str, EffectProfile] = {
    "supply_sag": EffectProfile(total_current, "total current of the arm [A]", aliases=("copper_tempco", "sensor_bias"),
                                separating_regime="voltage readings against the arm's total current (common to every "
                                                  "joint; a reading offset is the same at any current)",
                                requires=("voltage", "current")),
    "copper_tempco": EffectProfile(current_times_warming, "current × (T − 25 °C) [A·K]", aliases=("kt_derating", "supply_sag"),
                                   separating_regime="current per duty at low speed, hot against cool (teacher-forced electrical)",
                                   requires=("current", "temperature")),
    "kt_derating": EffectProfile(held_load_times_warming, "held |duty| × (T − 25 °C) [K]", aliases=("copper_tempco",),
                                 separating_regime="duty needed to hold a load as the servo warms (static balance; copper "
                                                   "changes the current that duty draws, the torque constant does not)",
                                 engine="static_hold", rest_torque_free=True, requires=("temperature", "load")),
    "thermal_rc": EffectProfile(slow_heat, "current² low-passed over 10 min [A²]", per_joint=True, requires=("temperature",)),
    "thermal_coupling": EffectProfile(fast_heat, "current² low-passed over 15 s minus the slow part [A²]",
                                      requires=("temperature",)),
    "ambient_drift": EffectProfile(elapsed, "time since the episode started [s]", requires=("temperature",)),
    "current_limit": EffectProfile(near_current_limit, "current above 80 % of Protection_Current [share]",
                                   requires=("current",)),
    "overload_protection": EffectProfile(high_duty, "|duty| above 20 % and overload flags", requires=("load",)),
    "back_emf": EffectProfile(speed, "|velocity| [deg/s]", requires=("vel",)),
    "coulomb_friction": EffectProfile(moving_direction, "direction of motion (sign of velocity)", per_joint=True,
                                      aliases=("viscous_friction",),
                                      separating_regime="slow motion (Coulomb) against fast motion (viscous)"),
    "viscous_friction": EffectProfile(velocity, "velocity [deg/s]", per_joint=True, aliases=("coulomb_friction",),
                                      separating_regime="fast motion (viscous) against slow motion (Coulomb)",
                                      requires=("vel",)),
    "thermal_friction": EffectProfile(velocity_times_warming, "velocity × (T − 25 °C) [deg·K/s]",
                                      aliases=("coulomb_friction", "viscous_friction"),
                                      separating_regime="motion hot against motion cool (the grease's friction falls "
                                                        "as the case warms; a refitted constant friction is the same "
                                                        "at both)",
                                      requires=("vel", "temperature")),
    "gear_efficiency": EffectProfile(loaded_motion, "|duty| in motion", aliases=("coulomb_friction",),
                                     separating_regime="motion under a large duty (mesh friction grows with the torque "
                                                       "transmitted) against motion under a small one"),
    "friction_heat": EffectProfile(friction_power, "|duty × velocity| low-passed over 10 min [deg/s]",
                                   requires=("vel", "temperature")),
    "backlash": EffectProfile(load_reversals, "rows around a load reversal (sign change of duty)", per_joint=True),
    "dead_zone": EffectProfile(holding, "holds (joint at rest, goal still)"),
    "latency": EffectProfile(goal_speed, "goal speed [deg/s]", aliases=("controller_gain",),
                             separating_regime="motion (a delay lags by goal speed × delay) against holds under load "
                                               "(a gain changes the droop, a delay does not)"),
    "controller_gain": EffectProfile(tracking_error, "tracking error (goal − position) [deg]", aliases=("latency",),
                                     separating_regime="holds under load (droop ∝ 1/gain) against motion"),
    "payload": EffectProfile(held_load, "held |duty|", parameters=("mass_kg",), engine="static_hold",
                             separating_regime="the held load of the joint the weight hangs from and of every joint "
                                               "between it and the weight",
                             settings=tuple({"joint": j} for j in PITCH_JOINTS),
                             derived=lambda v: ("torque_nm", v["mass_kg"] * 9.81 * v["lever_m"], "N·m")),
    "sensor_bias": EffectProfile(constant, "constant", separate_parameters=True,
                                 engines={"position_deg": "free_running", "current_a": "teacher_forced",
                                          "voltage_v": "teacher_forced", "temperature_c": "teacher_forced"},
                                 parameter_channels={"position_deg": ("pos",), "current_a": ("current",),
                                                     "voltage_v": ("voltage",), "temperature_c": ("temperature",)}),
}
"""Every effect of the library (`LIBRARY_ORDER`); a user's own registered effects get `EffectProfile()` (a generic screen)."""


def register_profile(name: str, profile: EffectProfile) -> None:
    """Tell the analysis how to treat your own effect `name` (a regressor, parameters, settings, aliases)."""
    PROFILES[name] = profile


def profile_of(name: str) -> EffectProfile:
    return PROFILES.get(name, EffectProfile())


# --- candidates -------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Candidate:
    """One hypothesis: switch `effect` on (or refit it) with `settings`, fitting `parameters`."""

    effect: str
    parameters: tuple[str, ...]
    """Qualified names to fit (`payload.mass_kg`, `thermal_rc.c_case_j_per_k[elbow_flex]`)."""
    channels: tuple[str, ...]
    """Log channels the effect claims (`Effect.channels`)."""
    engine: str
    action: str
    """"add" (the starting model has it off) or "refit" (on, its parameters refitted)."""
    settings: tuple[tuple[str, str], ...] = ()
    sharing: str = "shared"
    """"shared" (one value for every servo) or "per joint"."""

    @property
    def label(self) -> str:
        extra = [f"{k}={v}" for k, v in self.settings]
        if profile_of(self.effect).separate_parameters and self.parameters:
            extra.append(self.parameters[0].split(".", 1)[1].split("[")[0])
        if self.sharing == "per joint":
            extra.append("per joint")
        return self.effect + (f" ({', '.join(extra)})" if extra else "")

    @property
    def profile(self) -> EffectProfile:
        return profile_of(self.effect)

    def model(self, base: ServoModel) -> ServoModel:
        """A copy of `base` with the effect on and its settings chosen (parameters as in `base`)."""
        model = clone(base)
        effect = model.effects[self.effect]
        effect.enabled = True
        for key, value in self.settings:
            effect.choose(key, value)
        return model

    def vector(self, model: ServoModel) -> ParameterVector:
        return ParameterVector.from_names(model, list(self.parameters))

    def fitted_channels(self) -> tuple[str, ...]:
        """Channels a fit and the acceptance score: the claimed ones the replay can see change."""
        hooks = registered_effects()[self.effect].hooks
        channels = [c for c in self.channels if c != "temperature" or hooks & THERMAL_HOOKS]
        return tuple(channels) or self.channels


def candidates(model: ServoModel, data: GapData, *, exclude: tuple[str, ...] = ()) -> tuple[list[Candidate], dict[str, str]]:
    """Every registered effect as candidates against `model` (see the module docstring), and the effects the
    data cannot test with the reason (channels absent or unusable, nothing to fit)."""
    not_testable: dict[str, str] = {}
    out: list[Candidate] = []
    registered = registered_effects()
    for name in EffectSet.names():
        if name in exclude:
            continue
        effect = model.effects[name]
        profile = profile_of(name)
        channels = tuple(EFFECT_CHANNELS[c] for c in registered[name].channels)
        missing = [c for c in profile.requires if not any(data.is_usable(j, c) for j in data.joints)]
        if missing:
            reasons = sorted({r for j in data.joints for c in missing for r in data.usable.get((j, c), ())})
            not_testable[name] = f"needs {', '.join(missing)}: " + ("; ".join(reasons) or "not measured")
            continue
        free = [n for n, spec in effect.parameter_specs().items() if effect.is_free(n) and spec.max > spec.min]
        chosen = [n for n in (profile.parameters if profile.parameters is not None else free) if n in free]
        action = "refit" if effect.enabled else "add"
        if effect.enabled and not chosen:
            continue  # on, and nothing to fit: already in the model as it can be
        hooks = registered[name].hooks
        default_engine = profile.engine or ("teacher_forced" if hooks <= TEACHER_FORCED_HOOKS else "free_running")
        groups = [[p] for p in chosen] if profile.separate_parameters else [chosen]
        for settings in profile.settings:
            for group in groups:
                engine = profile.engines.get(group[0], default_engine) if group else default_engine
                claimed = profile.parameter_channels.get(group[0], channels) if group else channels
                out.append(Candidate(
                    name, tuple(f"{name}.{p}" for p in group), claimed, engine, action, tuple(settings.items()),
                ))  # fmt: skip
    return out, not_testable


def per_joint(candidate: Candidate, model: ServoModel, data: GapData) -> Candidate | None:
    """The per-joint refinement of an accepted shared candidate (None if its profile or parameters allow none)."""
    if not candidate.profile.per_joint:
        return None
    effect = model.effects[candidate.effect]
    specs = effect.parameter_specs()
    joints = [j for j in data.joints if any(data.is_usable(j, c) for c in candidate.channels)]
    names = []
    for qualified in candidate.parameters:
        parameter = qualified.split(".", 1)[1]
        if not specs[parameter].per_servo:
            return None
        names += [f"{qualified}[{j}]" for j in joints]
    return Candidate(candidate.effect, tuple(names), candidate.channels, candidate.engine, "refit",
                     candidate.settings, "per joint")  # fmt: skip
