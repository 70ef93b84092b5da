"""Acceptance of the model-gap workflow on simulated data where the truth is known: a session recorded by
`lerobot-tear sim-record` with the nominal twin (supply sag on, 0.15 Ω: the registry's default, an
independent number the analysis never sees), its metadata stripped so only measured channels remain, then
analysed against the twin with `--effects=-supply_sag`. The workflow must check itself first (noise-level
self-replay), name supply_sag and only it in two selection rounds, fit the source resistance near 0.15 Ω,
tell it from a constant voltage-reading offset (its near-alias on a session whose total current mostly stays
within one 0.1 V count of sag), and cut the held-out test gap of the voltage it claims without worsening the
position.

The fitted resistance's 95 % interval must hold the truth, and the value lie within 5 % of it. On this session
the fit is 0.1478 Ω (0.1454 … 0.1501): the truth sits near the interval's upper end. Across recording seeds
3–6 (`scripts/gap_interval_coverage.py`) the fits lie 2.1 % below to 0.8 % above 0.15 Ω and every interval
(±1.2–2.1 %) held it; on this one session the check is a regression guard."""

import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_tear.cli.main import main
from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.so101 import JOINTS
from lerobot_tear.viz.rrd import read_rrd
from lerobot_tear.telemetry.log import read_telemetry_log

from cli.test_cli import restore_logging  # noqa: F401  (main() configures logging)

HIDDEN_EFFECT = "supply_sag"
"""The effect this module hides (`test_coverage.py`)."""
TRUE_R_OHM = 0.15
"""supply_sag's nominal source resistance (`lerobot-tear effects`), which the recording used."""
ON_WITH_NOTHING_TO_FIT = ("current_limit", "overload_protection", "back_emf", "dead_zone", "friction_heat")
"""Effects the nominal model has on without a free parameter: already in it as they can be, so no candidate."""


@pytest.fixture(scope="module")
def stripped_session(identify_session) -> Path:
    """The nominal identification session (`conftest.py`: recorded once per test run, metadata stripped)."""
    return identify_session("")


@pytest.mark.slow
def test_a_hidden_supply_sag_is_named_fitted_and_shrinks_the_test_gap(stripped_session, tmp_path, capsys):
    assert read_telemetry_log(stripped_session).metadata.supply_voltage_v is None  # nothing to read the truth from
    out = tmp_path / "gap"
    argv = ["gap", str(stripped_session), "--effects=-supply_sag", "--supply_v=5", "--ambient_c=25",
            "--max_terms=2", "--bootstrap=200", "--progress=false", f"--out={out}"]  # fmt: skip
    code = main(argv)
    assert code == 0, capsys.readouterr().err[-2000:]  # the error line, should the run refuse its input
    result = json.loads((out / "gap.json").read_text())
    assert result["noise_check"]["passed"], result["noise_check"]["message"]
    assert [e["name"] for e in result["effects"]] == ["supply_sag"]
    r_ohm = result["effects"][0]["params"]["supply_sag.r_ohm"]
    assert r_ohm["value"] == pytest.approx(TRUE_R_OHM, rel=0.05)  # 0.1478 on this run
    low, high = r_ohm["interval_95"]
    assert low <= TRUE_R_OHM <= high  # 0.1454 … 0.1501
    bias = next(a for a in result["effects"][0]["aliases"] if a["alias"] == "sensor_bias")
    assert bias["separable"]  # a constant voltage offset explains the voltage, not the current and load the sag moves
    voltage = result["gap"]
    assert voltage["after"]["voltage"]["nrmse"] < 0.85 * voltage["before"]["voltage"]["nrmse"]  # 0.73 on this run
    assert voltage["after"]["pos"]["nrmse"] < voltage["before"]["pos"]["nrmse"]
    assert voltage["ratio"]["voltage"]["interval_95"][1] < 1.0
    names = {c["name"] for c in result["candidates"]} | {n["name"] for n in result["not_testable"]}
    assert set(EffectSet.names()) - {"supply_sag"} <= names | set(ON_WITH_NOTHING_TO_FIT)
    # the calibrated model the run wrote is a --model file with the effect on at the fitted value
    check = tmp_path / "check.parquet"
    assert main(["sim-record", "--duration=1", f"--model={out / 'calibrated_model.json'}", f"--out={check}"]) == 0
    model = json.loads((out / "calibrated_model.json").read_text())
    assert model["effects"]["supply_sag"]["enabled"] is True
    assert (out / "report.md").read_text().count("supply_sag") >= 2
    assert (out / "residuals.png").stat().st_size > 10_000
    # the Rerun comparison: measured where a session recording has it, both models beside it; the final
    # model's voltage is nearer the readings than the starting model's on every joint
    (recording,) = read_rrd(out / "comparison.rrd").recordings
    for joint in JOINTS:
        _, measured = recording.scalars(f"/telemetry/voltage/{joint}", "timestamp")
        _, before = recording.scalars(f"/gap/voltage/{joint}/before", "timestamp")
        _, after = recording.scalars(f"/gap/voltage/{joint}/after", "timestamp")
        assert len(measured) == len(before) == len(after) > 100
        assert np.sqrt(np.mean((after - measured) ** 2)) < np.sqrt(np.mean((before - measured) ** 2))
