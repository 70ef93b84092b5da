"""Free-running replay: a log's goals played through a batched twin, segment by segment from the logged state."""

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
import pytest

from lerobot_tear.servo.effect import Effect, registered_effects
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.parameter import Parameter
from lerobot_tear.servo.union import union_of
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.sim.replay import free_running, goal_counts_of, replay_codec

from lerobot_tear.sim.poses import pose
from lerobot_tear.sim.scenarios import Scenario
from lerobot_tear.sim.scenarios.mix import random_multisine
from lerobot_tear.sim.scenarios.segments import Move
from lerobot_tear.sim.session import SessionConfig, record_session
from lerobot_tear.telemetry.log import read_telemetry_log


@Scenario.register_subclass("free_motion")
@dataclass
class FreeMotion(Scenario):
    """The mix's multisine and holds without its grasp: replay cannot know where an unlogged cube was."""

    def episodes(self, rng):
        while True:
            yield [Move(pose("ready"), 2.0), random_multisine(rng, 12.0), Move(pose("straight_out"), 2.0), Move(pose("upright"), 2.0)]


@Effect.register_subclass("thermal_runaway_probe")
class ThermalRunaway(Effect):
    """A test's deliberately unstable effect: the winding makes heat in proportion to its own rise (gain·ΔT, far
    above what the case can carry away), so its temperature runs off exponentially."""

    channels = ("temperature",)
    enabled_by_default = False
    gain_w_per_k = Parameter(50.0, 0.0, 100.0, "W/K", "a test's unstable value", "heat per kelvin of winding rise")

    def heat(self, heat, bank):
        return replace(heat, winding_w=heat.winding_w + self.gain_w_per_k * (bank.winding_c - 25.0))


@pytest.fixture(scope="module")
def own_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("free") / "motion.parquet"
    record_session(SessionConfig(duration=24, seed=5, out=out, scenario=FreeMotion()), progress=False)
    return read_telemetry_log(out)


def test_the_model_free_running_on_its_own_recording_stays_within_a_few_counts(own_log):
    prediction = free_running(own_log, segment_s=8.0)
    assert prediction.restart[0] and 3 <= prediction.restart.sum() <= 4  # 8 s segments of a 24 s log
    rows = ~prediction.restart
    position = np.abs(own_log.channel("pos") - prediction["pos"])[rows]
    assert np.median(position) <= 0.1  # about one encoder step (0.088°)
    assert np.quantile(position, 0.95) < 1.0
    for channel, lsb in (("load", 0.001), ("current", 0.0065), ("voltage", 0.1)):
        residual = np.abs(own_log.channel(channel) - prediction[channel])[rows]
        assert np.median(residual) <= 2 * lsb, channel
    assert not prediction.diverged.any()


def test_two_worker_processes_predict_what_one_does(own_log):
    one = free_running(own_log, segment_s=8.0)
    two = free_running(own_log, segment_s=8.0, workers=2)
    for channel in one.channels:
        np.testing.assert_array_equal(one[channel], two[channel])


def test_a_diverging_model_marks_its_segments_and_fills_them_with_nan(own_log):
    model = ServoModel("sts3215_c001", "thermal_runaway_probe,-payload")
    prediction = free_running(own_log, servo_model=model, segment_s=8.0)
    assert prediction.diverged.any()
    first = np.flatnonzero(prediction.restart)[np.argmax(prediction.diverged)]
    assert np.isnan(prediction["pos"][first]).all()


def test_several_parameter_candidates_replay_in_one_batch_and_each_is_its_own_model(own_log):
    from lerobot_tear.servo.vector import ParameterVector

    model = ServoModel("sts3215_c001")
    vector = ParameterVector.select(model, ["supply_sag"])
    both = free_running(own_log, servo_model=model, segment_s=12.0, vector=vector, candidates=np.array([[0.15], [1.2]]))
    assert both["voltage"].shape == (2, len(own_log), 6)
    alone = free_running(own_log, servo_model=ServoModel("sts3215_c001", "supply_sag:r_ohm=1.2"), segment_s=12.0)
    np.testing.assert_array_equal(both["voltage"][1], alone["voltage"])
    rows = ~both.restart
    assert np.nanmean(both["voltage"][1][rows]) < np.nanmean(both["voltage"][0][rows])  # the weaker supply sags more


def test_a_stretch_predicts_the_same_whatever_it_is_replayed_with_given_its_seed_and_the_period(own_log):
    def log_of(*stretches: tuple[int, int]):
        """The rows of each stretch as an episode of its own, in the order given."""
        frames = [own_log.frame.iloc[a:b].assign(episode_index=k, frame_index=np.arange(b - a)) for k, (a, b) in enumerate(stretches)]
        return replace(own_log, frame=pd.concat(frames, ignore_index=True))

    period = float(np.mean(np.diff(own_log.frame["timestamp"])))
    alone = free_running(log_of((0, 240)), segment_s=1e9, noise_seeds=np.array([7]), period_s=period)
    # after a longer stretch, whose rows shift the mean row spacing and whose segment is numbered first
    batched = free_running(log_of((300, 701), (0, 240)), segment_s=1e9, noise_seeds=np.array([3, 7]), period_s=period)
    # the goals' register counts converted once for the whole log (a replayer's), then given for a stretch of it
    counts = goal_counts_of(own_log, replay_codec())
    given = free_running(log_of((0, 240)), segment_s=1e9, noise_seeds=np.array([7]), period_s=period, goal_counts=counts[:240])
    for channel in alone.channels:
        np.testing.assert_array_equal(alone[channel], batched[channel][401:], err_msg=channel)
        np.testing.assert_array_equal(alone[channel], given[channel], err_msg=channel)
    with pytest.raises(ValueError, match="one seed per segment"):
        free_running(log_of((0, 240)), segment_s=1e9, noise_seeds=np.array([3, 7]))


# Each effect's model without it; switched on at its declared `Effect.neutral` values it must replay the same.
NEUTRAL_OFF = {
    "supply_sag": "-supply_sag", "copper_tempco": "-copper_tempco", "kt_derating": "-kt_derating", "ambient_drift": "",
    "latency": "", "controller_gain": "", "coulomb_friction": "-coulomb_friction",
    "viscous_friction": "-viscous_friction", "thermal_friction": "", "backlash": "", "payload": "",
    "sensor_bias": "", "gear_efficiency": "-gear_efficiency",
}  # fmt: skip


def neutral_spec(effect: str) -> str:
    """The `--effects` spec that switches `effect` on at its declared neutral values."""
    values = registered_effects()[effect].neutral
    return ",".join([f"+{effect}"] + [f"{effect}:{name}={value:g}" for name, value in values.items()])


def test_the_effects_with_neutral_values_are_the_ones_the_union_of_models_rests_on():
    # the library's effects that can be on in one environment of a batch and off in another (a new one is added here)
    assert {name for name, effect in registered_effects().items() if effect.neutral} >= set(NEUTRAL_OFF)
    assert registered_effects()["controller_gain"].neutral == {"p_scale": 1.0}  # a gain of 1 is the firmware's own
    assert not registered_effects()["thermal_coupling"].neutral  # no capacity or resistance removes a thermal node


@pytest.fixture(scope="module")
def neutral_replays(own_log):
    """Free runs of the log's first 2 s, by effects spec (each spec replayed once)."""
    head = replace(own_log, frame=own_log.frame.iloc[:60])
    specs = {spec for effect, off in NEUTRAL_OFF.items() for spec in (off, neutral_spec(effect))}
    return {spec: free_running(head, servo_model=ServoModel("sts3215_c001", spec), segment_s=1e9) for spec in sorted(specs)}


@pytest.mark.parametrize("effect", sorted(NEUTRAL_OFF))
def test_an_effect_on_at_its_neutral_value_replays_bit_for_bit_as_the_effect_off(neutral_replays, effect):
    # what a batch of models with different effect sets rests on (`lerobot_tear.servo.union`): each effect on, at its
    # neutral values where a model has it off (the compiled step then takes other branches, so equality is not automatic)
    off, neutral = neutral_replays[NEUTRAL_OFF[effect]], neutral_replays[neutral_spec(effect)]
    for channel in off.channels:
        np.testing.assert_array_equal(neutral[channel], off[channel], err_msg=channel)


UNION_MODELS = ("", "+latency,latency:delay_s=0.06", "-supply_sag,+backlash,backlash:gap_deg=1.5",
                "kt_derating:beta_per_k=-0.0025,+controller_gain,controller_gain:p_scale=0.6")  # fmt: skip
"""Models with different effect sets (latency, backlash and a controller gain only in one each, supply sag off in one)
and a refitted value (kt derating): what a wave of the model-gap workflow's candidates looks like."""


def test_models_with_different_effects_replay_in_one_batch_as_each_replays_alone(own_log):
    models = [ServoModel("sts3215_c001", spec) for spec in UNION_MODELS]
    union = union_of(models)
    assert union is not None and union.rows.shape == (len(models), len(union.names))
    head = own_log.frame.iloc[:150]  # 5 s of motion
    batch = replace(own_log, frame=pd.concat([head.assign(episode_index=k) for k in range(len(models))], ignore_index=True))
    vector = ParameterVector.from_names(union.model, list(union.names))
    together = free_running(batch, servo_model=union.model, segment_s=1e9, vector=vector, segment_values=union.rows,
                            noise_seeds=np.zeros(len(models), dtype=int))  # fmt: skip
    alone = [free_running(replace(own_log, frame=head), servo_model=model, segment_s=1e9) for model in models]
    for k, prediction in enumerate(alone):
        for channel in prediction.channels:
            np.testing.assert_array_equal(together[channel][150 * k : 150 * (k + 1)], prediction[channel],
                                          err_msg=f"{UNION_MODELS[k]!r} {channel}")  # fmt: skip
    # the models do differ, so the equality above is each environment running its own model
    assert np.abs(alone[1]["pos"] - alone[0]["pos"]).max() > 0.5 and np.abs(alone[2]["voltage"] - alone[0]["voltage"]).max() > 0


def test_models_that_cannot_share_a_batch_have_no_union():
    with_coupling, without = ServoModel("sts3215_c001"), ServoModel("sts3215_c001", "-thermal_coupling")
    assert union_of([with_coupling, without]) is None  # thermal coupling has no neutral values
    shoulder, wrist = (ServoModel("sts3215_c001", f"+payload,payload:mass_kg=0.2,payload:joint={j}") for j in ("elbow_flex", "wrist_flex"))
    assert union_of([shoulder, wrist]) is None  # one effect, two settings
    assert union_of([ServoModel("sts3215_c001"), ServoModel("sts3215_c018")]) is None  # two servo variants


def test_a_model_with_an_effect_off_holds_its_neutral_values_in_the_union():
    union = union_of([ServoModel("sts3215_c001"), ServoModel("sts3215_c001", "-supply_sag,+latency,latency:delay_s=0.05")])
    rows = dict(zip(union.names, union.rows.T))
    assert rows["supply_sag.r_ohm"].tolist() == [ServoModel("sts3215_c001").effects["supply_sag"].r_ohm, 0.0]
    assert rows["latency.delay_s"].tolist() == [0.0, 0.05]
    assert union.model.effects["supply_sag"].enabled and union.model.effects["latency"].enabled
