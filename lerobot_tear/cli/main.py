"""`lerobot-tear`: one entry point, one sub-command per job.

    lerobot-tear demo                                   the main job on the simulated arm
    lerobot-tear demos --root=data/so101_lift --episodes=50   expert lift demonstrations, a LeRobot dataset
    lerobot-tear sim-record --duration=60 --out=log.parquet
    lerobot-tear emulate --link=/tmp/so101              a Feetech bus with the twin behind it
    lerobot-tear effects [--json]                       the servo model's switchable effects
    lerobot-tear record --robot.type=so101_tear_sim ...  lerobot-record, telemetry as dataset features too
    lerobot-tear wrap --base=POLICY --adapter=ADAPTER --out=DIR    a policy with TeAR for lerobot-rollout
    lerobot-tear import --input=log.csv --mapping=so101_load_sweep --out=outputs/sweep
    lerobot-tear replay outputs/log.parquet             a session in Rerun (.rrd, log or dataset)
    lerobot-tear trial --robot.type=so101_tear_sim --robot.tear.adapter=DIR    heated base/TeAR trials
    lerobot-tear forecast outputs/log.parquet           when each servo was predicted to reach its limit
    lerobot-tear gap outputs/log.parquet --out=outputs/gap   the effect the twin misses, fitted and checked

`lerobot-tear <command> --help` lists every flag of a command with an example.
"""

from __future__ import annotations

import importlib
import logging
import signal
import sys
from collections.abc import Sequence

COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("lerobot_tear.cli.demo", "the main job: a short heated trial of base vs TeAR on the twin, in Rerun"),
    "demos": ("lerobot_tear.cli.demos", "record scripted-expert lift demonstrations on the twin (LeRobot dataset)"),
    "sim-record": ("lerobot_tear.cli.sim_record", "drive the twin through a scenario and write a telemetry log"),
    "emulate": ("lerobot_tear.cli.emulate", "serve the twin as a Feetech bus on a pseudo-terminal"),
    "effects": ("lerobot_tear.cli.effects", "list the servo model's effects and their parameters"),
    "train": ("lerobot_tear.cli.train", "train a TeAR adapter on SO-101 demonstrations (tiered SFT)"),
    "record": ("lerobot_tear.cli.record", "lerobot-record, with the telemetry also as dataset features"),
    "wrap": ("lerobot_tear.cli.wrap", "wrap a LeRobot policy with TeAR for lerobot-rollout --policy.path"),
    "import": ("lerobot_tear.cli.import_log", "read another tool's telemetry CSV through a column mapping"),
    "replay": ("lerobot_tear.cli.replay", "view a .rrd, or turn a telemetry log or dataset into one (Rerun)"),
    "gap": ("lerobot_tear.cli.gap", "name the effect the twin misses in measured telemetry, fit it, show the gap shrink"),
    "trial": ("lerobot_tear.cli.trial", "heated trials of base and TeAR (the paper's SO-101 protocol, Table V)"),
    "forecast": ("lerobot_tear.cli.forecast", "when each servo reaches its thermal limit, replayed over a log"),
    "eval": ("lerobot_tear.cli.eval", "paired evaluation of base, TeAR and baselines (Table I, model mismatch)"),
}


def usage() -> str:
    lines = ["usage: lerobot-tear <command> [--flag=value ...]", "", "commands:"]
    lines += [f"  {name:<12} {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "Run `lerobot-tear <command> --help` for a command's flags."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in {"-h", "--help", "help"}:
        print(usage())
        return 0
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"lerobot-tear: unknown command {command!r}\n\n{usage()}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    prog = f"lerobot-tear {command}"
    try:
        module = importlib.import_module(COMMANDS[command][0])
        return int(module.main(rest, prog=prog) or 0)
    except KeyboardInterrupt as interrupt:
        note = str(interrupt)
        print(f"{prog}: interrupted" + (f"; {note}" if note else ""), file=sys.stderr)
        return INTERRUPTED
    except Exception as error:
        if not isinstance(error, _user_error_types()):
            raise  # a bug: keep the traceback
        print(f"{prog}: error: {_user_message(error, prog)}", file=sys.stderr)
        return 2


INTERRUPTED = 128 + signal.SIGINT
"""Exit code of a command stopped by Ctrl-C, as shells report a process SIGINT ended (130). A command may
raise KeyboardInterrupt("…") to say what it kept; main prints that after "interrupted"."""

USER_ERRORS: dict[str, tuple[str, ...]] = {
    "argparse": ("ArgumentError",),  # an unknown choice, e.g. --scenario.type=nope
    "draccus.utils": ("DraccusException",),  # a flag's value rejected, e.g. by a config's __post_init__
    "lerobot_tear.servo.effects": ("EffectSpecError",),
    "lerobot_tear.servo.calibrated": ("ServoModelFileError",),
    "lerobot_tear.servo.effect": ("EffectModuleError",),
    "lerobot_tear.servo.model": ("ServoModelDiverged",),
    "lerobot_tear.telemetry.log": ("TelemetryLogError",),
    "lerobot_tear.telemetry.column_mapping": ("ColumnMappingError",),
    "lerobot_tear.servo.effects.mechanical": ("PayloadOutOfReach",),
    "lerobot_tear.drivers.base": ("ArmCommunicationError",),
    "lerobot_tear.training.data": ("TrainingInputError",),
    "lerobot_tear.processor.settings": ("TeARSetupError",),
    "lerobot_tear.control.store": ("DoubleRectificationError",),
    "lerobot_tear.viz.replay": ("ReplayInputError",),
    "lerobot_tear.viz.rrd": ("RrdReadError",),
    "lerobot_tear.evaluation.safety": ("TrialSetupError",),
    "lerobot_tear.envs.demos": ("DemosError",),
    "lerobot_tear.health.offline": ("CannotForecast",),
}
"""Errors that mean bad input (flags, files, the arm's wiring), printed as one line with exit code 2. Any
other exception is a bug and keeps its traceback. Looked up in the modules already imported (an error class
whose module was never imported cannot have been raised), so a light command stays light."""


def _user_error_types() -> tuple[type[BaseException], ...]:
    types: list[type[BaseException]] = [FileNotFoundError, FileExistsError]
    for module_name, names in USER_ERRORS.items():
        module = sys.modules.get(module_name)
        if module is not None:
            types += [getattr(module, name) for name in names]
    return tuple(types)


def _user_message(error: BaseException, prog: str) -> str:
    """The error's message, followed by its causes'. A config's own refusal is shown without draccus's
    "Couldn't instantiate class …" wrapper; a flag the parser itself rejected (unknown flag or choice, a
    value of the wrong type) is shown on one line with a pointer to `--help`."""
    if type(error).__name__ == "ParsingError" and error.__cause__ is not None:
        return _user_message(error.__cause__, prog)
    messages = []
    cause: BaseException | None = error
    while cause is not None:
        messages.append(str(cause).rstrip("."))
        cause = cause.__cause__
    message = ": ".join(message for message in messages if message)
    if type(error).__module__.startswith(("draccus", "argparse")):
        return " ".join(message.split()) + f"; see `{prog} --help`"
    return message


if __name__ == "__main__":
    sys.exit(main())
