"""Sessions the model-gap tests share, each recorded once per test run by `lerobot-tear sim-record` and
stripped of its metadata (only the measured channels and goals remain, so nothing in the file can reveal
which effect was switched on).

- `identify_session(spec)`: the 75 s identification session (`--scenario.type=identify
  --scenario.multisine_s=10 --duration=75 --seed=3`), recorded with `--effects=spec` ("" the nominal twin).
  About 17 s of CPU each on a quiet machine; the acceptance set, the hidden supply sag and the fault tests
  all start from the nominal one.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest

from lerobot_tear.cli.import_log import write_log
from lerobot_tear.cli.main import main
from lerobot_tear.gap.data import strip_metadata
from lerobot_tear.telemetry.log import read_telemetry_log

IDENTIFY = ("sim-record", "--scenario.type=identify", "--scenario.multisine_s=10", "--duration=75", "--seed=3")


@contextmanager
def _logging_kept() -> Iterator[None]:
    """main() calls logging.basicConfig; a session fixture runs before any test's own logging guard."""
    handlers, level = logging.root.handlers[:], logging.root.level
    yield
    logging.root.handlers[:], logging.root.level = handlers, level


def _recorder(folder: Path, command: Sequence[str]) -> Callable[[str], Path]:
    recorded: dict[str, Path] = {}

    def record(spec: str = "") -> Path:
        if spec not in recorded:
            raw = folder / f"session{len(recorded)}.parquet"
            with _logging_kept():
                assert main([*command, *([f"--effects={spec}"] if spec else []), f"--out={raw}"]) == 0
            stripped = raw.with_suffix(".stripped.parquet")
            write_log(strip_metadata(read_telemetry_log(raw)), stripped)
            recorded[spec] = stripped
        return recorded[spec]

    return record


@pytest.fixture(scope="session")
def identify_session(tmp_path_factory) -> Callable[[str], Path]:
    """The stripped 75 s identification session recorded with `--effects=spec` (see the module docstring)."""
    return _recorder(tmp_path_factory.mktemp("identify"), IDENTIFY)
