"""`lerobot-tear eval`: the conditions of both worlds, the statistics against hand-computed numbers, resume,
bad flags, and the acceptance at reduced size (identical nominal trajectories; TeAR above the frozen base over
the stressed conditions of the paper's protocol on paired episodes)."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from lerobot_tear.degradation.profiles import STRESS_PROFILES
from lerobot_tear.degradation.sampler import (
    HELDOUT_COUNT,
    HELDOUT_FAMILIES,
    HELDOUT_SEED,
    sample_curve_set,
)
from lerobot_tear.evaluation import evaluate
from lerobot_tear.evaluation.conditions import (
    LIFT_PEAK_CURRENT_A,
    STRESSED,
    PhysicalSetting,
    episode_telemetry,
    physical_setting,
)
from lerobot_tear.evaluation.episodes import EvalWorld
from lerobot_tear.evaluation.evaluate import EvalConfig, EvalJobsFailed, plan, run
from lerobot_tear.evaluation.executor import LocalExecutorConfig
from lerobot_tear.evaluation.methods import make_rectifier
from lerobot_tear.evaluation.policies import PolicyConfig
from lerobot_tear.evaluation.safety import TrialSetupError
from lerobot_tear.evaluation.statistics import curve_bootstrap, paired_gain, seed_rates
from lerobot_tear.paths import CHECKPOINTS
from lerobot_tear.viz.entities import command_path
from lerobot_tear.viz.rrd import read_rrd

SERIAL = LocalExecutorConfig(workers=1)
"""Jobs in the test's own process: no worker start-up on a shared machine (the executor has its own tests)."""


# --- conditions ------------------------------------------------------------------------------------------------


def test_world_a_telemetry_is_drawn_from_the_reference_band_and_paired_by_seed():
    hot = STRESS_PROFILES["hot"]
    telemetry = episode_telemetry("hot", 7)
    assert telemetry.shape == (6, 3)
    assert ((telemetry[:, 0] >= hot.T[0]) & (telemetry[:, 0] <= hot.T[1])).all()
    np.testing.assert_array_equal(telemetry, episode_telemetry("hot", 7))  # every method sees the same
    assert not np.array_equal(telemetry, episode_telemetry("hot", 8))
    np.testing.assert_array_equal(episode_telemetry("TCV_mod", 3), np.tile([55.0, 0.75, 0.72], (6, 1)))


def test_world_b_settings_stress_only_the_channels_of_the_condition():
    assert physical_setting("cool", 1) == PhysicalSetting(None, None, None)
    hot = physical_setting("hot", 1)
    assert 56.0 <= hot.initial_temperature_c <= 68.0  # below the 70 °C cut less the 2 K margin
    assert hot.supply_ratio is None and hot.current_ratio is None
    brown = physical_setting("brown", 1)
    assert 0.45 <= brown.supply_ratio <= 0.68 and brown.initial_temperature_c is None
    t_mod = physical_setting("T_mod", 1)
    assert (t_mod.initial_temperature_c, t_mod.current_ratio, t_mod.supply_ratio) == (58.0, None, None)
    tcv = physical_setting("TCV_mod", 1)
    assert (tcv.initial_temperature_c, tcv.current_ratio, tcv.supply_ratio) == (55.0, 0.75, 0.72)
    # Protection_Current so that the lift's 0.40 A peak reads C = 0.75: 0.533 A = 82 counts of 6.5 mA.
    assert tcv.protection_current_count() == round(LIFT_PEAK_CURRENT_A / 0.75 / 0.0065) == 82


# --- statistics --------------------------------------------------------------------------------------------------


def test_seed_rates_are_the_mean_and_sample_std_of_per_seed_rates():
    stats = seed_rates({101: [True, True, False, False], 202: [True, True, True, True]})
    assert stats["success_pct"] == 75.0
    assert stats["std_over_seeds_pct"] == pytest.approx(math.sqrt(2 * 25.0**2))  # (50, 100): s = 35.4
    low, high = stats["ci95_pct"]
    assert 25.0 <= low < 75.0 < high <= 100.0
    assert (stats["episodes"], stats["successes"]) == (8, 6)


def test_paired_gain_pairs_episode_by_episode():
    gain = paired_gain([True, True, False], [False, True, False])
    assert gain["delta_pp"] == pytest.approx(100 / 3)
    with pytest.raises(ValueError, match="one to one"):
        paired_gain([True], [True, False])


def test_curve_bootstrap_resamples_whole_curves():
    gain = curve_bootstrap([10.0, -5.0, 20.0])
    assert gain["mean_pp"] == pytest.approx(25 / 3)
    assert -5.0 <= gain["ci95_pp"][0] < 25 / 3 < gain["ci95_pp"][1] <= 20.0
    assert (gain["positive_curves"], gain["curves"]) == (2, 3)


# --- config, plan, resume ----------------------------------------------------------------------------------------


def test_bad_flags_are_refused_with_what_to_fix(tmp_path):
    with pytest.raises(ValueError, match="conditions=.*'warm'"):
        EvalConfig(conditions=["warm"], out=tmp_path)
    with pytest.raises(ValueError, match="base included"):
        EvalConfig(methods=["tear"], out=tmp_path)
    with pytest.raises(ValueError, match="--dr_tear=.*no such adapter folder"):
        EvalConfig(dr_tear=tmp_path / "missing", out=tmp_path)


def test_methods_without_a_checkpoint_are_skipped_and_jobs_are_paired_blocks(tmp_path):
    config = EvalConfig(
        worlds=["action"], conditions=["cool"], seeds=[5], episodes=2, mismatch=False, out=tmp_path
    )
    names = [job.name for job in plan(config)]
    assert "table/action/cool/tear/s5" in names and not any(
        "dr_tear" in n or "no_telemetry" in n for n in names
    )
    assert evaluate.skipped_methods(config) == ["dr_tear", "no_telemetry"]
    seeds = {job.kwargs["method"]: job.kwargs["seeds"] for job in plan(config)}
    assert all(s == [5000, 5001] for s in seeds.values())  # the same episodes for every method
    mismatch = EvalConfig(worlds=["action"], conditions=["cool"], seeds=[5], mismatch=True, out=tmp_path)
    for job in plan(mismatch):
        pickle.dumps(job)  # what a worker process or a Ray task receives


def test_the_mismatch_study_runs_the_held_out_triples_chosen_and_summarizes_those(tmp_path):
    held_out = sample_curve_set(HELDOUT_COUNT, HELDOUT_SEED, HELDOUT_FAMILIES)
    flags = dict(worlds=["action"], conditions=["cool"], methods=["base", "inverse"], seeds=[5], out=tmp_path)
    second_half = EvalConfig(**flags, mismatch_first=4, mismatch_curves=4)
    jobs = {job.name: job for job in plan(second_half) if job.name.startswith("mismatch/")}
    assert sorted({name.split("/")[1] for name in jobs}) == ["c4", "c5", "c6", "c7"]
    assert jobs["mismatch/c6/hot/inverse/s5"].kwargs["curves"] == held_out[6].to_dict()
    # The same job as in a run of all eight: both halves' jobs can share one --out.
    everything = {job.name: job for job in plan(EvalConfig(**flags))}
    assert all(everything[name].kwargs == job.kwargs for name, job in jobs.items())
    # The summary reads the triples run, named as in the jobs: base lifts nothing, the inverse one of two
    # episodes per condition on triple 5 only.
    def episodes(name: str, method: str) -> list[dict[str, bool]]:
        return [{"success": method == "inverse" and name.startswith("mismatch/c5/") and k == 0} for k in range(2)]

    results = {name: episodes(name, job.kwargs["method"]) for name, job in jobs.items()}
    mismatch = evaluate.summarize_mismatch(second_half, results)
    assert mismatch["triples"] == [4, 5, 6, 7]
    assert mismatch["per_curve_pct"] == {"base": [0.0] * 4, "inverse": [0.0, 50.0, 0.0, 0.0]}
    assert mismatch["gains"]["inverse-base"]["positive_curves"] == 1
    with pytest.raises(ValueError, match="mismatch_first=5 with mismatch_curves=4: the triples run are 5..8"):
        EvalConfig(**flags, mismatch_first=5, mismatch_curves=4)


def test_a_run_of_the_cool_condition_alone_reports_no_stressed_gain(tmp_path):
    """The mismatch study's runs evaluate the table at `cool` only: there is no stressed condition to average, so
    the table's Δ column says "—" (it printed "+nan ± 0.0 [+nan, +nan]") and results.json holds no NaN gain."""
    config = EvalConfig(worlds=["action"], conditions=["cool"], methods=["base", "inverse"], seeds=[1], episodes=1,
                        horizon=5, mismatch=False, out=tmp_path, progress=False, executor=SERIAL)  # fmt: skip
    summary = run(config)
    assert summary["table"]["action"]["stressed_gain"] == {}
    assert summary["table"]["action"]["nominal_check"]["inverse"] == {"identical": 1, "episodes": 1}
    assert "| Assumed inverse | " in (table := (tmp_path / "table.md").read_text()) and "nan" not in table
    assert [line.rsplit("|", 2)[1].strip() for line in table.splitlines() if line.startswith("| Assumed")] == ["—"]


def test_finished_jobs_are_kept_and_skipped_on_a_rerun(tmp_path, monkeypatch):
    config = EvalConfig(
        worlds=["action"],
        conditions=["cool"],
        methods=["base"],
        seeds=[1],
        episodes=1,
        horizon=5,
        mismatch=False,
        out=tmp_path,
        progress=False,
        executor=SERIAL,
    )
    first = run(config)
    recording = read_rrd(tmp_path / "rrd" / "action_cool_base.rrd").recordings[0]  # the first cool episode
    frames, _ = recording.scalars(command_path("shoulder_lift", "sent"))
    np.testing.assert_array_equal(frames, np.arange(5))  # every one of its 5 ticks
    assert first["episodes"] == 1 and (tmp_path / "jobs" / "table__action__cool__base__s1.json").exists()

    def must_not_run(**kwargs):
        raise AssertionError("a finished job ran again")

    monkeypatch.setattr(evaluate, "run_block", must_not_run)
    again = run(config)
    assert again["table"] == first["table"]
    changed = EvalConfig(**{**config.__dict__, "horizon": 6})  # other arguments: the job runs again
    with pytest.raises(
        EvalJobsFailed, match=r"table/action/cool/base/s1: AssertionError: a finished job ran again"
    ):
        run(changed)


def test_world_a_degrades_each_arm_joint_by_its_nominal_capacity_which_the_assumed_inverse_undoes():
    """The eval's chain is consistent: world (a)'s deterministic degradation is each arm joint's nominal
    capacity (T_mod, 58 °C: ρ_T = 1 − 0.95·(58 − 43)/32 = 0.5546875; C 0.30 and V 1.00 cost nothing), the
    gripper is spared, and the assumed-model inverse (= TeAR's SFT target) restores an unclipped command."""
    world = EvalWorld("action", "T_mod")
    try:
        telemetry = episode_telemetry("T_mod", 0)
        degradation = world.degradations([0])[0]
        capacity = degradation.axis_capacity(telemetry)
        np.testing.assert_allclose(capacity, [0.5546875] * 5 + [1.0])
        command = np.array([0.1, -0.3, 0.5, 0.05, -0.2, 0.4])
        inverse = make_rectifier("inverse", world.curves).rectify(np.zeros(12), command, telemetry)
        np.testing.assert_allclose(capacity * inverse, command)
        assert inverse[5] == command[5]
    finally:
        world.close()


def test_a_block_steps_its_episodes_together_as_each_would_run_alone():
    """A job steps its seeds on one batched twin; each episode's whole trajectory (hashed every tick) equals
    that seed's run as a block of one, in world (a) with its degradation noise and in world (b) with a
    per-episode pre-heated, current-limited, sagging twin (TCV_mod), under a stateful baseline (MRAC)."""
    for world in ("action", "physical"):
        kwargs = dict(world=world, condition="TCV_mod", method="mrac", horizon=25)
        together = evaluate.run_block(seeds=[11, 12, 13], **kwargs)
        alone = [evaluate.run_block(seeds=[seed], **kwargs)[0] for seed in (11, 12, 13)]
        assert together == alone, world
        assert len({episode["trajectory_sha256"] for episode in together}) == 3  # three different episodes


# --- acceptance ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reduced_run(tmp_path_factory) -> tuple[dict, Path]:
    """World (a), the paper's protocol, at reduced size: every condition, the shipped ACT base (LeRobot's
    `lerobot-train`) and TeAR trained with the paper's recipe on the same demonstrations (nominal-curve
    targets), one evaluation seed, one paired episode per condition."""
    out = tmp_path_factory.mktemp("eval")
    config = EvalConfig(
        policy=PolicyConfig(path=CHECKPOINTS / "act_lift_base"),
        worlds=["action"],
        methods=["base", "tear"],
        tear=CHECKPOINTS / "tear_lift_nominal",
        seeds=[101],
        episodes=1,
        mismatch=False,
        out=out,
        progress=False,
        executor=SERIAL,
    )
    return run(config), out


def test_acceptance_tear_reproduces_the_base_trajectory_bit_for_bit_under_nominal_telemetry(reduced_run):
    summary, out = reduced_run
    table = summary["table"]["action"]
    assert table["nominal_check"]["tear"] == {"identical": 1, "episodes": 1}
    cool = table["cells"]["cool"]
    assert cool["tear"]["mean_gate"] == 0.0 and cool["tear"]["delta_pp"] == 0.0
    written = json.loads((out / "results.json").read_text())
    assert written["table"]["action"]["nominal_check"] == table["nominal_check"]
    assert "| TeAR |" in (out / "table.md").read_text()
    assert (out / "figures" / "success_action.png").stat().st_size > 0


def test_acceptance_tear_beats_the_base_over_the_stressed_conditions(reduced_run):
    """Measured (docs/results.md): the shipped ACT base (cube pose normalised, 500 steps, chunks temporally
    ensembled) lifts seed 101's first episode cool and none of its stressed ones; TeAR lifts TC_mod's (1/7 =
    14 % against 0 %). At 3 seeds x 3 episodes TeAR gains +20.6 pp over the base, bootstrap 95 % interval
    [+11.1, +30.2], most of it under TC_mod (6/9) and T_mod (4/9) against 0/9; it gains nothing under stall,
    brown and TCV_mod. With the scripted expert as the base TeAR loses (57 % against 86 % at seed 101): the
    expert recovers on its own and the adapter over-corrects the temperature-only conditions."""
    summary, _ = reduced_run
    table = summary["table"]["action"]
    base = np.mean([table["cells"][c]["base"]["success_pct"] for c in STRESSED])
    tear = np.mean([table["cells"][c]["tear"]["success_pct"] for c in STRESSED])
    assert table["stressed_gain"]["tear"]["delta_pp"] == pytest.approx(
        tear - base
    )  # paired Δ = difference of means
    assert tear > base, f"TeAR {tear:.0f} % vs base {base:.0f} % over the stressed conditions"


# --- a LeRobot checkpoint as the base ------------------------------------------------------------------------------


def test_a_lerobot_checkpoint_is_the_base_when_given(tmp_path):
    from integration.policies import save_act

    save_act(
        tmp_path / "act", cameras=(), environment_state=True
    )  # state and cube pose: what the lift env gives
    config = EvalConfig(
        policy=PolicyConfig(path=tmp_path / "act"),
        worlds=["action"],
        conditions=["cool"],
        methods=["base", "tear"],
        seeds=[1],
        episodes=1,
        horizon=3,
        mismatch=False,
        out=tmp_path / "run",
        progress=False,
        executor=SERIAL,
    )
    summary = run(config)
    assert summary["base_policy"].startswith("act (")
    assert summary["table"]["action"]["nominal_check"]["tear"] == {"identical": 1, "episodes": 1}


def test_a_policy_that_reads_a_camera_fails_before_the_first_job(tmp_path):
    from integration.policies import save_act

    save_act(tmp_path / "act", cameras=("front",))
    config = EvalConfig(
        policy=PolicyConfig(path=tmp_path / "act"),
        worlds=["action"],
        conditions=["cool"],
        methods=["base"],
        seeds=[1],
        episodes=1,
        mismatch=False,
        out=tmp_path / "run",
    )
    with pytest.raises(TrialSetupError, match=r"observation\.images\.front.*the lift env"):
        run(config)
    assert not (tmp_path / "run" / "jobs").exists()


# --- the (α, γmax) and step-scale sweep ------------------------------------------------------------------------------


def test_a_sweep_job_at_the_adapters_own_bounds_and_step_scale_1_repeats_the_table_job_bit_for_bit():
    """Why the sweep reads those cells from the table's jobs instead of running them again."""
    common = {"world": "action", "condition": "TC_mod", "seeds": [7], "horizon": 20}
    tear = {"method": "tear", "adapter": str(CHECKPOINTS / "tear_lift_nominal"), **common}
    table = evaluate.run_block(**tear)
    assert table == evaluate.run_block(**tear, alpha=0.3, gamma_max=0.75, step_scale=1.0)
    assert table != evaluate.run_block(**tear, alpha=0.1, gamma_max=0.75)  # the bounds do reach the episode
    base = {"method": "base", **common}
    assert evaluate.run_block(**base) == evaluate.run_block(**base, step_scale=1.0)


def test_the_sweep_plans_only_the_cells_the_table_does_not_run(tmp_path):
    config = EvalConfig(
        worlds=["action"],
        conditions=["cool", "hot"],
        methods=["base", "tear"],
        seeds=[3],
        mismatch=False,
        sweep=True,
        sweep_alpha=[0.1, 0.3],
        sweep_gamma_max=[0.75],
        sweep_step_scale=[0.5, 1.0],
        out=tmp_path,
    )
    assert config.tear_bounds() == (0.3, 0.75)  # tear_lift_nominal's config.json, the paper's bounds
    sweep = sorted(job.name for job in plan(config) if job.name.startswith("sweep/"))
    assert sweep == [  # stressed conditions only; at ×1 the base and (0.3, 0.75) come from the table
        "sweep/action/hot/x0.5/a0.1_g0.75/s3",
        "sweep/action/hot/x0.5/a0.3_g0.75/s3",
        "sweep/action/hot/x0.5/base/s3",
        "sweep/action/hot/x1/a0.1_g0.75/s3",
    ]
    sources = evaluate.sweep_sources(config)
    assert sources[("action", "hot", 1.0, None, None)] == "table/action/hot/base"
    assert sources[("action", "hot", 1.0, 0.3, 0.75)] == "table/action/hot/tear"
    without_tear_in_table = EvalConfig(**{**config.__dict__, "methods": ["base"]})
    assert evaluate.sweep_sources(without_tear_in_table)[("action", "hot", 1.0, 0.3, 0.75)] == (
        "sweep/action/hot/x1/a0.3_g0.75"
    )


def _episodes(successes: list[int]) -> list[dict]:
    return [{"success": bool(s)} for s in successes]


def test_the_sweep_summary_reports_gain_spread_interval_and_success_per_cell(tmp_path):
    """Hand-made outcomes, 2 seeds × 2 episodes under hot and T_mod; numbers computed by hand."""
    config = EvalConfig(
        worlds=["physical"],
        conditions=["hot", "T_mod"],
        methods=["base", "tear"],
        seeds=[1, 2],
        episodes=2,
        mismatch=False,
        sweep=True,
        sweep_alpha=[0.1, 0.3],
        sweep_gamma_max=[0.75],
        out=tmp_path,
    )
    results = {
        # the base: hot 1/4 lifted, T_mod 2/4
        "table/physical/hot/base/s1": _episodes([1, 0]),
        "table/physical/hot/base/s2": _episodes([0, 0]),
        "table/physical/T_mod/base/s1": _episodes([1, 1]),
        "table/physical/T_mod/base/s2": _episodes([0, 0]),
        # TeAR at its own bounds (0.3, 0.75): the base's episodes, but one more hot lift
        **{f"table/physical/{c}/tear/s{s}": _episodes(v) for c, s, v in [
            ("hot", 1, [1, 1]), ("hot", 2, [0, 0]), ("T_mod", 1, [1, 1]), ("T_mod", 2, [0, 0])]},
        # α = 0.1: lifts every hot episode, loses T_mod of seed 1
        "sweep/physical/hot/x1/a0.1_g0.75/s1": _episodes([1, 1]),
        "sweep/physical/hot/x1/a0.1_g0.75/s2": _episodes([1, 1]),
        "sweep/physical/T_mod/x1/a0.1_g0.75/s1": _episodes([0, 0]),
        "sweep/physical/T_mod/x1/a0.1_g0.75/s2": _episodes([0, 0]),
    }  # fmt: skip
    sweep = evaluate.summarize_sweep(config, results)
    assert sweep["default"] == {"alpha": 0.3, "gamma_max": 0.75}
    assert sweep["episodes_per_cell"] == 8
    # α = 0.1: paired differences hot (+0, +1, +1, +1), T_mod (−1, −1, 0, 0): mean 1/8 = +12.5 pp;
    # per seed: s1 (hot +50, T_mod −100) → −25, s2 (+100, 0) → +50; their sample std 53.03 pp.
    np.testing.assert_allclose(sweep["gain_pp"]["physical"]["1"], [[12.5], [12.5]])
    assert sweep["std_over_seeds_pp"]["physical"]["1"][0][0] == pytest.approx(75 / math.sqrt(2))
    low, high = sweep["ci95_pp"]["physical"]["1"][0][0]
    assert -50.0 < low < 12.5 < high < 75.0
    assert sweep["success_pct"]["physical"]["1"] == {"hot": [[100.0], [50.0]], "T_mod": [[0.0], [50.0]]}
    assert sweep["base_success_pct"]["physical"]["1"] == {"hot": 25.0, "T_mod": 50.0}
    # α = 0.1 against the own bounds, pair by pair: hot (0, 0, +1, +1), T_mod (−1, −1, 0, 0): 0 on average.
    alpha_01, own = sweep["minus_default_pp"]["physical"]["1"]
    assert own == [{"delta_pp": 0.0, "ci95_pp": [0.0, 0.0]}]
    assert alpha_01[0]["delta_pp"] == 0.0 and alpha_01[0]["ci95_pp"][0] < 0 < alpha_01[0]["ci95_pp"][1]
    assert "best other cell (0.1, 0.75) +0.0 pp" in "\n".join(evaluate.markdown_sweep(sweep))
    assert "cells whose interval excludes 0: none." in "\n".join(evaluate.markdown_sweep(sweep))
    one_seed = evaluate.summarize_sweep(EvalConfig(**{**config.__dict__, "seeds": [1]}), results)
    assert one_seed["std_over_seeds_pp"]["physical"]["1"] == [[None], [None]]  # no spread from one seed


def test_under_each_grid_the_best_cell_against_the_default_leaves_out_only_the_default_itself():
    """On the ×1 grid the adapter's own cell is the reference itself; on the ×0.5 grid the same bounds are
    another cell and may be the best (hand-made gains, one α row, γmax 0.5 and 0.75)."""

    def gain(delta: float, low: float, high: float) -> dict:
        return {"delta_pp": delta, "ci95_pp": [low, high]}

    sweep = {
        "alpha": [0.3],
        "gamma_max": [0.5, 0.75],
        "conditions": ["hot"],
        "episodes_per_cell": 3,
        "default": {"alpha": 0.3, "gamma_max": 0.75},
        "gain_pp": {"action": {"0.5": [[10.0, 40.0]], "1": [[10.0, 30.0]]}},
        "std_over_seeds_pp": {"action": {"0.5": [[None, None]], "1": [[None, None]]}},
        "ci95_pp": {"action": {"0.5": [[[0.0, 20.0], [20.0, 60.0]]], "1": [[[0.0, 20.0], [10.0, 50.0]]]}},
        "base_success_pct": {"action": {"0.5": {"hot": 0.0}, "1": {"hot": 0.0}}},
        "minus_default_pp": {
            "action": {
                "0.5": [[gain(-20.0, -40.0, -5.0), gain(10.0, -5.0, 25.0)]],
                "1": [[gain(-20.0, -40.0, -5.0), gain(0.0, 0.0, 0.0)]],
            }
        },
    }
    half, whole = [line for line in evaluate.markdown_sweep(sweep) if line.startswith("Against")]
    assert "best other cell (0.3, 0.75) +10.0 pp [-5.0, +25.0]" in half
    assert "best other cell (0.3, 0.5) -20.0 pp [-40.0, -5.0]" in whole
    assert whole.endswith("cells whose interval excludes 0: (0.3, 0.5) -20.0.")


def test_the_sweep_grid_in_table_md_marks_the_adapters_own_bounds_and_states_its_size(tmp_path):
    config = EvalConfig(
        worlds=["action"],
        conditions=["TCV_mod"],
        methods=["base", "tear"],
        seeds=[101],
        episodes=1,
        horizon=60,
        mismatch=False,
        sweep=True,
        sweep_alpha=[0.3],
        sweep_gamma_max=[0.75, 1.0],
        out=tmp_path,
        progress=False,
        executor=SERIAL,
    )
    summary = run(config)
    assert np.shape(summary["sweep"]["gain_pp"]["action"]["1"]) == (1, 2)  # rows α, columns γmax
    assert summary["jobs"] == 3  # the table's base and TeAR, and one sweep cell: (0.3, 1.0)
    text = (tmp_path / "table.md").read_text()
    grid = text[text.index("### Sweep, world (a) the paper's protocol, step scale ×1"):]
    assert "1 paired episodes per cell: TCV_mod" in grid and "Base success: TCV_mod" in grid
    row = next(line for line in grid.splitlines() if line.startswith("| 0.3 |"))
    _, default, wider = row.strip("| ").split(" | ")
    assert default.startswith("**") and not wider.startswith("**")  # (0.3, 0.75) in bold, no ± from one seed
    assert "±" not in row
    assert (tmp_path / "figures" / "sweep_action_x1.png").exists()


def test_load_adapter_with_other_bounds_keeps_the_weights():
    from lerobot_tear.evaluation.methods import load_adapter

    own = load_adapter(CHECKPOINTS / "tear_lift_demo")
    swept = load_adapter(CHECKPOINTS / "tear_lift_demo", alpha=0.1, gamma_max=1.0)
    assert (swept.config.alpha, swept.config.gamma_max_deploy) == (0.1, 1.0)
    for (name, a), (_, b) in zip(own.state_dict().items(), swept.state_dict().items()):
        assert a.equal(b), name


def test_sweep_bounds_outside_tears_reach_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"sweep_gamma_max=\[1.5\] must be distinct numbers in \(0, 1\]"):
        EvalConfig(sweep=True, sweep_gamma_max=[1.5], out=tmp_path)


def test_the_command_refuses_a_bad_flag_with_exit_code_2_and_makes_nothing(tmp_path, capsys):
    from lerobot_tear.cli.main import main

    assert main(["eval", "--episodes=0", f"--out={tmp_path / 'run'}"]) == 2
    assert "episodes=0 must be a positive whole number" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
