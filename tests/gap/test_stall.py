"""The model-gap workflow on a session with repeated stalls, where the truth is known: the firmware's overload
protection, which the 75 s identification session of `test_acceptance.py` shows only once.

One 212 s session, `lerobot-tear sim-record --scenario.type=identify --scenario.multisine_s=10 --duration=212
--seed=3` (the nominal twin at 5 V), recorded once per module and stripped of its metadata: wrist_flex stalls at
full duty three times (from 53, 120 and 187 s) and the protection cuts it for 3.9 s each time. The split deals
overload blocks as a regime of their own (`lerobot_tear.gap.split`), so training, validation and test each get
one. Analysed from the nominal twin without the protection (`--effects=-overload_protection`), every registered
effect a candidate, two selection rounds. About 25 s of CPU to record and 65 s to analyse on a quiet machine.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import pytest

from lerobot_tear.cli.main import main

from cli.test_cli import restore_logging  # noqa: F401  (main() configures logging)
from gap.conftest import IDENTIFY, _recorder

pytestmark = pytest.mark.slow

STALLS = tuple("--duration=212" if a.startswith("--duration=") else a for a in IDENTIFY)
ANALYSIS = ("--supply_v=5", "--ambient_c=25", "--max_terms=2", "--bootstrap=100", "--progress=false")


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> Callable[[str], dict]:
    """The gap.json of `lerobot-tear gap` on the stall session, from `--effects=start` (each run once)."""
    folder = tmp_path_factory.mktemp("stalls")
    session = _recorder(folder, STALLS)
    done: dict[str, dict] = {}

    def run(start: str) -> dict:
        if start not in done:
            out = folder / f"gap{len(done)}"
            assert main(["gap", str(session("")), *ANALYSIS, f"--out={out}", f"--effects={start}"]) == 0
            done[start] = json.loads((out / "gap.json").read_text())
        return done[start]

    return run


def named(result: dict) -> list[str]:
    return [e["name"] for e in result["effects"]]


def ratio(result: dict, channel: str) -> float:
    gap = result["gap"]
    return gap["after"][channel]["nrmse"] / gap["before"][channel]["nrmse"]


STALLED = [pytest.param("-overload_protection", "overload_protection", id="overload_protection")]
"""(starting model, effect it lacks): the truth is the nominal protection (it has no free parameter to fit)."""


@pytest.mark.parametrize(("start", "effect"), STALLED)
def test_a_protection_missing_from_the_model_is_named_first_from_the_stalls(analysed, start, effect):
    result = analysed(start)
    split = result["data"]["split"]
    assert all(split[s]["blocks"] for s in ("train", "val", "test"))
    assert named(result)[0] == effect  # round 1: validation error of load, current, pos, status down 96.8 %
    # test NRMSE: status 1.0 → 0.0 (the flags), load 0.458 → 0.040, current 1.013 → 0.050
    assert result["gap"]["after"]["status"]["nrmse"] < 0.2
    assert ratio(result, "load") < 0.5 and ratio(result, "current") < 0.5


def test_the_protection_is_the_only_effect_named_from_the_stalls(analysed):
    """Round 2 names nothing. It used to refit kt_derating to -0.0027 1/K (the truth -0.0012) and pass validation by
    6.4 %: each free-running window restarted its windings at the case's reading, while after the stalls and the
    fast motion they ran up to 8 K hotter, and a stronger derating made up for the too-cool motor. A restart now
    takes the winding's excess from the thermal network driven by the measured currents (`winding_above_case`)."""
    result = analysed("-overload_protection")
    assert named(result) == ["overload_protection"]
    (kt,) = (c for c in result["candidates"] if c["name"] == "kt_derating" and c["round"] == 2)
    assert kt["screen"]["train_gain"] < 0.02  # it was 7.7 % before the fix; nothing left for it to explain
