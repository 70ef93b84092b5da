"""The electrical observation of each servo's heat input: the present motor current, smoothed, and how much
it rises with the winding temperature, learnt from the telemetry.

At a constant mechanical load the current rises as the servo heats: the magnets weaken, so the same torque
needs i = τ/kt(T_w) (the servo model's kt_derating; `servo.thermal.held_torque_current_per_k` is the prior,
+0.12 %/K). The public SO-101 load sweep (Minko82/xlerobot-pro-data) shows more: holding 800 g, the motor
current (Present_Current over the duty) rises by ~0.4 %/K from 33 to 58 °C, so the Joule heat the forecast
must expect grows faster than copper's R(T) alone says. Per joint, a two-state Kalman filter

    ln i = a + s·(T_w − T_ref)                      (a: the load's level, s: the sensitivity [1/K])

is fed each forecast interval's rms current against the filtered winding temperature. The level a takes a
small random walk (a load that drifts); a change of load — an innovation beyond `jump_sigmas` — is absorbed
by a alone (its variance is reset), so picking up another object is not read as a temperature effect. A joint
whose load keeps changing therefore keeps the prior for s; a steady hold that heats teaches s, and its
remaining uncertainty widens the forecast's band (`lerobot_tear.health.forecaster`).

The same filter is the forecast's estimate of the present current (`present`): exp(a + s·(T_w − T_ref)) with
its uncertainty, rather than the last interval's reading. Present_Current scatters by 2.8 counts (s.d.) of
~24 from one reading to the next (the load sweep's 800 g hold), so one reading's i² is ~23 % off; the filter
averages the readings of a steady load and follows a change of load at once (a jump).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_CURRENT_A = 0.01
"""Intervals with a smaller rms motor current (an idle servo; Present_Current's LSB is 6.5 mA) teach nothing."""


@dataclass(frozen=True)
class SensitivityNoise:
    """What the sensitivity filter assumes about the current it reads."""

    log_current_sd: float = 0.1
    """Spread of one interval's ln i: Present_Current read at 1 Hz scatters by ~±3 counts of ~20 under a held
    load (the load sweep's 800 g run), ~10 % for an interval of a few readings."""
    level_walk: float = 0.0005
    """Drift of the level a [1/√s]: ~1.5 % per 15 minutes of a load that creeps (a slipping thread, a cable).
    Ours: small enough that a 20-minute hold's rise with temperature is not absorbed as drift (at 0.002/√s,
    half of a 0.4 %/K rise is), since heating is slow and monotone, any drift is partly read as s."""
    jump_sigmas: float = 4.0
    """An innovation beyond this many standard deviations is a change of load, not of temperature."""
    level_sd: float = 1.0
    """Uncertainty of the level a when it starts or after a change of load (a factor e on the current)."""


class CurrentSensitivity:
    """The sensitivity filters of `n_joints` servos (arrays `[n_joints, ...]`, state (a, s))."""

    def __init__(self, n_joints: int, noise: SensitivityNoise = SensitivityNoise()) -> None:
        self.noise = noise
        self.mean = np.full((n_joints, 2), np.nan)
        self.cov = np.zeros((n_joints, 2, 2))
        self.reference_c = np.full(n_joints, np.nan)
        self.started = np.zeros(n_joints, dtype=bool)
        self.tracking = np.zeros(n_joints, dtype=bool)
        """Joints whose latest interval was folded in: their level is the present load's (an idle servo's, below
        `MIN_CURRENT_A`, or one not read since a gap is not)."""

    @property
    def per_k(self) -> np.ndarray:
        """[n_joints] the posterior mean of s [1/K] (NaN before a joint starts)."""
        return self.mean[:, 1]

    @property
    def per_k_sd(self) -> np.ndarray:
        """[n_joints] its standard deviation [1/K]."""
        return np.sqrt(self.cov[:, 1, 1])

    def present(self, winding_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[n_joints] the present motor current [A] at winding temperature `winding_c` [°C], exp(a + s·(T_w −
        T_ref)), and the standard deviation of its logarithm; NaN where the filter is not `tracking`."""
        x = winding_c - self.reference_c
        h = np.stack([np.ones_like(x), x], axis=-1)
        with np.errstate(invalid="ignore"):
            log_current = (h * self.mean).sum(axis=-1)
            sd = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", h, self.cov, h), 0.0))
        return np.where(self.tracking, np.exp(log_current), np.nan), np.where(self.tracking, sd, np.nan)

    def start(self, joints: np.ndarray, winding_c: np.ndarray, prior_per_k: np.ndarray, prior_sd_per_k: float) -> None:
        """Start the joints of `joints` (a mask) not started yet at the prior s ~ N(`prior_per_k`, sd²), with
        `winding_c` [n_joints] as their reference temperature."""
        fresh = joints & ~self.started
        self.reference_c[fresh] = winding_c[fresh]
        self.mean[fresh] = np.stack([np.zeros(fresh.sum()), prior_per_k[fresh]], axis=-1)
        self.cov[fresh] = np.diag([self.noise.level_sd**2, prior_sd_per_k**2])
        self.started |= fresh

    def new_level(self, joints: np.ndarray) -> None:
        """Forget the level of `joints` (a mask; after a gap the load is unknown); s is kept."""
        self.cov[joints, 0, 0] = self.noise.level_sd**2
        self.cov[joints, 0, 1] = self.cov[joints, 1, 0] = 0.0
        self.tracking[joints] = False

    def update(self, dt: float, joints: np.ndarray, winding_c: np.ndarray, current_a: np.ndarray) -> None:
        """Fold in one interval of `dt` seconds: the rms motor current [A] at the winding temperature [°C], for
        the started joints of `joints` (a mask) whose current is above `MIN_CURRENT_A`."""
        with np.errstate(invalid="ignore"):
            use = joints & self.started & np.isfinite(winding_c) & (current_a > MIN_CURRENT_A)
        self.tracking = np.where(joints, use, self.tracking)
        if not use.any():
            return
        cov = self.cov.copy()
        cov[:, 0, 0] += self.noise.level_walk**2 * dt
        x = np.where(use, winding_c - self.reference_c, 0.0)
        h = np.stack([np.ones_like(x), x], axis=-1)
        innovation = np.where(use, np.log(np.where(use, current_a, 1.0)), 0.0) - (h * self.mean).sum(axis=-1)
        variance = self.noise.log_current_sd**2
        jump = innovation**2 > self.noise.jump_sigmas**2 * (np.einsum("ni,nij,nj->n", h, cov, h) + variance)
        cov[jump, 0, 0] = self.noise.level_sd**2  # a new load: the level starts over, s keeps what it learnt
        cov[jump, 0, 1] = cov[jump, 1, 0] = 0.0
        ph = np.einsum("nij,nj->ni", cov, h)
        s = (h * ph).sum(axis=-1) + variance
        gain = ph / s[:, None]
        mean = self.mean + gain * innovation[:, None]
        cov = cov - gain[:, :, None] * ph[:, None, :]
        self.mean[use], self.cov[use] = mean[use], cov[use]
