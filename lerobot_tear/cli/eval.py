"""`lerobot-tear eval`: paired evaluation of the frozen base, TeAR and the baselines on the SO-101 lift task
under the TeAR paper's eight conditions (Table I) in two worlds, and its model-mismatch study. See
docs/results.md.

    # The reduced run (one seed, 2 episodes per cell, 2 mismatch curves), a few minutes:
    lerobot-tear eval --quick=true --out=outputs/eval/quick
    # The ACT base and every shipped adapter, both worlds (the run of docs/results.md):
    lerobot-tear eval --policy.path=checkpoints/act_lift_base --tear=checkpoints/tear_lift_nominal \\
        --dr_tear=checkpoints/dr_tear_lift --no_telemetry=checkpoints/tear_lift_no_telemetry \\
        --seeds='[101,202]' --episodes=3 --mismatch=false --out=outputs/eval/act
    # The mismatch study on the second half of the eight held-out curve triples (triples 4-7, numbered from 0):
    lerobot-tear eval --worlds='[action]' --conditions='[cool]' --methods='[base,tear,inverse]' \\
        --mismatch_first=4 --mismatch_curves=4 --out=outputs/eval/mm
    # The (α, γmax) and step-scale sweep of TeAR's bounds over the stressed conditions (gain over the base):
    lerobot-tear eval --sweep=true --sweep_alpha='[0.1,0.3,0.5]' --sweep_gamma_max='[0.5,0.75,1.0]' \
        --sweep_step_scale='[0.5,1.0]' --mismatch=false --out=outputs/eval/sweep
    # On a Ray cluster (the `ray` extra), or in this process only:
    lerobot-tear eval --executor.type=ray --executor.address=auto --out=outputs/eval/full
    lerobot-tear eval --executor.workers=1 --quick=true --out=outputs/eval/quick
    # Go on after Ctrl-C: the same command again (finished jobs in <out>/jobs are kept and skipped).

Writes <out>/results.json, <out>/table.md (Table I's layout), <out>/figures/*.png and, for the first episode of
--rrd_conditions × --rrd_methods (default cool and hot, base and TeAR), <out>/rrd/<world>_<condition>_<method>.rrd.
"""

from __future__ import annotations

from collections.abc import Sequence


def main(argv: Sequence[str], prog: str = "lerobot-tear eval") -> int:
    from lerobot_tear.cli.args import parse_config
    from lerobot_tear.evaluation.evaluate import RESULTS_JSON, TABLE_MD, EvalConfig, markdown, run

    config = parse_config(EvalConfig, argv, prog, doc=__doc__)
    try:
        summary = run(config)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(
            f"finished jobs are kept in {config.out / 'jobs'}; run the same command again to go on"
        ) from None
    print("\n" + markdown(summary))
    print(
        f"\nResults: {config.out / RESULTS_JSON}, {config.out / TABLE_MD}, figures in {config.out / 'figures'}"
    )
    if (config.out / "rrd").is_dir():
        print(f"Recordings: {config.out / 'rrd'} (open one with: rerun <file>.rrd)")
    return 0
