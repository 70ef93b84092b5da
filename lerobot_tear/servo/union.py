"""Several servo models run as one: every effect any of them has switched on, and each model's parameter row.

A batch of environments runs one servo model (one effect set: the same hooks in every environment), but each
environment may hold its own parameter values (`ParameterVector.set_batch`). Models that differ in which
effects are on therefore share a batch through their union: every effect on that any of them has on, and, in
the environments of a model that has one of them off, that effect at its `Effect.neutral` values, where it
changes nothing (an effect on at its neutral values replays bit for bit as the effect off; tested per effect
in tests/sim/test_replay.py). Models whose union would need an effect without neutral values switched on in
an environment that has it off, or that hold one effect with different settings, cannot share a batch.

    union = union_of([model_a, model_b])
    vector = ParameterVector.from_names(union.model, union.names)
    vector.set_batch(union.rows[environment_models])     # environment e runs model environment_models[e]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lerobot_tear.servo.calibrated import servo_model_from_dict, servo_model_to_dict
from lerobot_tear.servo.effect import registered_effects
from lerobot_tear.servo.model import ServoModel


@dataclass(frozen=True)
class UnionModel:
    """One servo model standing for several (`union_of`): `model` with model k's values `rows[k]` of `names`."""

    model: ServoModel
    """Every effect on that any of the models has on; values as the first model's, neutral where it has one off."""
    names: tuple[str, ...]
    """The parameters (`ParameterVector` names) whose values differ between the models."""
    rows: np.ndarray
    """[K, len(names)] each model's values of `names` (an effect's neutral values where that model has it off)."""


def union_of(models: Sequence[ServoModel]) -> UnionModel | None:
    """The union of `models` (see the module docstring), or None when they cannot share a batch: other
    variants or servos, an effect's settings differing between the models that have it on, or an effect
    without neutral values that some of them have on and others off."""
    if not models:
        raise ValueError("union_of needs at least one servo model")
    files = [servo_model_to_dict(model) for model in models]
    first = files[0]
    if any(f["variant"] != first["variant"] or f["servos"] != first["servos"] or f["effects"].keys() != first["effects"].keys()
           for f in files):  # fmt: skip
        return None
    registered = registered_effects()
    effects, neutral_in = {}, [set() for _ in files]
    for name in first["effects"]:
        entries = [f["effects"][name] for f in files]
        on = [e for e in entries if e["enabled"]]
        if any(e.get("settings") != on[0].get("settings") for e in on):
            return None
        if on and len(on) < len(entries):
            if not registered[name].neutral:
                return None
            for k, entry in enumerate(entries):
                if not entry["enabled"]:
                    neutral_in[k].add(name)
        effects[name] = on[0] if on else entries[0]
    values = [_values(f, off, registered) for f, off in zip(files, neutral_in)]
    names, columns = [], []
    for key, entry in first["parameters"].items():
        per_model = [np.asarray(v[key], dtype=float) for v in values]
        if all(np.array_equal(per_model[0], v) for v in per_model[1:]):
            continue
        if all(v.ndim == 0 for v in per_model):
            names.append(key)
            columns.append([float(v) for v in per_model])
            continue
        servos = first["servos"]
        stacked = np.stack([np.broadcast_to(v, (len(servos),)) for v in per_model])
        for s in np.flatnonzero((stacked != stacked[0]).any(axis=0)):
            names.append(f"{key}[{servos[s]}]")
            columns.append(stacked[:, s].tolist())
    parameters = {key: {**entry, "value": values[0][key]} for key, entry in first["parameters"].items()}
    model = servo_model_from_dict({**first, "effects": effects, "parameters": parameters})
    rows = np.array(columns, dtype=float).T if columns else np.zeros((len(models), 0))
    return UnionModel(model, tuple(names), rows)


def _values(file: dict, neutral: set[str], registered: dict) -> dict[str, float | list[float]]:
    """Every parameter's value of one model's file, those of the effects in `neutral` at their neutral values."""
    out = {}
    for key, entry in file["parameters"].items():
        prefix, _, name = key.partition(".")
        value = entry["value"]
        if prefix in neutral and name in registered[prefix].neutral:
            level = float(registered[prefix].neutral[name])
            value = [level] * len(value) if isinstance(value, list) else level
        out[key] = value
    return out
