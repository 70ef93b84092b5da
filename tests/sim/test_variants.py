"""record_variants: one batched twin writes, per variant, the log `lerobot-tear sim-record` writes for it."""

from pathlib import Path

import pandas as pd

from lerobot_tear.sim.scenarios.identify import IdentifyScenario
from lerobot_tear.sim.session import SessionConfig, record_session
from lerobot_tear.sim.variants import record_variants


def test_a_nominal_variant_writes_the_sim_record_log_and_another_variant_differs(tmp_path: Path) -> None:
    config = SessionConfig(duration=1.0, out=tmp_path / "single.parquet", scenario=IdentifyScenario())
    variants = {"nominal": "", "sagging": "supply_sag:r_ohm=0.5"}
    paths = record_variants(config, variants, tmp_path, progress=False)
    single = pd.read_parquet(record_session(config, progress=False))
    nominal, sagging = (pd.read_parquet(paths[name]) for name in ("nominal", "sagging"))
    assert len(nominal) == len(single) == 30  # 1 s at 30 Hz
    pd.testing.assert_frame_equal(nominal, single)
    assert (sagging["shoulder_lift.voltage"] < nominal["shoulder_lift.voltage"]).any()
