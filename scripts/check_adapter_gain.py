"""An adapter's median gain a_f/a at chosen telemetry against its targets' gain a*/a there (offline, seconds).

    python scripts/check_adapter_gain.py checkpoints/tear_lift_physical --targets=physical
    python scripts/check_adapter_gain.py outputs/train/x/adapter --targets=outputs/capacity.json \
        --readings 62,0.1,1.0 50,0.1,1.0 30,0.3,0.96 55,0.3,0.72

`--targets` is the capacity model the adapter was trained to invert: `nominal`, `physical` (the servo model
of sts3215_c001), `motion` (the same with `--targets.heat=motion`), `randomized` (DR-TeAR's 64 triples) or a JSON file as `CapacityModel.to_dict` writes it.
Readings are T °C, C, V, set on every joint; the default ones are heat alone (62 °C and 50 °C, clean current
and supply), the cool idle reading, a sagging supply (V 0.72) and heat with it (`lerobot_tear.training.gain_check`). `--at_floor` as the adapter's `--targets.at_floor`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.data import from_lerobot_dataset
from lerobot_tear.training.gain_check import gain_check
from lerobot_tear.training.targets import (
    FLOOR_TARGETS,
    FileTargets,
    NominalTargets,
    PhysicalTargets,
    RandomizedTargets,
)

NAMED_TARGETS = {
    "nominal": NominalTargets,
    "physical": PhysicalTargets,
    "motion": lambda: PhysicalTargets(heat="motion"),
    "randomized": RandomizedTargets,
}
DEFAULT_READINGS = ("62,0.1,1.0", "50,0.1,1.0", "30,0.3,0.96", "30,0.3,0.72", "55,0.3,0.72")


def reading(text: str) -> tuple[float, float, float]:
    try:
        T, C, V = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a reading is T,C,V (e.g. 62,0.1,1.0), got {text!r}") from None
    return T, C, V


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "adapters", type=Path, nargs="+", help="adapter folders (`lerobot-tear train` output)"
    )
    parser.add_argument(
        "--targets", default="nominal", help="nominal, physical, randomized or a capacity .json"
    )
    parser.add_argument("--at_floor", choices=FLOOR_TARGETS, default="invert")
    parser.add_argument("--readings", type=reading, nargs="+", default=[reading(r) for r in DEFAULT_READINGS])
    parser.add_argument("--dataset_root", type=Path, default=Path("outputs/data/so101_lift"))
    parser.add_argument("--frames", type=int, default=2000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    targets = (
        NAMED_TARGETS[args.targets]() if args.targets in NAMED_TARGETS else FileTargets(Path(args.targets))
    )
    models = targets.capacity_models()
    demos = from_lerobot_dataset("local/so101_lift", args.dataset_root)
    print(f"targets {args.targets}; {min(args.frames, len(demos))} frames of {demos.source}")
    print(
        "| adapter | T, C, V | gate | target a*/a | a_f/a | a_f/a (training bound) |\n|---|---|---|---|---|---|"
    )
    for path in args.adapters:
        adapter = TeARAdapter.from_pretrained(path)
        for r in gain_check(
            adapter, demos, models, args.readings, frames=args.frames, at_floor=args.at_floor
        ):
            T, C, V = r.telemetry
            print(
                f"| {path.name} | {T:g}, {C:g}, {V:g} | {r.gate:.2f} | {r.target_gain:.2f} | "
                f"{r.adapter_gain:.2f} | {r.adapter_gain_train_bound:.2f} |"
            )


if __name__ == "__main__":
    main()
