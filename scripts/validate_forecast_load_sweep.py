"""Validate the actuator-health forecast on the public SO-101 load sweep (Minko82/xlerobot-pro-data).

    python scripts/validate_forecast_load_sweep.py                      # leave one load out; Markdown to stdout
    python scripts/validate_forecast_load_sweep.py --model=FILE.json    # forecast every run with a given model
    python scripts/validate_forecast_load_sweep.py --out=outputs/forecast_validation   # + models, plots, JSON

For each run (100, 500, 800 g on the right arm's shoulder_lift), the thermal parameters are calibrated on
the *other two* runs with the servo model's own machinery — a `ParameterVector` of C_case, R_case→ambient
and the idle current, the teacher-forced thermal replay, scipy's least_squares — and the forecast then runs
over the held-out run as it would live. Reported: the forecast made from the first 5, 10 and 15 minutes
(the last one made by then), against the crossing of `--limit_c` (65 °C, where the sweep stopped its 800 g
hold) that the run shows. With `--model`, every run is forecast with that file; its provenance says what it
was fitted on, and a run that is among the fitted data is marked "not a validation". A second table checks
the forecast's physics where the crossing time cannot: where each forecast put the temperature 5 minutes on,
against the readings then.

The replay assumes equally spaced rows, and the sweep keeps ~10 s windows a minute apart, so the
calibration replays a 1 s grid with the measured inputs interpolated across the gaps and compares at the
measured rows only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import scipy.optimize

from lerobot_tear.health.offline import JointTrace, forecast_log
from lerobot_tear.servo.calibrated import load_servo_model, save_servo_model
from lerobot_tear.servo.model import OperatingConditions, ServoModel
from lerobot_tear.servo.replay import ReplayInputs, teacher_forced
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.external import CheckedLog, read_checked_log

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "data/so101_load_sweep/so101_load_sweep_100_500_800g.csv"
DATASET = "Minko82/xlerobot-pro-data"
JOINT = "shoulder_lift"
FITTED = ("thermal_rc.c_case_j_per_k", "thermal_rc.r_case_ambient_k_per_w", "motor.idle_current_a")
FROM_MINUTES = (5, 10, 15)
TOLERANCE = 0.20
"""Acceptance of issue #10: the crossing time within ±20 %."""
PATH_LEAD_S = 300.0
"""The forecast path checked against the readings: where the case was predicted to be 5 minutes on."""
PATH_BINS_MIN = ((1, 5), (5, 10), (10, 15), (15, 20), (20, 25))
WINDOW_GAP_S = 20.0
"""The sweep keeps ~10 s windows a minute apart: rows further apart than this start a new window."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=None, help="forecast with this calibrated-model file")
    parser.add_argument("--limit_c", type=float, default=65.0)
    parser.add_argument("--out", type=Path, default=None, help="folder for the calibrated models, plots and JSON")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")  # the import's notes are in the quality report
    checked = read_checked_log(SWEEP, "so101_load_sweep", arm="right")
    episodes = sorted(checked.episode_labels)
    rows, fits = [], {}
    for held_out in episodes:
        label = checked.episode_labels[held_out]
        if args.model is None:
            train = [e for e in episodes if e != held_out]
            model, fit = calibrate(checked, train)
            fits[label] = fit
            used = f"calibrated on {', '.join(checked.episode_labels[e] for e in train)}"
            if args.out is not None:
                save_servo_model(model, args.out / f"thermal_without_{label.replace('=', '')}.json")
        else:
            model = load_servo_model(args.model)
            data = _fitted_on(model)
            used = f"{args.model.name}" + (" (fitted on this run: not a validation)" if any(label in d for d in data) else "")
        run = CheckedLog(checked.log.episode(held_out), checked.quality, checked.arm, checked.episode_labels)
        result = forecast_log(run, model, limit_c=args.limit_c, joints=[JOINT])
        (trace,) = result.traces
        rows.append((label, used, trace))
        if args.out is not None:
            from lerobot_tear.health.plot import plot_traces

            plot_traces([trace], args.out / f"forecast_{label.replace('=', '')}.png")
    print(report(rows, fits, args.limit_c))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "validation.json").write_text(json.dumps(summary(rows, fits), indent=2) + "\n")
    return 0


# --- calibration on the other runs ---------------------------------------------------------------------------


def calibrate(checked: CheckedLog, episodes: list[int]) -> tuple[ServoModel, dict]:
    """The variant's model with C_case, R_case→ambient and the idle current of `JOINT` fitted to `episodes`."""
    log = checked.log
    model = ServoModel(log.metadata.servo_variant)
    vector = ParameterVector.from_names(model, [f"{name}[{JOINT}]" for name in FITTED])
    conditions = OperatingConditions(log.metadata.supply_voltage_v, log.metadata.ambient_temperature_c)
    inputs = ReplayInputs.from_log(log)
    runs = [_uniform(inputs, e, log.metadata.supply_voltage_v) for e in episodes]
    j = JOINTS.index(JOINT)

    def residuals(z: np.ndarray) -> np.ndarray:
        vector.set_optimizer(z)
        out = []
        for grid, at, measured in runs:
            predicted = teacher_forced(grid, model, ["temperature"], conditions=conditions)["temperature"][:, j]
            out.append(predicted[at] - measured)
        return np.concatenate(out)

    low, high = vector.optimizer_bounds()
    solution = scipy.optimize.least_squares(residuals, vector.to_optimizer(vector.values()), bounds=(low, high))
    intervals = _intervals(solution, [len(measured) for _, _, measured in runs])
    labels = [checked.episode_labels[e] for e in episodes]
    vector.set_fitted(
        vector.from_optimizer(solution.x),
        vector.from_optimizer(intervals.T).T,
        data=[f"{DATASET} load sweep, right {JOINT}, {label}" for label in labels],
        method="scipy least_squares on the teacher-forced thermal replay (1 s grid), 95 % intervals from the "
        "Jacobian with the residuals' lag-1 autocorrelation",
    )
    fit = {
        "data": labels,
        "rms_c": float(np.sqrt(np.mean(solution.fun**2))),
        "parameters": {n: {"value": float(v), "interval_95": [float(a), float(b)]}
                       for n, v, (a, b) in zip(vector.names, vector.values(), vector.from_optimizer(intervals.T).T)},
    }  # fmt: skip
    return model, fit


def _uniform(inputs: ReplayInputs, episode: int, supply_v: float | None) -> tuple[ReplayInputs, np.ndarray, np.ndarray]:
    """One episode on a 1 s grid (inputs interpolated across the gaps), the grid row of each measured reading
    of `JOINT`, and those readings."""
    rows = inputs.episode == episode
    t = inputs.time_s[rows]
    grid = np.arange(t[0], t[-1] + 1.0, 1.0)

    def on_grid(values: np.ndarray) -> np.ndarray:
        values = values[rows]
        out = np.full((len(grid), values.shape[1]), np.nan)
        for k in range(values.shape[1]):
            known = np.isfinite(values[:, k])
            if known.any():
                out[:, k] = np.interp(grid, t[known], values[known, k])
        return out

    voltage = on_grid(inputs.voltage_v)
    if supply_v is not None:
        voltage = np.where(np.isfinite(voltage), voltage, supply_v)
    uniform = ReplayInputs(grid, np.full(len(grid), episode), on_grid(inputs.duty), np.nan_to_num(on_grid(inputs.velocity_rad_s)),
                           on_grid(inputs.current_a), voltage, on_grid(inputs.temperature_c))  # fmt: skip
    readings = inputs.temperature_c[rows, JOINTS.index(JOINT)]
    known = np.isfinite(readings)
    at = np.clip(np.rint(t[known] - grid[0]).astype(int), 0, len(grid) - 1)
    return uniform, at, readings[known]


def _intervals(solution, counts: list[int]) -> np.ndarray:
    """95 % intervals [len, 2] in optimiser space: (JᵀJ)⁻¹·s², widened by n/n_eff for residuals correlated
    from one reading to the next (lag-1 autocorrelation ρ: n_eff = n·(1 − ρ)/(1 + ρ))."""
    residual, jacobian = solution.fun, solution.jac
    n, p = residual.size, solution.x.size
    pairs = np.concatenate([np.stack([r[:-1], r[1:]]) for r in np.split(residual, np.cumsum(counts)[:-1])], axis=1)
    rho = float(np.clip(np.corrcoef(pairs)[0, 1], 0.0, 0.99))
    variance = residual @ residual / max(n - p, 1) * (1 + rho) / (1 - rho)
    covariance = np.linalg.pinv(jacobian.T @ jacobian) * variance
    half = 1.96 * np.sqrt(np.diag(covariance))
    return np.stack([solution.x - half, solution.x + half], axis=1)


def _fitted_on(model: ServoModel) -> list[str]:
    data = []
    for name in FITTED:
        prefix, _, parameter = name.partition(".")
        data += list(model.components()[prefix].provenance(parameter).data)
    return data


# --- the report ------------------------------------------------------------------------------------------------


def report(rows: list[tuple[str, str, JointTrace]], fits: dict, limit_c: float) -> str:
    lines = [
        f"Forecast of the right {JOINT} against {limit_c:g} °C ({DATASET} load sweep, {SWEEP.name}).",
        "",
        "| run | parameters | actual crossing | from | predicted crossing [band] | error | within ±20 % |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, used, trace in rows:
        actual = trace.actual_crossing_s - trace.start_s
        for minutes in FROM_MINUTES:
            row = trace.at(minutes * 60.0)
            if row is None:
                lines.append(f"| {label} | {used} | {_minutes(actual)} | {minutes} min | no forecast yet | | |")
                continue
            made = trace.time_s[row] - trace.start_s
            predicted = trace.predicted_crossing_s[row] - trace.start_s
            low, high = trace.crossing_low_s[row] - trace.start_s, trace.crossing_high_s[row] - trace.start_s
            verdict, error = _judge(predicted, actual)
            lines.append(
                f"| {label} | {used} | {_minutes(actual)} | {minutes} min ({made / 60:.1f}) | {_minutes(predicted)} "
                f"[{_minutes(low)}, {_minutes(high)}] | {error} | {verdict} |"
            )
    title = (f"Where each forecast put the temperature {PATH_LEAD_S / 60:g} minutes on, minus the readings then "
             "(the mean of their ~10 s windows, interpolated between windows; readings are whole °C): mean [worst]:")
    header = "| run | " + " | ".join(f"made {a}–{b} min" for a, b in PATH_BINS_MIN) + " |"
    lines += ["", title, "", header, "|---|" + "---|" * len(PATH_BINS_MIN)]
    for label, _, trace in rows:
        made, error = path_errors(trace, PATH_LEAD_S)
        cells = []
        for a, b in PATH_BINS_MIN:
            chosen = error[(made >= a * 60.0) & (made < b * 60.0)]
            cells.append(f"{chosen.mean():+.1f} K [{chosen[np.argmax(np.abs(chosen))]:+.1f}]" if chosen.size else "—")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if fits:
        lines += ["", "Calibrations (each excludes the run it is used on):", ""]
        for label, fit in fits.items():
            values = ", ".join(f"{n} = {p['value']:.4g} [{p['interval_95'][0]:.4g}, {p['interval_95'][1]:.4g}]"
                               for n, p in fit["parameters"].items())  # fmt: skip
            lines.append(f"- for {label}: fitted on {', '.join(fit['data'])} (rms {fit['rms_c']:.2f} K): {values}")
    return "\n".join(lines)


def path_errors(trace: JointTrace, lead_s: float) -> tuple[np.ndarray, np.ndarray]:
    """For the last forecast of each window of readings: when it was made [s into the run] and where it put the
    case `lead_s` on, minus the readings then (window means, linearly between windows; only within the run)."""
    column = trace.lead_s.index(lead_s)
    t = trace.time_s - trace.start_s
    windows = np.split(np.arange(len(t)), np.flatnonzero(np.diff(t) > WINDOW_GAP_S) + 1)
    centres = np.array([t[w].mean() for w in windows])
    means = np.array([np.nanmean(trace.temperature_c[w]) for w in windows])
    made, error = [], []
    for window in windows:
        last = window[-1]
        if trace.status[last] != 0 or t[last] + lead_s > centres[-1]:
            continue
        made.append(t[last])
        error.append(trace.lead_c[last, column] - np.interp(t[last] + lead_s, centres, means))
    return np.array(made), np.array(error)


def _judge(predicted: float, actual: float) -> tuple[str, str]:
    if math.isinf(actual):
        return ("yes (not reached)" if math.isinf(predicted) else "no (predicts a crossing)"), ""
    if math.isinf(predicted):
        return "no (predicts none)", ""
    error = (predicted - actual) / actual
    return ("yes" if abs(error) <= TOLERANCE else "no"), f"{error:+.0%}"


def _minutes(seconds: float) -> str:
    return "not reached" if math.isinf(seconds) else f"{seconds / 60:.1f} min"


def summary(rows, fits) -> dict:
    out = {"fits": fits, "runs": {}}
    for label, used, trace in rows:
        entries = []
        for minutes in FROM_MINUTES:
            row = trace.at(minutes * 60.0)
            if row is not None:
                entries.append({
                    "from_min": minutes,
                    "predicted_crossing_min": _finite((trace.predicted_crossing_s[row] - trace.start_s) / 60),
                    "band_min": [_finite((trace.crossing_low_s[row] - trace.start_s) / 60),
                                 _finite((trace.crossing_high_s[row] - trace.start_s) / 60)],
                    "steady_c": float(trace.steady_c[row]),
                })  # fmt: skip
        out["runs"][label] = {"parameters": used, "actual_crossing_min": _finite((trace.actual_crossing_s - trace.start_s) / 60),
                              "forecasts": entries}  # fmt: skip
    return out


def _finite(value: float) -> float | None:
    return None if math.isinf(value) else float(value)


if __name__ == "__main__":
    sys.exit(main())
