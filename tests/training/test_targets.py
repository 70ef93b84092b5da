"""Supervision targets: every demonstration frame once per severity tier, telemetry drawn uniformly inside the
tier, target a* = clip(a_d / max(ρ̃, 0.05), −1, 1) under the chosen capacity model; the gripper keeps a_d."""

import json

import numpy as np
import pytest

from lerobot_tear.degradation.action_model import compensation_target, supervision_capacity
from lerobot_tear.degradation.curves import CapacityModel, Linear
from lerobot_tear.degradation.physical import physical_capacity_model
from lerobot_tear.degradation.profiles import TIER_RECIPES, TRAINING_TIERS
from lerobot_tear.degradation.sampler import sample_curve_set
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.training.data import TrainingInputError, from_positions
from lerobot_tear.training.targets import (
    FileTargets,
    NominalTargets,
    PhysicalTargets,
    RandomizedTargets,
    augment_by_tier,
    supervision_target,
)

from . import FPS, smooth_demonstrations

ARM = slice(0, 5)
GRIPPER = 5


@pytest.fixture(scope="module")
def demos():
    return from_positions(*smooth_demonstrations(n_episodes=2, frames=250), FPS, "sts3215_c001", "synthetic")


def augmented(demos, targets, seed=0):
    return augment_by_tier(demos, targets.capacity_models(), np.random.default_rng(seed))


def linear(x, onset, full, floor):
    """The paper's linear capacity: 1 before onset, the floor beyond full, a straight line between."""
    return np.clip(1 - (1 - floor) * (x - onset) / (full - onset), floor, 1)


def test_each_frame_appears_once_per_tier_with_telemetry_inside_that_tier(demos):
    samples = augmented(demos, NominalTargets())

    n = len(demos)
    assert len(samples) == 4 * n and samples.tiers == ("clean", "mild", "moderate", "severe")
    for k, (name, band) in enumerate(TRAINING_TIERS.items()):
        rows = samples.tier == k
        np.testing.assert_array_equal(samples.action[rows], demos.action, err_msg=name)
        np.testing.assert_array_equal(samples.state[rows], demos.state, err_msg=name)
        for channel, (low, high) in enumerate(band.ranges):
            values = samples.telemetry[rows][..., channel]
            assert low <= values.min() and values.max() <= high, (name, channel)
            # i.i.d. uniform per (sample, joint): spread over the whole range, independent across joints
            assert values.min() < low + 0.02 * (high - low) and values.max() > high - 0.02 * (high - low)
            assert abs(np.corrcoef(values[:, 0], values[:, 1])[0, 1]) < 0.1


def test_per_channel_tiers_copy_each_frame_22_times_and_compensate_only_the_stressed_channels(demos):
    """`--tiers=per_channel`: in a T-only tier C and V stay in the clean ranges, where the paper's linear
    curves are still 1, so the nominal target inverts the temperature capacity alone."""
    samples = augment_by_tier(
        demos, NominalTargets().capacity_models(), np.random.default_rng(0), TIER_RECIPES["per_channel"]
    )

    assert len(samples) == 22 * len(demos) and samples.tiers == tuple(TIER_RECIPES["per_channel"])
    rows = samples.tier == samples.tiers.index("severe_T")
    T, C, V = (samples.telemetry[rows][..., c] for c in range(3))
    assert T.min() >= 60 and T.max() <= 75 and C.max() <= 0.50 and V.min() >= 0.92
    expected = np.clip(samples.action[rows] / np.maximum(linear(T, 43, 75, 0.05), 0.05), -1, 1)
    np.testing.assert_allclose(samples.target[rows][:, ARM], expected[:, ARM], rtol=1e-12)
    assert not samples.clean[rows].any()  # a hot joint alone makes a sample stressed: no identity loss
    # A mild current-only draw can still read nominal on every joint (all C < 0.6): clean, target a_d.
    assert samples.clean[samples.tier == 0].all()
    np.testing.assert_array_equal(samples.target[samples.clean], samples.action[samples.clean])


def test_nominal_targets_invert_the_papers_linear_curves_per_joint(demos):
    samples = augmented(demos, NominalTargets())

    T, C, V = (samples.telemetry[..., c] for c in range(3))
    rho = linear(T, 43, 75, 0.05) * linear(C, 0.60, 1.00, 0.10) * linear(V, 0.90, 0.50, 0.10)
    expected = np.clip(samples.action / np.maximum(rho, 0.05), -1, 1)
    np.testing.assert_allclose(samples.target[:, ARM], expected[:, ARM], rtol=1e-12)
    # Stressed tiers ask for more than the demonstration; the gripper is never compensated.
    stressed = samples.tier > 0
    assert (np.abs(samples.target[stressed, ARM]) >= np.abs(samples.action[stressed, ARM])).all()
    assert np.abs(samples.target[stressed, ARM]).mean() > 2 * np.abs(samples.action[stressed, ARM]).mean()
    np.testing.assert_array_equal(samples.target[:, GRIPPER], samples.action[:, GRIPPER])


def test_clean_samples_are_exactly_the_clean_tier_and_their_nominal_target_is_the_demonstration(demos):
    samples = augmented(demos, NominalTargets())

    np.testing.assert_array_equal(samples.clean, samples.tier == 0)
    np.testing.assert_array_equal(samples.target[samples.clean], samples.action[samples.clean])


def test_randomized_targets_spread_the_samples_over_the_64_dr_curves(demos):
    samples = augmented(demos, RandomizedTargets())

    curves = sample_curve_set(64, seed=0)
    per_curve = np.stack(
        [
            compensation_target(samples.action, supervision_capacity(samples.telemetry, c, (GRIPPER,)))
            for c in curves
        ]
    )  # [64, M, 6]
    matches = (per_curve == samples.target).all(axis=-1)
    assert matches.any(axis=0).all()  # every sample's target is one DR curve's target
    stressed = samples.tier > 0  # where the curves differ
    used = {int(np.flatnonzero(column)[0]) for column in matches[:, stressed].T if column.sum() == 1}
    assert len(used) == 64


def test_physical_targets_invert_the_servo_models_curves(demos):
    samples = augmented(demos, PhysicalTargets(variant="sts3215_c018"))

    model = physical_capacity_model(load_variant("sts3215_c018"))
    expected = compensation_target(samples.action, supervision_capacity(samples.telemetry, model, (GRIPPER,)))
    np.testing.assert_array_equal(samples.target, expected)
    assert not np.array_equal(samples.target, augmented(demos, NominalTargets()).target)


def test_file_targets_invert_a_calibrated_model_read_from_json(tmp_path, demos):
    calibrated = CapacityModel(T=Linear(50.0, 70.0, 0.3), C=Linear(0.7, 1.0, 0.2), V=Linear(0.85, 0.55, 0.2))
    path = tmp_path / "my_arm.json"
    path.write_text(json.dumps(calibrated.to_dict()))

    samples = augmented(demos, FileTargets(path=path))

    T, C, V = (samples.telemetry[..., c] for c in range(3))
    rho = linear(T, 50, 70, 0.3) * linear(C, 0.7, 1.0, 0.2) * linear(V, 0.85, 0.55, 0.2)
    np.testing.assert_allclose(
        samples.target[:, ARM], np.clip(samples.action / np.maximum(rho, 0.05), -1, 1)[:, ARM], rtol=1e-12
    )


@pytest.mark.parametrize(
    ("content", "error", "message"),
    [
        (None, FileNotFoundError, r"calibrated capacity model \(--targets\.path\) .*absent\.json not found"),
        ("{not json", TrainingInputError, r"absent\.json is not valid JSON"),
        ('{"T": {"family": "linear"}}', TrainingInputError, r"needs exactly the channels \('T', 'C', 'V'\)"),
        ("[1, 2]", TrainingInputError, r"absent\.json must hold a JSON object, got list"),
    ],
    ids=["missing", "not json", "missing channels", "not an object"],
)
def test_a_bad_calibrated_model_file_is_refused_saying_why(tmp_path, content, error, message):
    path = tmp_path / "absent.json"
    if content is not None:
        path.write_text(content)

    with pytest.raises(error, match=message):
        FileTargets(path=path).capacity_models()


def test_file_targets_need_a_path_and_randomized_targets_a_curve():
    with pytest.raises(ValueError, match=r"--targets\.type=file needs --targets\.path="):
        FileTargets()
    with pytest.raises(ValueError, match=r"--targets\.n_curves must be at least 1, got 0"):
        RandomizedTargets(n_curves=0)


def test_the_same_generator_seed_gives_the_same_samples(demos):
    first, again, other = (augmented(demos, RandomizedTargets(), seed) for seed in (3, 3, 4))

    np.testing.assert_array_equal(first.telemetry, again.telemetry)
    np.testing.assert_array_equal(first.target, again.target)
    assert not np.array_equal(first.telemetry, other.telemetry)


def test_a_targets_choice_describes_itself_for_the_report():
    expected = {"type": "randomized", "at_floor": "invert", "n_curves": 64, "seed": 0}
    assert RandomizedTargets().describe() == expected
    assert NominalTargets().describe() == {"type": "nominal", "at_floor": "invert"}


def test_at_the_overheat_cut_pass_targets_ask_for_the_command_and_invert_targets_for_the_largest_correction():
    """The STS3215 switches torque off at Max_Temperature_Limit (70 °C): no command moves it there."""
    model = physical_capacity_model(load_variant("sts3215_c001"))
    action = np.full((2, 6), 0.2)
    telemetry = np.tile([[[69.0, 0.1, 1.0]], [[70.0, 0.1, 1.0]]], (1, 6, 1))  # 69 °C, then the cut

    inverted = supervision_target(action, telemetry, model, (GRIPPER,), at_floor="invert")
    passed = supervision_target(action, telemetry, model, (GRIPPER,), at_floor="pass")

    below_cut = 0.2 / model.T(69.0)
    np.testing.assert_allclose(inverted[0, ARM], below_cut)
    np.testing.assert_allclose(passed[0, ARM], below_cut)  # below the cut the two agree
    np.testing.assert_allclose(inverted[1, ARM], 1.0)  # 0.2 / 0.05, clipped
    np.testing.assert_allclose(passed[1, ARM], 0.2)
    with pytest.raises(ValueError, match="at_floor"):
        supervision_target(action, telemetry, model, (GRIPPER,), at_floor="skip")
    for choice in (NominalTargets, PhysicalTargets, RandomizedTargets):  # refused at the flag, before any data
        with pytest.raises(ValueError, match=r"--targets.at_floor='skip' is not one of \['invert', 'pass'\]"):
            choice(at_floor="skip")


def test_the_trainer_builds_its_targets_with_the_configured_at_floor(demos):
    targets = PhysicalTargets(at_floor="pass")
    samples = augment_by_tier(
        demos, targets.capacity_models(), np.random.default_rng(0), passthrough_indices=(GRIPPER,), at_floor="pass"
    )
    cut = samples.telemetry[..., 0] >= 70.0
    assert cut[:, ARM].any()
    np.testing.assert_array_equal(samples.target[cut], samples.action[cut])


def test_motion_targets_ask_for_no_correction_under_heat_alone_and_for_the_supply_ratio_under_sag():
    (model,) = PhysicalTargets(heat="motion").capacity_models()
    action = np.full((3, 6), 0.2)
    telemetry = np.tile([[[62.0, 0.1, 1.0]], [[62.0, 0.1, 0.8]], [[30.0, 0.3, 0.72]]], (1, 6, 1))
    target = supervision_target(action, telemetry, model, (GRIPPER,))
    np.testing.assert_allclose(target[:, ARM], [[0.2] * 5, [0.2 / 0.8] * 5, [0.2 / 0.72] * 5])
    with pytest.raises(ValueError, match="heat"):
        PhysicalTargets(heat="none")
