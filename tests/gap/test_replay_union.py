"""Several models' free runs in one batch (`Replayer.free_runs`): what a wave of the analysis's candidates costs.

On the nominal 75 s identification session (`gap.conftest.identify_session`), split as the analysis splits it.
"""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_tear.gap.data import prepare, read_sources
from lerobot_tear.gap.replay import Replayer, _union_groups
from lerobot_tear.gap.split import split_data
from lerobot_tear.servo.model import ServoModel

from cli.test_cli import restore_logging  # noqa: F401  (main() configures logging)

pytestmark = pytest.mark.slow

WAVE = ("", "-supply_sag", "supply_sag:r_ohm=0.6", "+sensor_bias,sensor_bias:voltage_v=-0.3", "-thermal_coupling")
"""A round's validation wave: the current model, a refit, an effect added, and a model that cannot join the others'
batch (thermal coupling has no neutral values)."""


@pytest.fixture(scope="module")
def replayer(identify_session) -> Replayer:
    data = prepare(read_sources([str(identify_session(""))]), supply_v=5.0, ambient_c=25.0)
    return Replayer(data)


def test_a_wave_of_models_replays_each_model_as_it_replays_alone(replayer):
    models = [ServoModel("sts3215_c001", spec) for spec in WAVE]
    assert [members for _, members in _union_groups(models)] == [[0, 1, 2, 3], [4]]
    blocks = split_data(replayer.data).blocks
    # each model its own blocks, as in the analysis (a shared validation block, the accepted model's others too)
    requests = [(model, blocks[:2] if k == 1 else blocks[1:2]) for k, model in enumerate(models)]
    together = replayer.free_runs(requests)
    for spec, (model, own), run in zip(WAVE, requests, together):
        alone = replayer.free_run(model, own)
        np.testing.assert_array_equal(run.rows, alone.rows)
        np.testing.assert_array_equal(run.diverged, alone.diverged)
        for channel, values in alone.channels.items():
            np.testing.assert_array_equal(run.channels[channel], values, err_msg=f"{spec!r} {channel}")
    voltage = [run.channels["voltage"][0, : len(blocks[1])] for run in together]
    assert not np.array_equal(voltage[0], voltage[2]) and not np.array_equal(voltage[0], voltage[3])  # models differ
    seconds = sum(len(b) for _, own in requests for b in own) * replayer.period_s
    assert replayer.env_seconds == pytest.approx(2 * seconds)  # the wave and each model alone
