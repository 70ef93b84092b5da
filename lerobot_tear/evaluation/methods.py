"""The methods `lerobot-tear eval` compares, each built as a `Rectifier` behind the deployment fault policy.

    base          the frozen base policy: the command unchanged (`IdentityRectifier`)
    tear          TeAR, an adapter trained with nominal-curve targets (paper §Training)
    dr_tear       DR-TeAR, an adapter trained on randomised curve sets (paper §RQ4)
    inverse       the assumed-model inverse a / ρ̂ with the nominal curves (`AssumedInverseRectifier`)
    oracle        the same inverse with the world's true capacity curves (privileged)
    mrac          MRAC / L1 gain from command-response feedback (privileged in simulation)
    no_telemetry  TeAR's network without its telemetry tokens (`telemetry_inputs=False`)

The three adapters come from checkpoint folders (`--tear`, `--dr_tear`, `--no_telemetry`); a method whose
checkpoint is not given is skipped with a notice.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import MappingProxyType
from typing import Final

from lerobot_tear.degradation.curves import CapacityModel
from lerobot_tear.tear.baselines import (
    SO101_PASSTHROUGH,
    AssumedInverseRectifier,
    IdentityRectifier,
    MracRectifier,
    OracleCapacityRectifier,
)
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.tear.rectifier import GuardedRectifier, TeARRectifier

METHODS: Final = MappingProxyType(
    {
        "base": "Base",
        "tear": "TeAR",
        "dr_tear": "DR-TeAR",
        "inverse": "Assumed inverse",
        "oracle": "Oracle inverse",
        "mrac": "MRAC/L1",
        "no_telemetry": "No-telemetry adapter",
    }
)
"""Method name → its label in tables and figures."""
ADAPTER_METHODS: Final[tuple[str, ...]] = ("tear", "dr_tear", "no_telemetry")


def check_methods(methods: list[str]) -> None:
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods or "base" not in methods or len(set(methods)) != len(methods):
        raise ValueError(
            f"methods={methods!r}: give each of {list(METHODS)} at most once, base included (unknown: {unknown})"
        )


def load_adapter(path: Path, alpha: float | None = None, gamma_max: float | None = None) -> TeARAdapter:
    """A trained adapter from its folder, optionally with other deployment bounds (α, γmax) (the sweep)."""
    adapter = TeARAdapter.from_pretrained(path)
    if alpha is None and gamma_max is None:
        return adapter
    config = replace(
        adapter.config,
        alpha=adapter.config.alpha if alpha is None else alpha,
        gamma_max_deploy=adapter.config.gamma_max_deploy if gamma_max is None else gamma_max,
    )
    rebuilt = TeARAdapter(config)
    rebuilt.load_state_dict(adapter.state_dict())
    return rebuilt


def make_rectifier(
    method: str,
    true_curves: CapacityModel,
    adapter: Path | None = None,
    *,
    alpha: float | None = None,
    gamma_max: float | None = None,
) -> GuardedRectifier:
    """The rectifier of `method`; `true_curves` is what the oracle knows, `adapter` an adapter's folder."""
    if method in ADAPTER_METHODS:
        if adapter is None:
            raise ValueError(f"method {method!r} needs its adapter checkpoint folder")
        return TeARRectifier(load_adapter(Path(adapter), alpha, gamma_max))
    baselines = {
        "base": IdentityRectifier,
        "inverse": AssumedInverseRectifier,
        "oracle": lambda: OracleCapacityRectifier(true_curves),
        "mrac": MracRectifier,
    }
    if method not in baselines:
        raise ValueError(f"method {method!r} is not one of {list(METHODS)}")
    return GuardedRectifier(baselines[method](), passthrough_indices=SO101_PASSTHROUGH)
