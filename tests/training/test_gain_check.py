"""The offline gain check reads an adapter's gain a_f/a and its targets' a*/a at one telemetry reading."""

import numpy as np
import pytest
import torch

from lerobot_tear.degradation.curves import NOMINAL
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.data import Demonstrations
from lerobot_tear.training.gain_check import gain_check

HOT_ALONE = (62.0, 0.1, 1.0)
COOL = (30.0, 0.3, 0.96)


@pytest.fixture(scope="module")
def demos() -> Demonstrations:
    """Steps of ±0.2 on every joint (no clipping at ±1 under any target below)."""
    rng = np.random.default_rng(0)
    action = rng.choice([-0.2, 0.2], size=(200, 6))
    return Demonstrations(
        rng.normal(size=(200, 12)), action, np.repeat(np.arange(4), 50), "synthetic", "sts3215_c001"
    )


def adapter_with_gain_logit(tanh_u: float) -> TeARAdapter:
    adapter = TeARAdapter(state_dim=12, action_dim=6, passthrough_indices=(5,))
    with torch.no_grad():
        adapter.gain_head.bias.fill_(float(np.arctanh(tanh_u)))  # weights stay 0: the same logit everywhere
    return adapter.eval()


def test_an_untrained_adapter_passes_through_and_the_nominal_target_is_the_inverse_of_the_paper_curve(demos):
    (hot,) = gain_check(adapter_with_gain_logit(0.0), demos, [NOMINAL], [HOT_ALONE])

    rho_t = 1 - (1 - 0.05) * (62 - 43) / (75 - 43)  # the paper's linear ρ_T, 43 → 75 °C, floor 0.05
    assert hot.target_gain == pytest.approx(1 / rho_t)  # 2.294
    assert hot.gate == 1.0  # 62 °C is past the gate's full corner (55 °C)
    assert hot.adapter_gain == pytest.approx(1.0, abs=1e-6)  # zero-initialised heads: no correction
    assert hot.adapter_gain_train_bound == pytest.approx(1.0, abs=1e-6)


def test_the_gain_is_one_plus_gamma_max_times_tanh_u_with_each_bound(demos):
    hot, cool = gain_check(adapter_with_gain_logit(0.5), demos, [NOMINAL], [HOT_ALONE, COOL])

    assert hot.adapter_gain == pytest.approx(1 + 0.75 * 0.5, abs=1e-6)  # γmax_deploy 0.75
    assert hot.adapter_gain_train_bound == pytest.approx(1 + 0.50 * 0.5, abs=1e-6)  # γmax_train 0.50
    assert cool.gate == 0.0 and cool.adapter_gain == pytest.approx(
        1.0, abs=1e-6
    )  # closed gate: passed through


def test_the_check_refuses_commands_too_small_to_read_a_gain_from(demos):
    still = Demonstrations(demos.state, demos.action * 0.01, demos.episode_index, "still", "sts3215_c001")
    with pytest.raises(ValueError, match="min_step"):
        gain_check(adapter_with_gain_logit(0.0), still, [NOMINAL], [HOT_ALONE])
