"""Training checkpoints: everything a stopped run needs to continue exactly where it was.

    output_dir/
      checkpoints/000500/
        config.json, model.safetensors   the adapter (TeARAdapter.save_pretrained / from_pretrained)
        train_config.json                the TrainConfig (draccus JSON: `--config_path=` reads it back)
        training_state.pt                step, optimizer, LR schedule, RNG states, losses, data fingerprint
      last -> checkpoints/000500         the latest checkpoint

A checkpoint is written to a temporary folder and renamed into place, and `last` is swapped atomically, so a
crash while saving leaves `last` pointing at the previous, complete checkpoint.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import pickle
import shutil
from pathlib import Path
from typing import Any, Final

import draccus
import torch
from draccus.utils import DraccusException

from lerobot_tear.json_files import read_json_object
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.config import RESUME_FREE_FIELDS, TrainConfig
from lerobot_tear.training.data import TrainingInputError

CHECKPOINTS_DIR: Final[str] = "checkpoints"
LAST_LINK: Final[str] = "last"
TRAIN_CONFIG_FILENAME: Final[str] = "train_config.json"
TRAINING_STATE_FILENAME: Final[str] = "training_state.pt"


def checkpoint_dir(output_dir: Path, step: int) -> Path:
    """`output_dir/checkpoints/<step>`, zero-padded so that names sort by step."""
    return Path(output_dir) / CHECKPOINTS_DIR / f"{step:06d}"


def save_checkpoint(
    output_dir: Path, step: int, adapter: TeARAdapter, config: TrainConfig, state: dict[str, Any]
) -> Path:
    """Write the checkpoint of `step` and point `output_dir/last` at it; returns its folder."""
    final = checkpoint_dir(output_dir, step)
    partial = final.with_name(final.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    adapter.save_pretrained(partial)
    (partial / TRAIN_CONFIG_FILENAME).write_text(encode_config(config))
    torch.save(state, partial / TRAINING_STATE_FILENAME)
    shutil.rmtree(final, ignore_errors=True)
    partial.rename(final)
    link = Path(output_dir) / LAST_LINK
    swap = link.with_name(LAST_LINK + ".partial")
    swap.unlink(missing_ok=True)
    swap.symlink_to(final.relative_to(output_dir))
    os.replace(swap, link)
    return final


def last_checkpoint(output_dir: Path) -> Path:
    """The folder `output_dir/last` points at."""
    link = Path(output_dir) / LAST_LINK
    if link.is_symlink() and not link.resolve().is_dir():
        raise TrainingInputError(
            f"cannot resume {output_dir}: {link} points at {os.readlink(link)}, which is not a checkpoint "
            f"folder; {resume_advice(output_dir)}"
        )
    if not link.exists():
        raise FileNotFoundError(
            f"nothing to resume in {output_dir}: it has no {LAST_LINK} checkpoint "
            "(start the run without --resume, or give the --output_dir of a run that saved one)"
        )
    return link.resolve()


def resume_advice(output_dir: Path) -> str:
    """What to do when the last checkpoint of a run cannot be resumed."""
    return (
        f"resume from an earlier checkpoint (point {Path(output_dir) / LAST_LINK} at one in "
        f"{Path(output_dir) / CHECKPOINTS_DIR}/) or train into a new --output_dir"
    )


TRAINING_STATE_KEYS: Final = frozenset(
    {"step", "optimizer", "scheduler", "rng", "batch_rng", "recent_losses", "val_history", "data_fingerprint"}
)
"""What `Trainer.state_dict` saves and `Trainer.resume` reads back."""


def load_training_state(checkpoint: Path) -> dict[str, Any]:
    """The `training_state.pt` of a checkpoint folder; a TrainingInputError if it is unreadable or partial."""
    path = Path(checkpoint) / TRAINING_STATE_FILENAME
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {checkpoint} has no {TRAINING_STATE_FILENAME}")
    output_dir = Path(checkpoint).parent.parent
    try:
        state = torch.load(path, weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as error:
        problem = " ".join(str(error).split()).split(". ")[0][:160]  # torch's messages run to paragraphs
        raise TrainingInputError(
            f"cannot resume: {path} is unreadable (truncated or corrupt? {problem}); "
            f"{resume_advice(output_dir)}"
        ) from None
    missing = sorted(TRAINING_STATE_KEYS - set(state if isinstance(state, dict) else ()))
    if missing:
        raise TrainingInputError(
            f"cannot resume: {path} lacks {', '.join(missing)}; {resume_advice(output_dir)}"
        )
    return state


def check_saved_config(checkpoint: Path, output_dir: Path) -> Path:
    """The checkpoint's `train_config.json`, refused unless it reads back into a TrainConfig."""
    path = Path(checkpoint) / TRAIN_CONFIG_FILENAME
    try:
        read_json_object(path, "checkpoint training config", TrainingInputError)
    except TrainingInputError as error:
        raise TrainingInputError(f"cannot resume: {error}; {resume_advice(output_dir)}") from None
    try:
        with draccus.config_type("json"):
            args = [f"--output_dir={output_dir}"]
            draccus.parse(TrainConfig, config_path=path, args=args, exit_on_error=False)
    except (DraccusException, ValueError) as error:
        problem = " ".join(str(error.__cause__ or error).split())
        raise TrainingInputError(
            f"cannot resume: {path} does not read back as a training config ({problem}); "
            f"{resume_advice(output_dir)}"
        ) from None
    return path


def encode_config(config: TrainConfig) -> str:
    """The config as draccus JSON, the format `--config_path=` reads."""
    stream = io.StringIO()
    with draccus.config_type("json"):
        draccus.dump(config, stream, indent=2)
    return stream.getvalue() + "\n"


def _simple_defaults() -> dict[str, Any]:
    """`TrainConfig`'s plain (non-factory) field defaults, as its saved config stores them."""
    return {
        f.name: f.default
        for f in dataclasses.fields(TrainConfig)
        if f.default is not dataclasses.MISSING and isinstance(f.default, (str, int, float, bool))
    }


def check_resumable(checkpoint: Path, config: TrainConfig) -> None:
    """Refuse to resume `checkpoint` with a config that would train differently from the one that saved it."""
    saved = read_json_object(
        Path(checkpoint) / TRAIN_CONFIG_FILENAME, "checkpoint training config", TrainingInputError
    )
    current = json.loads(encode_config(config))
    # A checkpoint saved before a flag existed trained with that flag's default (e.g. --tiers=paper).
    saved = {**_simple_defaults(), **saved}
    differing = sorted(
        key
        for key in saved.keys() | current.keys()
        if key not in RESUME_FREE_FIELDS and saved.get(key) != current.get(key)
    )
    if differing:
        changes = "; ".join(
            f"{key}: checkpoint {saved.get(key)!r}, now {current.get(key)!r}" for key in differing
        )
        raise TrainingInputError(
            f"cannot resume {checkpoint}: the run's settings changed ({changes}). Resuming continues the "
            f"same run: pass its flags (saved in {checkpoint / TRAIN_CONFIG_FILENAME}), or train into a new "
            "--output_dir"
        )
