"""Fixtures shared by the test packages (kept tiny on purpose).

- `twin_calibration_dir`: a tmp folder holding the twin's LeRobot calibration as `so101_twin.json`, to pass
  as `calibration_dir=` (LeRobot looks for `<id>.json` there and mkdirs the folder).
- `patient_bus_client`: LeRobot's Feetech buses and the bare Feetech SDK wait `REPLY_MARGIN_MS` longer
  than their 50 ms / 34 ms for each reply (their timeout formulas otherwise unchanged; every byte still
  goes through the unmodified SDK). A real servo answers within a millisecond; an emulator on a loaded shared CI machine
  was seen to miss three 50 ms windows in a row. Tests that expect a missing reply wait that much longer
  per try; nothing asserts on timing.
- `responsive_emulator`: `patient_bus_client`, for tests that run LeRobot's serial client and the bus
  emulator (maybe also the twin's real-time runner) as threads of one process, where LeRobot's handshake and
  configure() do not retry. Two more things there stall the emulator thread: a full garbage collection of
  the ~200k objects LeRobot's imports leave (~100 ms here) and the default 5 ms GIL switch interval against
  the SDK's busy polling. So the GC is also paused during the test and threads switch every 0.5 ms.
- `single_torch_thread` (autouse, per module): torch runs on one intra-op thread. The adapters in the tests
  are tiny and run at batch 1 as deployed; on a shared two-core machine a second thread only waits on the
  first (measured 3-10x slower under load), and a fixed thread count also fixes the order of floating-point
  reductions behind the exact numbers some tests document.

`make test` runs the suite on two pytest-xdist workers, each test file whole on one worker (`--dist=loadgroup`
with every file its own group, here, so a module fixture is built once), except the files marked `spread`, whose
long cases each record or reuse their own session and so are dealt to the workers one test at a time; the slow
tests start first (`--no-loadscope-reorder` keeps that order: xdist would otherwise start the files with the most
tests), so that no long file is left to one worker at the end. Then the `realtime` tests run alone: those whose bus emulator must answer in
real time. They are every test that needs `patient_bus_client` (marked here) and those that run the emulator
inside a LeRobot console script (`lerobot-record`, `lerobot-rollout`; marked where they are), where no fixture
can widen the reply window. With the second core busy with another worker the emulator missed LeRobot's
window three times in a row (CI, December 2026), so they get the machine to themselves, as a real arm's bus
would.
"""

import gc
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import lerobot.motors.feetech.feetech as lerobot_feetech
import pytest
import scservo_sdk as scs
import torch

from lerobot_tear.paths import CALIBRATION


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark `realtime` every test that needs the emulated bus to answer within LeRobot's reply window; keep each
    file on one xdist worker unless it is marked `spread`; run the `slow` tests first."""
    for item in items:
        if "patient_bus_client" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.realtime)
        if item.get_closest_marker("spread") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="module", autouse=True)
def single_torch_thread() -> Iterator[None]:
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture
def twin_calibration_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "calibration"
    folder.mkdir()
    shutil.copy(CALIBRATION / "so101_twin.json", folder / "so101_twin.json")
    return folder


REPLY_MARGIN_MS = 450.0
"""Added to LeRobot's 50 ms reply window under `patient_bus_client`."""


@pytest.fixture
def patient_bus_client(monkeypatch: pytest.MonkeyPatch) -> None:
    def widened(set_timeout: Callable[[Any, int], None]) -> Callable[[Any, int], None]:
        def set_widened_timeout(port_handler: Any, packet_length: int) -> None:
            set_timeout(port_handler, packet_length)
            port_handler.packet_timeout += REPLY_MARGIN_MS

        return set_widened_timeout

    # LeRobot replaces the SDK's PortHandler.setPacketTimeout on each bus's port with its own function.
    monkeypatch.setattr(scs.PortHandler, "setPacketTimeout", widened(scs.PortHandler.setPacketTimeout))
    monkeypatch.setattr(
        lerobot_feetech, "patch_setPacketTimeout", widened(lerobot_feetech.patch_setPacketTimeout)
    )


@pytest.fixture
def responsive_emulator(patient_bus_client: None) -> Iterator[None]:
    previous, collecting = sys.getswitchinterval(), gc.isenabled()
    sys.setswitchinterval(0.0005)
    gc.disable()
    yield
    sys.setswitchinterval(previous)
    if collecting:
        gc.enable()
