"""The effect registry: one class per physical effect, registered under a stable name, composed through hooks.

An effect is a `Component` subclass registered with `@Effect.register_subclass("name")` (LeRobot's
`RobotConfig.register_subclass` pattern). It owns its parameters and implements one or more *hook points*
(methods named in `HOOKS`); the servo model (`lerobot_tear.servo.model.ServoBank`) calls, at each hook
point of every physics step, the hook of every enabled effect that implements it, in registration order,
passing the value computed so far and the bank (whose arrays are the step's context). Nothing else is
needed for the model, `lerobot-tear effects`, the `--effects` spec language, calibrated-model files and the
model-gap workflow to see a new effect.

A user's effect lives in the user's own module; it is registered when that module is imported, either

- through the entry-point group `lerobot_tear.effects` of an installed distribution
  (`[project.entry-points."lerobot_tear.effects"] my_effects = "my_package.effects"`), loaded the first time
  the registry is listed, or
- with `--effect_modules=my_package.effects` (a dotted module or a `.py` file path) on any command that
  builds a model (`sim-record`, `emulate`, `demo`, `effects`, `train`), or `load_effect_modules(...)`.

See `docs/servo-model.md` for the hook table and a worked example (a cable-harness spring on one joint).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable, Iterable
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from lerobot_tear.servo.parameter import Component

if TYPE_CHECKING:
    from lerobot_tear.servo.model import ServoBank

TELEMETRY_CHANNELS = ("position", "velocity", "load", "current", "voltage", "temperature", "status")
REFERENCE_TEMPERATURE_C = 25.0
"""Temperature at which temperature-dependent parameters are given (R25, kt25, friction)."""
ENTRY_POINT_GROUP = "lerobot_tear.effects"

HOOKS: dict[str, str] = {
    # before the step: the simulator asks what pushes on the joints from outside ([n_envs, n_servos])
    "external_torque": "joint: torque [N·m] from outside the servo (payload, cable spring), applied by the simulator",
    # every physics step, in this order
    "goal": "firmware input: goal [steps] in effect now (NaN: no goal has arrived yet)",
    "bus_voltage": "supply: bus voltage [V] seen by every servo of an arm ([n_envs, 1]), from the source voltage",
    "encoder": "sensing: encoder reading [steps, unrounded] of the joint angle, used by the loop and reported",
    "position_gain": "firmware loop: duty per step of position error",
    "demand": "firmware loop: duty the position loop asks for, before the torque limit (bank.error_steps holds the error)",
    "output_limit": "protection: largest |duty| the firmware allows now",
    "motor_speed": "transmission: motor-side speed [rad/s, output-shaft units] that sets the back-EMF",
    "back_emf": "electrical: back-EMF [V] (starts at 0; bank.back_emf_constant and bank.motor_speed are set)",
    "limit_duty": "firmware: duty after the current limit (bank.v_bus, bank.resistance, bank.emf are set)",
    "transmit": "transmission: torque [N·m] reaching the joint from the motor torque kt·i",
    "damping": "friction: viscous damping [N·m·s/rad] of each joint (the gear train's, not the motor's back-EMF)",
    "friction": "friction: Coulomb / static friction budget [N·m] of each joint (bank.motor_torque_nm, "
    "bank.viscous_nm_s_per_rad and bank.load_nm are set)",
    # at the thermal rate (every THERMAL_INTERVAL_S; bank.friction_w holds the mean friction loss since)
    "ambient": "thermal surroundings: air temperature [°C] around the servos ([n_envs, 1])",
    "heat": "thermal: heat sources [W] into the winding and case nodes (a `Heat`)",
    "resistance": "electrical: winding resistance [Ω] at the winding temperature",
    "torque_constant": "electrical: torque constant [N·m/A], output shaft, at the winding temperature",
    "back_emf_constant": "electrical: back-EMF constant [V·s/rad], output shaft, at the winding temperature",
    # when parameters change
    "thermal_network": "thermal: the network's capacities and resistances (a `ThermalNetwork`)",
    # when the registers are sampled
    "sensed": "sensing: physical readings (a `Readings`) before noise and register quantisation",
    "status": "protection: Status register bits",
    # events (called on control-table writes, with env and servo index)
    "on_torque_enable": "event: torque was switched on for (env, servo)",
    "on_goal_write": "event: Goal_Position was written for (env, servo): two ints, or two index arrays when every "
    "servo's goal was written at once (`ServoBank.write_goals`)",
}
"""Hook points, in the order the model calls them (see `docs/servo-model.md` for the table)."""

_REGISTRY: dict[str, type[Effect]] = {}
_ENTRY_POINTS_LOADED = False
_FILE_MODULES: dict[str, str] = {}
"""Modules loaded from .py paths by `load_effect_modules`: module name → path (to load them again elsewhere)."""


class EffectModuleError(ValueError):
    """A module given to register effects cannot be loaded; the message says which and why."""


class Effect(Component):
    """Base class: a named, switchable component of the servo model. Register subclasses with
    `@Effect.register_subclass(name)` and implement any of the `HOOKS` as methods `hook(value, bank)`."""

    name: ClassVar[str] = ""
    channels: ClassVar[tuple[str, ...]] = ()
    """Telemetry channels in which the effect shows (where a model-gap fit must see an improvement)."""
    enabled_by_default: ClassVar[bool] = True
    choices: ClassVar[dict[str, tuple[str, ...]]] = {}
    """Non-numeric settings (name → allowed values), e.g. which joint a payload hangs from: user settings,
    never fitted."""
    defaults: ClassVar[dict[str, str]] = {}
    """Default value of each setting in `choices`."""
    hooks: ClassVar[frozenset[str]] = frozenset()
    """The hook points this class implements (found when it is registered)."""
    neutral: ClassVar[dict[str, float]] = {}
    """Parameter values at which the effect, switched on, changes nothing: a model with it on at these values
    replays bit for bit as the model with it off (tested per effect), so models that differ in which effects
    they have can run as environments of one batch (`lerobot_tear.servo.union`). Empty: no such values."""

    def __init__(self, enabled: bool | None = None, **values: Any) -> None:
        settings = {key: values.pop(key) for key in list(values) if key in self.choices}
        super().__init__(**values)
        self.enabled = self.enabled_by_default if enabled is None else bool(enabled)
        for key in self.choices:
            self.choose(key, settings.get(key, self.defaults.get(key, self.choices[key][0])))

    @classmethod
    def register_subclass(cls, name: str) -> Callable[[type[Effect]], type[Effect]]:
        """Class decorator: register an effect under its stable `name` (used in specs, files and reports)."""

        def register(effect: type[Effect]) -> type[Effect]:
            if not (isinstance(effect, type) and issubclass(effect, Effect)):
                raise TypeError(f"@Effect.register_subclass({name!r}) decorates Effect subclasses, got {effect!r}")
            if not name.isidentifier():
                raise ValueError(f"effect name {name!r} must be a Python identifier (letters, digits, _)")
            existing = _REGISTRY.get(name)
            if existing is not None and _qualname(existing) != _qualname(effect):
                raise ValueError(
                    f"effect name {name!r} is already registered by {_qualname(existing)}; choose another name "
                    f"for {_qualname(effect)}"
                )
            unknown = set(effect.channels) - set(TELEMETRY_CHANNELS)
            if unknown or not effect.channels:
                raise TypeError(
                    f"{effect.__name__}.channels must name telemetry channels from {TELEMETRY_CHANNELS}, "
                    f"got {effect.channels!r}"
                )
            specs = effect.parameter_specs()
            for parameter, value in effect.neutral.items():
                spec = specs.get(parameter)
                if spec is None or not spec.min <= value <= spec.max:
                    raise TypeError(
                        f"{effect.__name__}.neutral[{parameter!r}] = {value!r} must be a value within the bounds of one "
                        f"of its parameters ({', '.join(f'{n} [{p.min:g}, {p.max:g}]' for n, p in specs.items())})"
                    )
            effect.name = name
            effect.hooks = frozenset(h for h in HOOKS if getattr(effect, h, None) is not getattr(Effect, h, None))
            unknown_methods = {
                attr for attr in vars(effect) if attr.startswith("on_") and attr not in HOOKS
            }
            if unknown_methods:
                raise TypeError(f"{effect.__name__} defines {sorted(unknown_methods)}, which are no hook points")
            _REGISTRY[name] = effect
            return effect

        return register

    def reset(self, bank: ServoBank) -> None:
        """Size any per-servo state (timers, histories) for `bank` (`bank.shape` is [n_envs, n_servos])."""

    def reset_env(self, bank: ServoBank, env: int) -> None:
        """Clear one environment's state (that environment is being reset); default: nothing kept."""

    def restore_env(self, bank: ServoBank, env: int, logged: dict[str, np.ndarray]) -> None:
        """Set the state of one environment that a log's readings reveal, when a replay restarts it from a logged
        row (`logged`: quantity → [servos] values read from that row, e.g. "duty", the model's signed duty);
        default: the reset state stands."""

    @property
    def label(self) -> str:  # type: ignore[override]
        return self.name

    def settings(self) -> dict[str, str]:
        """Current values of the non-numeric settings in `choices`."""
        return {name: getattr(self, name) for name in self.choices}

    def choose(self, name: str, value: str) -> None:
        """Set a non-numeric setting, checking it against its allowed values."""
        allowed = self.choices.get(name)
        if allowed is None:
            raise ValueError(f"{self.name} has no setting {name!r}")
        if value not in allowed:
            raise ValueError(f"{self.name}.{name} must be one of {', '.join(allowed)}; got {value!r}")
        object.__setattr__(self, name, value)

    @classmethod
    def description(cls) -> str:
        """First paragraph of the class docstring."""
        return " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())

    @classmethod
    def describe(cls) -> dict[str, Any]:
        """What `lerobot-tear effects --json` prints for this effect."""
        return {
            "name": cls.name,
            "description": cls.description(),
            "channels": list(cls.channels),
            "hooks": sorted(cls.hooks, key=list(HOOKS).index),
            "module": cls.__module__,
            "enabled_by_default": cls.enabled_by_default,
            "params": {name: spec.as_dict() for name, spec in cls.parameter_specs().items()},
            "choices": {name: list(values) for name, values in cls.choices.items()},
        }

    def __repr__(self) -> str:
        state = "on" if self.enabled else "off"
        values = [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.parameters().items()]
        values += [f"{k}={v}" for k, v in self.settings().items()]
        return f"{self.name}[{state}]({', '.join(values)})"


def _qualname(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def registered_effects() -> dict[str, type[Effect]]:
    """Every registered effect class by name: the library's, then installed entry points', then any loaded
    with `load_effect_modules`, in registration order."""
    import lerobot_tear.servo.effects  # noqa: F401  (registers the library)

    global _ENTRY_POINTS_LOADED
    if not _ENTRY_POINTS_LOADED:
        _ENTRY_POINTS_LOADED = True
        for point in entry_points(group=ENTRY_POINT_GROUP):
            try:
                point.load()
            except Exception as error:  # a broken plugin must say so, not hide the library
                raise ImportError(
                    f"effect plugin {point.name!r} ({point.value}) of the {ENTRY_POINT_GROUP!r} entry points "
                    f"failed to load: {error}"
                ) from error
    return dict(_REGISTRY)


def load_effect_modules(modules: Iterable[str] | str) -> None:
    """Import modules that register effects: dotted names (`my_package.effects`) or `.py` file paths,
    comma-separated in one string or as a list."""
    if isinstance(modules, str):
        modules = [m for m in (part.strip() for part in modules.split(",")) if m]
    for module in modules:
        if module.endswith(".py") or "/" in module:
            path = Path(module)
            if not path.is_file():
                raise EffectModuleError(f"--effect_modules: no such file {path}")
            name = f"lerobot_tear_user_effects.{path.stem}"
            if name in sys.modules:
                continue
            spec = importlib.util.spec_from_file_location(name, path)
            loaded = importlib.util.module_from_spec(spec)
            sys.modules[name] = loaded
            spec.loader.exec_module(loaded)
            _FILE_MODULES[name] = str(path.resolve())
        else:
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as error:
                raise EffectModuleError(
                    f"--effect_modules: cannot import {module!r} ({error}); give a module on the Python path "
                    "or the path of a .py file"
                ) from None


def effect_modules_of(model: Any) -> list[str]:
    """What `load_effect_modules` needs, in another process, to register the effects of `model` that are not the
    library's (their dotted modules, or the .py paths they were loaded from)."""
    modules = []
    for effect in model.effects:
        module = type(effect).__module__
        if module.startswith("lerobot_tear.servo.effects"):
            continue
        module = _FILE_MODULES.get(module, module)
        if module not in modules:
            modules.append(module)
    return modules
