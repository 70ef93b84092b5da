"""What a model-gap run leaves on disk: the JSON contract, a Markdown report with its figure, the calibrated model.

`output_paths(out_dir, json_path)` names the files a run will write, so a command can refuse to replace them
before it spends minutes on the analysis; `write_outputs(result, ...)` writes each through a temporary file
and a rename, so an interrupted run never leaves a half-written file in place of an earlier one.

- `gap.json`: `GapResult.to_dict()` (the contract: `effects`, `gap`, `unexplained`, `candidates`, `not_testable`);
- `report.md`: the noise check, the delay, the accepted effects, the test gap with intervals, every candidate's
  scores, what could not be tested and the residual left; it embeds
- `residuals.png`: test-data NRMSE before/after per channel (95 % block-bootstrap intervals), the test blocks'
  residuals before and after in the channels that changed most, and each accepted effect's residual against
  its discriminating regressor;
- `comparison.rrd`: the Rerun recording of measured against the starting and the final model on the test blocks,
  a view per joint and channel (`lerobot_tear.gap.recording`; open it with `rerun comparison.rrd`);
- `calibrated_model.json`: the final servo model, a calibrated-model file that `--model` loads (sim-record,
  the twin, the emulator, train, and `gap` itself for a further round).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from lerobot_tear.gap.analysis import GapResult
from lerobot_tear.gap.candidates import profile_of
from lerobot_tear.gap.data import CHANNELS, GapData
from lerobot_tear.gap.fit import BATCHES
from lerobot_tear.servo.calibrated import servo_model_to_dict

UNITS = {"pos": "deg", "vel": "deg/s", "load": "duty", "current": "A", "voltage": "V", "temperature": "°C"}
FILES = {"json": "gap.json", "report": "report.md", "figure": "residuals.png", "model": "calibrated_model.json",
         "rerun": "comparison.rrd"}


def output_paths(out_dir: Path, json_path: Path | None = None) -> dict[str, Path]:
    """The files a run writes: report, figure and model in `out_dir`, the JSON there or at `json_path`."""
    paths = {key: out_dir / name for key, name in FILES.items()}
    if json_path is not None:
        paths["json"] = json_path
    return paths


def write_outputs(result: GapResult, paths: dict[str, Path]) -> dict[str, Path]:
    """Write every output of `result` to `paths` (see the module docstring)."""
    for path in paths.values():
        path.parent.mkdir(parents=True, exist_ok=True)
    contract = result.to_dict()
    contract["outputs"] = {key: str(path) for key, path in paths.items()}
    _atomic_write(paths["json"], json.dumps(contract, indent=2, ensure_ascii=False, default=_jsonable) + "\n")
    _atomic_write(paths["model"], json.dumps(servo_model_to_dict(result.model), indent=2, ensure_ascii=False) + "\n")
    figure_tmp = paths["figure"].with_name(paths["figure"].name + ".tmp.png")
    plot_residuals(result, figure_tmp)
    os.replace(figure_tmp, paths["figure"])
    from lerobot_tear.gap.recording import write_recording  # it imports this module's helpers

    recording_tmp = paths["rerun"].with_name(paths["rerun"].name + ".tmp.rrd")
    write_recording(result, recording_tmp)
    os.replace(recording_tmp, paths["rerun"])
    _atomic_write(paths["report"], markdown(contract, paths))
    return paths


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


# --- the figure ---------------------------------------------------------------------------------------------------


def test_channels(result: GapResult) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """The test rows (scored) and per channel (measured, starting model, final model), each [rows, joints];
    NaN where the channel is not scored. The starting model is compared with the data as first read (before
    any alignment), the final one with the aligned data, as the test gap scores them."""
    p = result.test_predictions
    before_data: GapData = p["before_data"]
    rows = p["before_run"].rows[p["before_run"].scored]
    out = {}
    for channel in CHANNELS:
        series = []
        for data, run, tf in ((before_data, p["before_run"], p["before_tf"]), (result.data, p["after_run"], p["after_tf"])):
            predicted = run.channels[channel][0][run.scored] if channel in run.channels else tf[channel][0][rows]
            scored = data.scored[channel][rows]
            series.append((np.where(scored, data.channel(channel)[rows], np.nan), np.where(scored, predicted, np.nan)))
        (measured, before), (measured_after, after) = series
        out[channel] = (measured, before, after + (measured - measured_after))  # after on the data as first read
    return rows, out


def test_residuals(result: GapResult) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The test rows (scored) and the before / after residuals (model − measured) per channel, [rows, joints]."""
    rows, channels = test_channels(result)
    before = {c: b - m for c, (m, b, a) in channels.items()}
    after = {c: a - m for c, (m, b, a) in channels.items()}
    return rows, before, after


def plot_residuals(result: GapResult, path: Path) -> Path:
    """The report's figure (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gap = result.gap
    rows, before, after = test_residuals(result)
    channels = [c for c in CHANNELS if c in gap.get("before", {})]
    changed = sorted(channels, key=lambda c: _ratio(gap, c))[:3]
    accepted = result.accepted[:3]
    n_panels = 1 + len(changed) + len(accepted)
    fig, axes = plt.subplots(n_panels, 1, figsize=(10, 2.6 * n_panels), squeeze=False)
    axes = axes[:, 0]
    ax = axes[0]
    x = np.arange(len(channels))
    for offset, key, colour in ((-0.2, "before", "tab:red"), (0.2, "after", "tab:blue")):
        values = [gap[key][c]["nrmse"] or 0.0 for c in channels]
        errors = np.array([_error_bar(gap[key][c]) for c in channels]).T
        ax.bar(x + offset, values, 0.4, yerr=errors, color=colour, label=f"{key}: {_model_label(result, key)}", capsize=3)
    ax.set_xticks(x, channels)
    ax.set_ylabel("test NRMSE")
    ax.set_title(f"Held-out test gap ({gap.get('blocks', 0)} blocks, {gap.get('seconds', 0)} s), 95 % block bootstrap")
    ax.legend(fontsize=8)
    sample = np.arange(len(rows))
    for ax, channel in zip(axes[1 : 1 + len(changed)], changed):
        j = int(np.nanargmax(np.nanmean(np.abs(before[channel]), axis=0))) if np.isfinite(before[channel]).any() else 0
        ax.plot(sample, before[channel][:, j], ".", ms=2, color="tab:red", label="before")
        ax.plot(sample, after[channel][:, j], ".", ms=2, color="tab:blue", label="after")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{channel} [{UNITS[channel]}]")
        ax.set_title(f"{result.data.joints[j]} {channel}: model − measured on the test blocks (rows in order)", fontsize=9)
        ax.legend(fontsize=8, markerscale=4)
    for ax, accepted_effect in zip(axes[1 + len(changed) :], accepted):
        profile = profile_of(accepted_effect.candidate.effect)
        channel = accepted_effect.candidate.fitted_channels()[0]
        if profile.regressor is None or channel not in before:
            ax.set_axis_off()
            continue
        regressor = np.asarray(profile.regressor(result.data), dtype=float)[rows]
        ax.plot(regressor.ravel(), before[channel].ravel(), ".", ms=2, color="tab:red", label="before")
        ax.plot(regressor.ravel(), after[channel].ravel(), ".", ms=2, color="tab:blue", label="after")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel(profile.regressor_name or "regressor")
        ax.set_ylabel(f"{channel} residual [{UNITS.get(channel, '')}]")
        ax.set_title(f"{accepted_effect.candidate.label}: residual against its regressor (test rows, all joints)", fontsize=9)
        ax.legend(fontsize=8, markerscale=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def _ratio(gap: dict, channel: str) -> float:
    ratio = gap.get("ratio", {}).get(channel, {}).get("after_over_before")
    return 1.0 if ratio is None else float(ratio)


def _error_bar(entry: dict) -> tuple[float, float]:
    value, interval = entry.get("nrmse") or 0.0, entry.get("interval_95")
    if not interval:
        return 0.0, 0.0
    return max(0.0, value - interval[0]), max(0.0, interval[1] - value)


def _model_label(result: GapResult, key: str) -> str:
    if key == "before":
        return result.start_description or "starting model"
    names = [a.candidate.label for a in result.accepted]
    return "+ " + ", ".join(names) if names else "unchanged"


# --- the Markdown report ------------------------------------------------------------------------------------------


def markdown(contract: dict, paths: dict[str, Path]) -> str:
    """The report of one run from its JSON contract."""
    data, noise, delay, gap = contract["data"], contract["noise_check"], contract["delay"], contract["gap"]
    lines = [
        "# Model-gap report",
        "",
        f"Data: {', '.join(data['sources'])} — {data['seconds']} s measured, {len(data['episodes'])} episode(s); "
        f"split by {data['split']['by']}: "
        + ", ".join(f"{s} {data['split'][s]['blocks']} blocks / {data['split'][s]['seconds']} s" for s in ("train", "val", "test"))
        + ".",
        f"Starting model: {contract['model']['start']} ({contract['model']['variant']}).",
        "Conditions: " + ", ".join(f"{k} = {data['conditions'][k]} ({data['conditions']['origin'].get(k, '')})"
                                   for k in ("variant", "supply_v", "ambient_c")) + ".",  # fmt: skip
        "",
        "## 1. Noise check (the starting model on its own simulated data)",
        "",
        noise["message"] + ".",
        "",
        "| channel | self-replay NRMSE (floor) | data NRMSE |",
        "|---|---|---|",
        *[f"| {c} | {_f(noise['floor_nrmse'].get(c))} | {_f(noise['data_nrmse'].get(c))} |" for c in noise["floor_nrmse"]],
        "",
        "## 2. Delay",
        "",
        f"Command-to-response delay beyond the model's: {delay['delay_s'] * 1000:.1f} ms "
        f"(95 %: {delay['interval_95_s'][0] * 1000:.1f} … {delay['interval_95_s'][1] * 1000:.1f} ms, "
        f"{delay['moving_rows']} moving rows; {'significant' if delay['significant'] else 'not significant'}).",
        "",
        "## 3. Named effects",
        "",
    ]
    if contract["effects"]:
        lines += ["| round | effect | parameters (95 %) | channels | validation gain |", "|---|---|---|---|---|"]
        for effect in contract["effects"]:
            params = "; ".join(f"{name} = {_f(p['value'])} {p['unit']} [{_interval(p['interval_95'])}]"
                               + (f" ({p['effective_samples']:.0f} effective samples)" if p.get("effective_samples") else "")
                               + (" (at bound)" if p.get("at_bound") else "") for name, p in effect["params"].items())  # fmt: skip
            if effect.get("derived"):
                d = effect["derived"]
                params += f"; {d['name']} = {_f(d['value'])} {d['unit']} [{_interval(d['interval_95'])}]"
            lines.append(f"| {effect['round']} | {effect['label']} ({effect['action']}, {effect['sharing']}) | {params} | "
                         f"{', '.join(effect['channels'])} | {effect['validation_gain']:.1%} |")  # fmt: skip
        lines += ["", f"The 95 % intervals treat the residuals as correlated in time and across joints (their variance from "
                  f"{BATCHES} contiguous batches of log rows); they cover the fit's noise, not a bias of the model's structure.", ""]
        for effect in contract["effects"]:
            for alias in effect.get("aliases", []):
                lines.append(f"- {alias['verdict']}.")
    else:
        lines.append("No effect was added.")
    lines += ["", f"Unexplained: {contract['unexplained']['description']}.", ""]
    lines += ["## 4. Gap on the untouched test data", "", f"Normaliser: {gap.get('normaliser', '')}.", "",
              "| channel | before | after | after / before |", "|---|---|---|---|"]  # fmt: skip
    lines += _gap_rows(gap)
    if gap.get("static_hold"):
        lines += ["", f"Held rows, {gap['static_hold']['description']}:", "",
                  "| channel | before | after | after / before |", "|---|---|---|---|", *_gap_rows(gap["static_hold"])]  # fmt: skip
    lines += ["", f"![residuals before and after]({_relative(paths['figure'], paths['report'])})", ""]
    lines += ["## 5. Where data and model disagree (train + validation, starting model)", ""]
    for where in contract["diagnostics"].get("where", []):
        lines.append(f"- {where['joint']} {where['channel']}: worst in {where['regime']} "
                     f"(RMS {_f(where['rms'])} against {_f(where['overall_rms'])} overall)")  # fmt: skip
    if not contract["diagnostics"].get("where"):
        lines.append("- nowhere beyond the noise floor")
    lines += ["", "## 6. Every candidate", "",
              "| round | candidate | engine | train gain | ΔBIC | validation gain | verdict |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in contract["candidates"]:
        validation = c.get("validation")
        verdict = "accepted" if c["accepted"] else (validation["reason"] if validation else "not shortlisted")
        lines.append(f"| {c['round']} | {c['label']} | {c['engine']} | {_pct(c['screen'].get('train_gain'))} | "
                     f"{_f(c['screen'].get('delta_bic'))} | {_pct(validation['gain']) if validation else '–'} | {verdict} |")  # fmt: skip
    lines += ["", "## 7. Not testable on this data", ""]
    lines += [f"- {n['name']}: {n['reason']}" for n in contract["not_testable"]] or ["- none"]
    if data["notes"]:
        lines += ["", "## Notes on the data", "", *[f"- {note}" for note in data["notes"]]]
    lines += ["", f"Calibrated model: `{paths['model']}` (load it with `--model`). JSON: `{paths['json']}`. "
              f"Cost: {contract['cost']['wall_s']} s wall, {contract['cost']['free_running_env_seconds']} s of "
              "free-running replay.", ""]  # fmt: skip
    return "\n".join(lines)


def _gap_rows(gap: dict) -> list[str]:
    """Table rows of a gap's before, after and ratio per channel, with their 95 % intervals."""
    rows = []
    for channel, entry in gap.get("before", {}).items():
        after, ratio = gap["after"][channel], gap["ratio"][channel]
        rows.append(f"| {channel} | {_f(entry['nrmse'])} [{_interval(entry['interval_95'])}] | "
                    f"{_f(after['nrmse'])} [{_interval(after['interval_95'])}] | "
                    f"{_f(ratio['after_over_before'])} [{_interval(ratio['interval_95'])}] |")  # fmt: skip
    return rows


def _relative(target: Path, start: Path) -> str:
    try:
        return os.path.relpath(target, start.parent)
    except ValueError:
        return str(target)


def _f(value) -> str:
    if value is None:
        return "–"
    value = float(value)
    return f"{value:.3g}"


def _pct(value) -> str:
    return "–" if value is None else f"{float(value):.1%}"


def _interval(interval) -> str:
    if not interval:
        return "–"
    return f"{_f(interval[0])} … {_f(interval[1])}"
