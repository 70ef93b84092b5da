"""Properties of the TeAR adapter that hold for any weights: pass-through, bounds, faults, the gate itself.

Every adapter here has random weights, the zero-initialised heads included, so no property holds merely
because the network starts as the identity. Modes: "train" (autograd on), "eval" (eval() with autograd
on: the live weights) and "inference" (eval() under torch.inference_mode(): the packed deployed path).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lerobot_tear.tear.configuration_tear import TeARConfig
from lerobot_tear.tear.gate import TelemetryGate
from lerobot_tear.tear.modeling_tear import TeARAdapter

STATE_DIM, ACTION_DIM = 12, 6  # the SO-101 configuration
MODES = ("train", "eval", "inference")
GAMMA_MAX = {"train": 0.50, "eval": 0.75, "inference": 0.75}
ALPHA = 0.30
PROPERTY_SETTINGS = settings(max_examples=25, deadline=None)



def randomise(adapter: TeARAdapter, seed: int) -> TeARAdapter:
    """Re-draw every parameter, heads included, at a scale that makes corrections large."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in adapter.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.3)
    return adapter


@pytest.fixture(scope="module")
def adapter() -> TeARAdapter:
    return randomise(TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM), seed=1)


def run(adapter: TeARAdapter, mode: str, state: torch.Tensor, action: torch.Tensor, telemetry: torch.Tensor):
    adapter.train(mode == "train")
    context = torch.inference_mode() if mode == "inference" else contextlib.nullcontext()
    with context:
        result = adapter.rectify(state, action, telemetry)
    return result.action.detach(), result.gate.detach()


def float32_arrays(shape, low: float, high: float):
    """Bounds are rounded to float32 as the adapter's inputs are: 0.6 means float32(0.6)."""
    return arrays(
        np.float32, shape, elements=st.floats(float(np.float32(low)), float(np.float32(high)), width=32)
    )


def telemetry_arrays(batch: int, *, t=(0.0, 100.0), c=(0.0, 1.5), v=(0.0, 1.7)):
    """Telemetry [batch, A, 3] with each channel drawn from its own range."""
    channels = [float32_arrays((batch, ACTION_DIM, 1), low, high) for low, high in (t, c, v)]
    return st.tuples(*channels).map(lambda parts: torch.from_numpy(np.concatenate(parts, axis=-1)))


@st.composite
def inputs(draw, action_bound: float = 1.0, **telemetry_ranges):
    """(state, action ∈ [−bound, bound], telemetry), batch 1 to 4; actions may sit exactly on ±1 or ±0."""
    batch = draw(st.integers(1, 4))
    state = torch.from_numpy(draw(float32_arrays((batch, STATE_DIM), -3.0, 3.0)))
    edges = st.sampled_from([-1.0, 1.0, 0.0, -0.0])
    action_values = st.one_of(st.floats(-action_bound, action_bound, width=32), edges)
    action = torch.from_numpy(draw(arrays(np.float32, (batch, ACTION_DIM), elements=action_values)))
    telemetry = draw(telemetry_arrays(batch, **telemetry_ranges))
    return state, action, telemetry


def bits(x: torch.Tensor) -> torch.Tensor:
    """The float32 bit patterns, so that −0.0 and +0.0 differ."""
    return x.view(torch.int32)


NOMINAL_RANGES = {"t": (-20.0, 42.0), "c": (0.0, 0.60), "v": (0.90, 1.70)}


@pytest.mark.parametrize("mode", MODES)
@PROPERTY_SETTINGS
@given(sample=inputs(action_bound=2.0, **NOMINAL_RANGES))
def test_nominal_telemetry_returns_the_action_bit_for_bit(adapter, mode, sample):
    """Even an out-of-range command passes untouched: the pass-through never clips."""
    state, action, telemetry = sample
    corrected, gate = run(adapter, mode, state, action, telemetry)
    assert torch.equal(gate, torch.zeros_like(gate))
    assert torch.equal(bits(corrected), bits(action))


@pytest.mark.parametrize("mode", MODES)
@PROPERTY_SETTINGS
@given(sample=inputs())
def test_correction_is_bounded_by_the_gate_and_stays_in_range(adapter, mode, sample):
    state, action, telemetry = sample
    corrected, gate = run(adapter, mode, state, action, telemetry)
    bound = gate * (GAMMA_MAX[mode] * action.abs() + ALPHA)
    assert torch.all((corrected - action).abs() <= bound + 1e-6)
    assert torch.all(corrected.abs() <= 1.0)
    closed = gate == 0
    assert torch.equal(bits(corrected[closed]), bits(action[closed]))


@pytest.mark.parametrize("mode", MODES)
@PROPERTY_SETTINGS
@given(
    sample=inputs(),
    fault=st.sampled_from([math.nan, math.inf, -math.inf]),
    joint=st.integers(0, ACTION_DIM - 1),
    channel=st.integers(0, 2),
)
def test_a_faulty_reading_passes_its_index_through_and_reads_as_nominal_elsewhere(
    adapter, mode, sample, fault, joint, channel
):
    state, action, telemetry = sample
    broken = telemetry.clone()
    broken[:, joint, channel] = fault
    corrected, gate = run(adapter, mode, state, action, broken)
    assert not torch.isnan(corrected).any()
    assert torch.equal(bits(corrected[:, joint]), bits(action[:, joint]))
    assert torch.equal(gate[:, joint], torch.zeros(len(action)))

    # The other indices see the configured nominal reading in the faulty one's place.
    substituted = telemetry.clone()
    substituted[:, joint] = torch.tensor(adapter.config.nominal_telemetry)
    expected, _ = run(adapter, mode, state, action, substituted)
    others = [j for j in range(ACTION_DIM) if j != joint]
    torch.testing.assert_close(corrected[:, others], expected[:, others], rtol=0, atol=1e-6)


def test_faulty_readings_are_reported_per_index(adapter):
    telemetry = torch.tensor([[[30.0, 0.3, 0.96]] * ACTION_DIM])
    telemetry[0, 2, 0] = math.nan
    telemetry[0, 4, 2] = -math.inf
    result = adapter.eval().rectify(torch.zeros(1, STATE_DIM), torch.zeros(1, ACTION_DIM), telemetry)
    assert result.faulty.tolist() == [[False, False, True, False, True, False]]


@pytest.mark.parametrize("mode", MODES)
def test_a_non_finite_state_passes_every_index_through(adapter, mode):
    state = torch.full((2, STATE_DIM), math.nan)
    action = torch.linspace(-1, 1, 2 * ACTION_DIM).view(2, ACTION_DIM)
    telemetry = torch.tensor([60.0, 0.9, 0.6]).expand(2, ACTION_DIM, 3)
    corrected, gate = run(adapter, mode, state, action, telemetry)
    assert torch.all(gate == 1.0)
    assert torch.equal(corrected, action)


GRIPPER = ACTION_DIM - 1


@pytest.fixture(scope="module")
def gripper_adapter() -> TeARAdapter:
    """The SO-101 set-up: the gripper index is never corrected."""
    adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM, passthrough_indices=(GRIPPER,))
    return randomise(adapter, seed=2)


@pytest.mark.parametrize("mode", MODES)
@PROPERTY_SETTINGS
@given(sample=inputs(t=(55.0, 100.0)))
def test_passthrough_indices_are_never_corrected(gripper_adapter, mode, sample):
    state, action, telemetry = sample
    corrected, gate = run(gripper_adapter, mode, state, action, telemetry)
    assert torch.equal(bits(corrected[:, GRIPPER]), bits(action[:, GRIPPER]))
    assert torch.all(gate[:, GRIPPER] == 0.0)
    assert torch.all(gate[:, :GRIPPER] == 1.0)  # T ≥ 55 °C opens every other gate fully


def test_severe_telemetry_does_change_the_action(adapter):
    """Guards the properties above against a network that never corrects anything."""
    action = torch.full((1, ACTION_DIM), 0.2)
    telemetry = torch.tensor([70.0, 0.95, 0.5]).expand(1, ACTION_DIM, 3)
    corrected, _ = run(adapter, "inference", torch.ones(1, STATE_DIM), action, telemetry)
    assert torch.all(corrected != action)


@pytest.mark.parametrize(("mode", "expected"), [("train", 0.6), ("eval", 0.7), ("inference", 0.7)])
def test_full_gate_reaches_gain_one_plus_gamma_max(mode, expected):
    """γ = 1 + γmax when tanh(u) = 1: γmax is 0.50 in train() mode and 0.75 in eval() mode."""
    adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM)
    with torch.no_grad():
        adapter.gain_head.bias.fill_(50.0)  # tanh(u) = 1; the residual head stays zero
    action = torch.full((1, ACTION_DIM), 0.4)
    telemetry = torch.tensor([60.0, 0.3, 0.96]).expand(1, ACTION_DIM, 3)
    corrected, _ = run(adapter, mode, torch.zeros(1, STATE_DIM), action, telemetry)
    torch.testing.assert_close(corrected, torch.full((1, ACTION_DIM), expected))


def test_gamma_max_argument_overrides_the_mode():
    adapter = randomise(TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM), seed=3)
    state, action = torch.randn(3, STATE_DIM), torch.rand(3, ACTION_DIM) * 2 - 1
    telemetry = torch.tensor([50.0, 0.7, 0.8]).expand(3, ACTION_DIM, 3)
    trained = adapter.train()(state, action, telemetry)
    with torch.inference_mode():
        validated = adapter.eval()(state, action, telemetry, gamma_max=adapter.config.gamma_max_train)
        deployed = adapter(state, action, telemetry)
    torch.testing.assert_close(validated, trained.detach(), rtol=0, atol=1e-6)
    assert not torch.allclose(deployed, validated)


# ---------------------------------------------------------------- the gate on its own

SMOOTHSTEP_GATE = TelemetryGate.from_config(TeARConfig(state_dim=1, action_dim=1))
LINEAR_GATE = TelemetryGate.from_config(TeARConfig(state_dim=1, action_dim=1, gate_shape="linear"))
COOL = (30.0, 0.30, 0.96)


def reading(T: float = COOL[0], C: float = COOL[1], V: float = COOL[2]) -> torch.Tensor:
    return torch.tensor([[T, C, V]])


@pytest.mark.parametrize(
    ("telemetry", "smoothstep", "linear"),
    [
        (reading(), 0.0, 0.0),
        (reading(T=42.0), 0.0, 0.0),  # onset corners: still exactly closed
        (reading(C=0.60), 0.0, 0.0),
        (reading(V=0.90), 0.0, 0.0),
        (reading(T=45.25), 0.15625, 0.25),  # z = 1/4: h = 3/16 − 2/64
        (reading(T=48.5), 0.5, 0.5),  # midpoints: z = 1/2
        (reading(C=0.80), 0.5, 0.5),
        (reading(V=0.70), 0.5, 0.5),
        (reading(T=51.75), 0.84375, 0.75),  # z = 3/4
        (reading(T=55.0), 1.0, 1.0),  # full corners
        (reading(C=1.00), 1.0, 1.0),
        (reading(V=0.50), 1.0, 1.0),
        (reading(T=45.25, V=0.80), 0.3125, 0.5),  # channels add ...
        (reading(T=48.5, C=0.80, V=0.70), 1.0, 1.0),  # ... and saturate at 1
        (reading(T=120.0, C=3.0, V=-1.0), 1.0, 1.0),
    ],
)
def test_gate_matches_the_hand_computed_ramp(telemetry, smoothstep, linear):
    assert SMOOTHSTEP_GATE(telemetry).item() == pytest.approx(smoothstep, abs=1e-6)
    assert LINEAR_GATE(telemetry).item() == pytest.approx(linear, abs=1e-6)


def paper_gate(telemetry: np.ndarray) -> np.ndarray:
    """The paper's formula, in float64."""
    T, C, V = np.moveaxis(telemetry.astype(np.float64), -1, 0)
    z = [np.clip((T - 42) / 13, 0, 1), np.clip((C - 0.60) / 0.40, 0, 1), np.clip((0.90 - V) / 0.40, 0, 1)]
    return np.minimum(1.0, sum(zc * zc * (3 - 2 * zc) for zc in z))


@settings(max_examples=50, deadline=None)
@given(telemetry=telemetry_arrays(8))
def test_gate_follows_the_paper_formula(telemetry):
    np.testing.assert_allclose(SMOOTHSTEP_GATE(telemetry).numpy(), paper_gate(telemetry.numpy()), atol=1e-6)


def test_severity_coordinates_are_0_at_each_gate_onset_and_1_at_its_full_corner():
    gate = TelemetryGate.from_config(TeARConfig(state_dim=12, action_dim=6))
    readings = torch.tensor([[42.0, 0.60, 0.90], [55.0, 1.00, 0.50], [62.0, 0.10, 1.00]])
    expected = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [20 / 13, -1.25, -0.25]])
    torch.testing.assert_close(gate.coordinates(readings), expected)


def test_a_checkpoint_config_without_token_telemetry_loads_as_the_papers_raw_tokens():
    data = TeARConfig(state_dim=12, action_dim=6).to_dict()
    del data["token_telemetry"]
    assert TeARConfig.from_dict(data).token_telemetry == "raw"
    with pytest.raises(ValueError, match="token_telemetry"):
        TeARConfig(state_dim=12, action_dim=6, token_telemetry="scaled")
