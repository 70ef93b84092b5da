"""A user's effect that fails does not stop the model-gap workflow: each candidate whose hooks raise, return
NaN or return an array of the wrong shape is reported under `not_testable` with the reason, and the run goes
on with the other candidates (here it still names the supply sag hidden from the starting model, as
`test_hidden_effect.py` does with the whole library). An unknown name in `--candidates` is refused up front."""

import json
from unittest.mock import patch

import numpy as np
import pytest

from lerobot_tear.cli.main import main
from lerobot_tear.servo import effect as effect_registry
from lerobot_tear.servo.effect import Effect
from lerobot_tear.servo.parameter import Parameter

from cli.test_cli import restore_logging  # noqa: F401  (main() configures logging)


class RaisingSpring(Effect):
    """A user's spring whose hook raises (it looks up a table that is not there)."""

    channels = ("load", "position")
    enabled_by_default = False
    k_nm = Parameter(0.1, 0.0, 1.0, "N·m", "test", "spring torque")

    def external_torque(self, torque, bank):
        raise RuntimeError("harness table not found")


class NanResistance(Effect):
    """A user's resistance law that returns NaN (a division by a zero it did not expect)."""

    channels = ("current",)
    enabled_by_default = False
    factor = Parameter(1.0, 0.5, 2.0, "", "test", "resistance factor")

    def resistance(self, resistance, bank):
        return resistance * self.factor * np.nan


class WrongShapeTorque(Effect):
    """A user's torque that returns only two joints' values."""

    channels = ("load",)
    enabled_by_default = False
    k_nm = Parameter(0.1, 0.0, 1.0, "N·m", "test", "torque")

    def external_torque(self, torque, bank):
        return torque[:, :2] + self.k_nm


BROKEN = {"raising_spring": RaisingSpring, "nan_resistance": NanResistance, "wrong_shape_torque": WrongShapeTorque}


@pytest.fixture(autouse=True, scope="module")
def broken_effects_registered():
    """Registered for this module only (registered at import, they would be candidates of every gap run)."""
    with patch.dict(effect_registry._REGISTRY):
        for name, effect in BROKEN.items():
            Effect.register_subclass(name)(effect)
        yield


@pytest.mark.slow
def test_candidates_whose_hooks_fail_are_not_testable_and_the_run_goes_on(identify_session, tmp_path):
    out = tmp_path / "gap"
    argv = ["gap", str(identify_session("")), "--effects=-supply_sag", f"--candidates=supply_sag,{','.join(BROKEN)}",
            "--supply_v=5", "--ambient_c=25", "--max_terms=1", "--bootstrap=50", "--progress=false", f"--out={out}"]  # fmt: skip
    assert main(argv) == 0
    result = json.loads((out / "gap.json").read_text())
    reasons = {entry["name"]: entry["reason"] for entry in result["not_testable"]}
    assert "RuntimeError: harness table not found" in reasons["raising_spring"]
    assert "non-finite" in reasons["nan_resistance"]
    assert "hooks failed" in reasons["wrong_shape_torque"] or "non-finite" in reasons["wrong_shape_torque"]
    assert {c["name"] for c in result["candidates"]} == {"supply_sag"}  # only the one that ran is scored
    assert [e["name"] for e in result["effects"]] == ["supply_sag"]
    assert "left out of this run" in reasons["latency"]  # the library's others, not asked for


def test_an_unknown_candidate_is_refused_naming_the_registered_ones(identify_session, tmp_path, capsys):
    # a path that need not exist: the names are checked before any data is read
    assert main(["gap", str(tmp_path / "none.parquet"), "--candidates=supply_sagg", f"--out={tmp_path}/out"]) == 2
    error = capsys.readouterr().err
    assert "supply_sagg" in error and "supply_sag," in error
    assert not (tmp_path / "out").exists()
