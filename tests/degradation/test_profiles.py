"""Telemetry as data: the evaluation stress profiles, the SFT tiers and the clean-sample mask."""

import numpy as np
import pytest

from lerobot_tear.degradation import (
    STRESS_PROFILES,
    TRAINING_TIERS,
    GroupedActionDegradation,
    TelemetryBand,
    clean_mask,
)
from lerobot_tear.degradation.profiles import TIER_RECIPES, channel_subset_tiers
from lerobot_tear.evaluation.conditions import CONDITIONS, band


def test_profiles_are_the_references():
    assert dict(STRESS_PROFILES) == {
        "cool": TelemetryBand(T=(20, 42), C=(0.10, 0.50), V=(0.92, 1.00)),
        "hot": TelemetryBand(T=(56, 75), C=(0.10, 0.50), V=(0.92, 1.00)),
        "stall": TelemetryBand(T=(20, 42), C=(0.85, 1.05), V=(0.92, 1.00)),
        "brownout": TelemetryBand(T=(20, 42), C=(0.10, 0.50), V=(0.45, 0.68)),
        "all_moderate": TelemetryBand(T=(43, 55), C=(0.60, 0.85), V=(0.70, 0.88)),
        "all_severe": TelemetryBand(T=(56, 75), C=(0.85, 1.05), V=(0.45, 0.68)),
        "T_mod": TelemetryBand(T=(58, 58), C=(0.30, 0.30), V=(1.00, 1.00)),
        "TC_mod": TelemetryBand(T=(55, 55), C=(0.75, 0.75), V=(1.00, 1.00)),
        "TV_mod": TelemetryBand(T=(55, 55), C=(0.30, 0.30), V=(0.72, 0.72)),
        "TCV_mod": TelemetryBand(T=(55, 55), C=(0.75, 0.75), V=(0.72, 0.72)),
        "healthy": TelemetryBand(T=(30, 30), C=(0.30, 0.30), V=(0.96, 0.96)),
    }


def test_training_tiers_are_the_papers_table():
    assert dict(TRAINING_TIERS) == {
        "clean": TelemetryBand(T=(20, 42), C=(0.10, 0.50), V=(0.92, 1.00)),
        "mild": TelemetryBand(T=(43, 55), C=(0.50, 0.75), V=(0.80, 0.92)),
        "moderate": TelemetryBand(T=(50, 65), C=(0.65, 0.90), V=(0.65, 0.85)),
        "severe": TelemetryBand(T=(60, 75), C=(0.80, 1.05), V=(0.45, 0.70)),
    }


class TestPerChannelTiers:
    """`--tiers=per_channel` (ours): the paper's four tiers, and each channel and each pair of channels alone
    at every stressed tier's ranges, the other channels at the clean tier's."""

    def test_the_paper_recipe_is_the_papers_table_and_per_channel_starts_with_it(self):
        assert TIER_RECIPES["paper"] is TRAINING_TIERS
        per_channel = TIER_RECIPES["per_channel"]
        assert list(per_channel)[:4] == ["clean", "mild", "moderate", "severe"]
        assert {name: per_channel[name] for name in TRAINING_TIERS} == dict(TRAINING_TIERS)

    def test_it_adds_six_channel_subsets_for_each_of_the_three_stressed_tiers(self):
        added = [name for name in TIER_RECIPES["per_channel"] if name not in TRAINING_TIERS]
        assert added == [
            f"{tier}_{subset}"
            for tier in ("mild", "moderate", "severe")
            for subset in ("T", "C", "V", "TC", "TV", "CV")
        ]

    @pytest.mark.parametrize(
        ("name", "expected"),
        [
            ("severe_T", TelemetryBand(T=(60, 75), C=(0.10, 0.50), V=(0.92, 1.00))),
            ("mild_C", TelemetryBand(T=(20, 42), C=(0.50, 0.75), V=(0.92, 1.00))),
            ("moderate_TV", TelemetryBand(T=(50, 65), C=(0.10, 0.50), V=(0.65, 0.85))),
            ("severe_CV", TelemetryBand(T=(20, 42), C=(0.80, 1.05), V=(0.45, 0.70))),
        ],
    )
    def test_a_subset_tier_takes_its_channels_from_the_stressed_tier_and_the_rest_from_clean(
        self, name, expected
    ):
        assert TIER_RECIPES["per_channel"][name] == expected

    @staticmethod
    def covering_tiers(condition, tiers):
        """Tiers whose ranges contain the whole reference band of a Table I condition, on every channel."""
        ranges = band(condition).ranges
        return [
            name
            for name, tier in tiers.items()
            if all(
                low <= c_low and c_high <= high for (low, high), (c_low, c_high) in zip(tier.ranges, ranges)
            )
        ]

    def test_every_table_i_condition_lies_inside_some_per_channel_tier(self):
        for condition in ("cool", "stall", "brown", "T_mod", "TC_mod", "TV_mod", "TCV_mod"):
            assert self.covering_tiers(condition, TIER_RECIPES["per_channel"]), condition
        # hot's T range, 56-75 °C, is covered by moderate_T (50-65) and severe_T (60-75) together
        hot = STRESS_PROFILES["hot"]
        assert (
            TIER_RECIPES["per_channel"]["moderate_T"].C == hot.C == TIER_RECIPES["per_channel"]["severe_T"].C
        )

    def test_the_papers_tiers_contain_only_cool_and_tcv_mod_of_table_i(self):
        inside = [name for name in CONDITIONS if self.covering_tiers(name, TRAINING_TIERS)]
        assert inside == ["cool", "TCV_mod"]

    def test_an_unknown_clean_tier_is_refused_naming_the_tiers(self):
        with pytest.raises(ValueError, match=r"the clean tier 'nominal' is not one of the tiers \['clean'"):
            channel_subset_tiers(TRAINING_TIERS, clean="nominal")


class TestSampling:
    def test_fixed_profiles_give_every_joint_the_same_reading_and_draw_nothing(self):
        rng = np.random.default_rng(0)
        np.testing.assert_array_equal(
            STRESS_PROFILES["TCV_mod"].sample(rng, 7), np.tile([55.0, 0.75, 0.72], (7, 1))
        )
        assert rng.random() == np.random.default_rng(0).random()

    def test_random_profiles_draw_each_joint_independently_within_the_band(self):
        readings = STRESS_PROFILES["all_severe"].sample(np.random.default_rng(1), 7)
        assert readings.shape == (7, 3)
        assert np.all(readings >= [56, 0.85, 0.45]) and np.all(readings <= [75, 1.05, 0.68])
        assert len(np.unique(readings[:, 0])) == 7

    def test_channels_are_drawn_as_blocks_in_t_c_v_order(self):
        rng = np.random.default_rng(2)
        expected = np.stack(
            [rng.uniform(56, 75, 7), rng.uniform(0.10, 0.50, 7), rng.uniform(0.92, 1.00, 7)], axis=-1
        )
        np.testing.assert_array_equal(STRESS_PROFILES["hot"].sample(np.random.default_rng(2), 7), expected)

    def test_a_batch_of_samples_for_training(self):
        readings = TRAINING_TIERS["moderate"].sample(np.random.default_rng(3), 6, batch=(4, 100))
        assert readings.shape == (4, 100, 6, 3)
        assert readings[..., 0].min() >= 50 and readings[..., 0].max() <= 65

    def test_rejects_an_inverted_range(self):
        with pytest.raises(
            ValueError, match=r"TelemetryBand.V must be \(low, high\) with low <= high, got \(1.0, 0.9\)"
        ):
            TelemetryBand(T=(20, 42), C=(0.1, 0.5), V=(1.0, 0.9))

    def test_rejects_no_joints(self):
        with pytest.raises(ValueError, match="n_joints must be >= 1, got 0"):
            STRESS_PROFILES["cool"].sample(np.random.default_rng(0), 0)


# Reference code conditions (`scripts/eval_transfer_any_base.py`): mean position-axis capacity over 20,000 draws under the reference linear curves.
MONTE_CARLO = {
    "cool": 1.0,
    "hot": 0.331,
    "stall": 0.226,
    "brownout": 0.259,
    "all_moderate": 0.444,
    "all_severe": 0.019,
}


@pytest.mark.parametrize("profile", sorted(MONTE_CARLO))
def test_mean_position_axis_capacity(profile):
    readings = STRESS_PROFILES[profile].sample(np.random.default_rng(20000), 7, batch=20_000)
    position_capacity = GroupedActionDegradation(action_dim=7).axis_capacity(readings)[:, 0]
    assert position_capacity.mean() == pytest.approx(MONTE_CARLO[profile], abs=0.003)


def test_hot_position_capacity_ranges_from_007_to_058():
    readings = STRESS_PROFILES["hot"].sample(np.random.default_rng(20000), 7, batch=20_000)
    position_capacity = GroupedActionDegradation(action_dim=7).axis_capacity(readings)[:, 0]
    assert position_capacity.min() == pytest.approx(0.07, abs=0.01)
    assert position_capacity.max() == pytest.approx(0.58, abs=0.01)


class TestCleanMask:
    def test_clean_tier_samples_are_clean_and_stressed_tiers_never(self):
        rng = np.random.default_rng(4)
        assert clean_mask(TRAINING_TIERS["clean"].sample(rng, 7, batch=1000)).all()
        for tier in ("mild", "moderate", "severe"):
            assert not clean_mask(TRAINING_TIERS[tier].sample(rng, 7, batch=1000)).any()

    @pytest.mark.parametrize("joint_reading", [[42.0, 0.3, 0.96], [30.0, 0.6, 0.96], [30.0, 0.3, 0.9]])
    def test_bounds_are_strict_and_one_joint_spoils_the_sample(self, joint_reading):
        readings = np.tile([30.0, 0.3, 0.96], (7, 1))
        assert clean_mask(readings)
        readings[4] = joint_reading
        assert not clean_mask(readings)

    def test_rejects_telemetry_without_joints(self):
        with pytest.raises(ValueError, match=r"\[..., n_joints, 3\]"):
            clean_mask(np.zeros(3))
