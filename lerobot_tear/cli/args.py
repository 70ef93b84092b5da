"""Parse a command's flags into its config dataclass with draccus, LeRobot's flag style (`--key=value`).

Shorthands users expect from other tools are accepted and rewritten before draccus sees them: a bare
boolean flag (`--json` → `--json=true`), a choice given by name (`--scenario hold` →
`--scenario.type=hold`), and a choice's own flags without its type, which then mean the default's
(`--scenario.lever_m=0.2` → `--scenario.type=mix --scenario.lever_m=0.2`).

Bad flags raise (draccus's errors, argparse's `ArgumentError`) instead of exiting, so that `lerobot-tear`
prints them as one line.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Sequence

import draccus


def parse_config[T](config_class: type[T], argv: Sequence[str], prog: str, doc: str | None = None) -> T:
    """Parse `argv` into `config_class`; `--help` prints `doc` (the command's examples), then every flag
    with its comment, and exits."""
    if doc and any(arg in ("-h", "--help") for arg in argv):
        print(doc)
    args = _expand_shorthands(config_class, list(argv))
    return draccus.parse(config_class, args=args, prog=prog, exit_on_error=False)


def _expand_shorthands(config_class: type, argv: list[str]) -> list[str]:
    hints = typing.get_type_hints(config_class)
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    booleans = {name for name in fields if hints[name] is bool}
    choices = {
        name
        for name in fields
        if isinstance(hints[name], type) and issubclass(hints[name], draccus.ChoiceRegistry)
    }
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        name, equals, value = token[2:].partition("=") if token.startswith("--") else ("", "", "")
        following = argv[i + 1] if i + 1 < len(argv) else None
        if name in booleans and not equals and (following is None or following.startswith("--")):
            out.append(f"--{name}=true")
        elif name in choices:
            if not equals and following is not None and not following.startswith("--"):
                value, i = following, i + 1
            out.append(f"--{name}.type={value}")
        else:
            out.append(token)
        i += 1
    if not any(token.startswith("--config_path") for token in out):  # a config file may name the type
        out = _default_choice_types(out, {name: fields[name] for name in choices}, hints)
    return out


def _default_choice_types(argv: list[str], choices: dict[str, dataclasses.Field], hints: dict) -> list[str]:
    """Where a choice's flags are given without its type, prepend the default's type and the settings it
    differs from its class in (the demo's mix hangs 0.5 kg, not the class's 0.3), which the flags given
    then override."""
    given = {token[2:].partition("=")[0] for token in argv if token.startswith("--")}
    defaults = []
    for name, field in choices.items():
        if f"{name}.type" in given or not any(flag.startswith(f"{name}.") for flag in given):
            continue
        if field.default_factory is dataclasses.MISSING:
            continue
        default = field.default_factory()
        defaults.append(f"--{name}.type={hints[name].get_choice_name(type(default))}")
        defaults += [
            f"--{name}.{setting.name}={getattr(default, setting.name)}"
            for setting in dataclasses.fields(default)
            if setting.init and getattr(default, setting.name) != _field_default(setting)
        ]
    return [*defaults, *argv]


def _field_default(setting: dataclasses.Field) -> object:
    """A field's default value, also when it is given by a factory."""
    if setting.default_factory is not dataclasses.MISSING:
        return setting.default_factory()
    return setting.default
