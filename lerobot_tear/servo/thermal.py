"""The servo's thermal network: winding node → case node → ambient, one implementation for every use.

    C_w·dT_w/dt = P_winding − (T_w − T_c)/R_wc                       (thermal_coupling)
    C_c·dT_c/dt = (T_w − T_c)/R_wc + P_case − (T_c − T_amb)/R_ca     (thermal_rc)

With thermal_coupling off the winding is lumped into the case (T_w = T_c, both heat sources on the case);
with thermal_rc off the case holds its temperature. The network is linear in its state given the heat, so

- the physics step (2 ms, far below the ~15 s winding and ~30 min case time constants) takes an explicit
  Euler step (`euler_step`);
- replay over a log uses the exact zero-order-hold discretisation (`discretize`) run as a linear filter;
- the forecast uses the closed-form steady state (`steady_state`) and response (`case_response`: a sum of
  two exponentials, which gives `time_to_case_temperature` by bisection).

Every parameter may be one value or one per servo (arrays broadcast).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.signal

from lerobot_tear.servo.kernel import thermal_euler_flat

if TYPE_CHECKING:
    from lerobot_tear.servo.model import ServoModel

type Array = float | np.ndarray

CROSSING_TOLERANCE_S = 1e-6
CROSSING_ITERATIONS = 60
"""At most this many safeguarded Newton steps for a limit crossing (they converge in a handful; bisection
alone, the fallback, needs ~36 to resolve a day to a microsecond)."""


@dataclass(frozen=True)
class Heat:
    """Heat flows [W] into the two nodes."""

    winding_w: np.ndarray
    case_w: np.ndarray


@dataclass(frozen=True)
class ThermalNetwork:
    """Capacities [J/K] and resistances [K/W]; None means that element is absent (see the module docstring)."""

    c_winding_j_per_k: Array | None = None
    r_winding_case_k_per_w: Array | None = None
    c_case_j_per_k: Array | None = None
    r_case_ambient_k_per_w: Array | None = None

    def with_case(self, c_j_per_k: Array, r_k_per_w: Array) -> ThermalNetwork:
        return replace(self, c_case_j_per_k=c_j_per_k, r_case_ambient_k_per_w=r_k_per_w)

    def with_winding(self, c_j_per_k: Array, r_k_per_w: Array) -> ThermalNetwork:
        return replace(self, c_winding_j_per_k=c_j_per_k, r_winding_case_k_per_w=r_k_per_w)

    @property
    def coupled(self) -> bool:
        """The winding is a node of its own."""
        return self.c_winding_j_per_k is not None

    @property
    def cooled(self) -> bool:
        """The case exchanges heat with the room (otherwise it holds its temperature)."""
        return self.c_case_j_per_k is not None

    # --- the physics step -------------------------------------------------------------------------------------
    def euler_step(
        self, t_winding_c: Array, t_case_c: Array, heat: Heat, ambient_c: Array, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Winding and case temperatures [°C] after `dt` seconds with the given heat inputs (arrays broadcast;
        the formula is `lerobot_tear.servo.kernel.thermal_euler`, which the compiled servo step calls too)."""
        absent = 1.0  # an element the network lacks: its value is never used
        values = np.broadcast_arrays(
            t_winding_c, t_case_c, heat.winding_w, heat.case_w, ambient_c,
            *(absent if v is None else v for v in (self.c_winding_j_per_k, self.r_winding_case_k_per_w,
                                                   self.c_case_j_per_k, self.r_case_ambient_k_per_w)),
        )  # fmt: skip
        shape = values[0].shape
        flat = [np.ascontiguousarray(v, dtype=float).reshape(-1) for v in values]
        winding, case = thermal_euler_flat(*flat[:5], float(dt), self.coupled, self.cooled, *flat[5:])
        return winding.reshape(shape), case.reshape(shape)

    # --- linear algebra -----------------------------------------------------------------------------------------
    def matrices(self, n_servos: int, winding_heat_per_k: Array = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time A [n, 2, 2] and B [n, 2, 3] of d[T_w, T_c]/dt = A·x + B·[P_w, P_c, T_amb].

        `winding_heat_per_k` [W/K] folds a winding heat that rises linearly with T_w (copper's R(T) at a fixed
        current) into A.
        """
        n = n_servos
        A, B = np.zeros((n, 2, 2)), np.zeros((n, 2, 3))
        g = np.broadcast_to(winding_heat_per_k, (n,))
        if self.cooled:
            cc = np.broadcast_to(self.c_case_j_per_k, (n,))
            rca = np.broadcast_to(self.r_case_ambient_k_per_w, (n,))
        if self.coupled:
            cw = np.broadcast_to(self.c_winding_j_per_k, (n,))
            rwc = np.broadcast_to(self.r_winding_case_k_per_w, (n,))
            A[:, 0, 0], A[:, 0, 1] = -1.0 / (cw * rwc) + g / cw, 1.0 / (cw * rwc)
            B[:, 0, 0] = 1.0 / cw
            if self.cooled:
                A[:, 1, 0], A[:, 1, 1] = 1.0 / (cc * rwc), -1.0 / (cc * rwc) - 1.0 / (cc * rca)
                B[:, 1, 1], B[:, 1, 2] = 1.0 / cc, 1.0 / (cc * rca)
        elif self.cooled:  # lumped: both rows move together, so T_w = T_c is kept
            A[:, :, 1] = (-1.0 / (cc * rca) + g / cc)[:, None]
            B[:, :, 0], B[:, :, 1], B[:, :, 2] = (1.0 / cc)[:, None], (1.0 / cc)[:, None], (1.0 / (cc * rca))[:, None]
        return A, B

    def discretize(self, dt: float, n_servos: int, winding_heat_per_k: Array = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation over `dt`: x[k+1] = Ad·x[k] + Bd·u[k] (van Loan's expm)."""
        A, B = self.matrices(n_servos, winding_heat_per_k)
        block = np.zeros((n_servos, 5, 5))
        block[:, :2, :2], block[:, :2, 2:] = A * dt, B * dt
        exp = expm(block)
        return exp[:, :2, :2], exp[:, :2, 2:]

    def simulate(self, initial: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
        """States [T, n, 2] at each of T instants `dt` apart, from `initial` [n, 2] at the first, with inputs
        [T, n, 3] (P_w, P_c, T_amb) held over each interval. Runs each mode as a first-order linear filter."""
        steps, n = inputs.shape[:2]
        Ad, Bd = self.discretize(dt, n)
        poles, vectors = np.linalg.eig(Ad)  # the two modes of each servo's network (real for an RC network)
        poles, vectors = poles.real, vectors.real
        inverse = np.linalg.inv(vectors)
        to_modes = inverse @ Bd  # [n, 2, 3]
        start = np.einsum("sji,si->sj", inverse, initial)
        columns = np.ascontiguousarray(inputs.transpose(1, 2, 0))  # [n, 3, T]: each input a contiguous series
        states = np.empty((n, 2, steps))
        driven = np.empty(steps)
        for s in range(n):
            modes = np.empty((2, steps))
            for m in range(2):  # z[k+1] = pole·z[k] + forcing[k], z[0] = start: one first-order filter
                driven[0] = start[s, m]
                driven[1:] = to_modes[s, m] @ columns[s, :, :-1]
                modes[m] = scipy.signal.lfilter([1.0], [1.0, -poles[s, m]], driven)
            states[s] = vectors[s] @ modes
        return states.transpose(2, 0, 1)

    def steady_state(self, heat: Heat, ambient_c: Array, winding_heat_per_k: Array = 0.0) -> tuple[Array, Array]:
        """Winding and case temperatures [°C] the network settles at under constant heat (inf when the case
        holds its temperature, or runs away; `winding_heat_per_k` as in `matrices`, e.g. i²·R25·α for copper)."""
        if not self.cooled:
            return np.inf, np.inf
        rca = self.r_case_ambient_k_per_w
        rwc = self.r_winding_case_k_per_w if self.coupled else 0.0
        # P_w = p + g·T_w with T_w = T_c + P_w·R_wc and T_c = T_amb + (P_w + P_c)·R_ca
        p_w = (heat.winding_w + winding_heat_per_k * (ambient_c + heat.case_w * rca)) / (
            1.0 - winding_heat_per_k * (rwc + rca)
        )
        case = ambient_c + (p_w + heat.case_w) * rca
        runaway = 1.0 - winding_heat_per_k * (rwc + rca) <= 0.0  # copper's feedback outgrows the cooling
        return np.where(runaway, np.inf, case + p_w * rwc), np.where(runaway, np.inf, case)

    def case_response(
        self,
        t_winding_c: Array,
        t_case_c: Array,
        heat: Heat,
        ambient_c: Array,
        *,
        winding_heat_per_k: Array = 0.0,
    ) -> CaseResponse:
        """The case temperature under constant heat from a start state, per servo, in closed form.

        The network is linear with two nodes, so T_c(t) = T_final + a1·e^(λ1·t) + a2·e^(λ2·t), with λ the
        eigenvalues of A (real for an RC network: A is similar to a symmetric matrix) and T_final the
        equilibrium (the steady state; an unstable one when copper's feedback exceeds the cooling, λ > 0).
        Lumped, one mode is left; uncooled, the case holds its temperature.
        """
        t_case = np.atleast_1d(np.asarray(t_case_c, dtype=float))
        n = t_case.shape[0]
        t_winding = np.broadcast_to(np.asarray(t_winding_c, dtype=float), (n,))
        zero = np.zeros(n)
        if not self.cooled:
            return CaseResponse(t_case.copy(), np.zeros((n, 2)), np.zeros((n, 2)))
        A, B = self.matrices(n, winding_heat_per_k)
        u = np.stack(np.broadcast_arrays(heat.winding_w, heat.case_w, ambient_c, zero)[:3], axis=-1)
        drive = np.einsum("sij,sj->si", B, np.broadcast_to(u, (n, 3)))  # B·u [n, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            if not self.coupled:  # one node: T' = a·T + β
                rate = A[:, 1, 1]
                final = -drive[:, 1] / rate
                amplitudes = np.stack([zero, t_case - final], axis=-1)
                return CaseResponse(final, amplitudes, np.stack([zero, rate], axis=-1))
            a, b, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
            determinant = a * d - b * c
            root = np.sqrt(np.maximum((a - d) ** 2 + 4.0 * b * c, 0.0))  # > 0: b, c > 0 in an RC network
            fast, slow = 0.5 * (a + d - root), 0.5 * (a + d + root)
            final_w = -(d * drive[:, 0] - b * drive[:, 1]) / determinant
            final_c = -(-c * drive[:, 0] + a * drive[:, 1]) / determinant
            offset_w, offset_c = t_winding - final_w, t_case - final_c
            slope = c * offset_w + d * offset_c  # d(T_c)/dt at the start
            amplitudes = np.stack([(slope - slow * offset_c) / (fast - slow), (fast * offset_c - slope) / (fast - slow)], axis=-1)
        return CaseResponse(final_c, amplitudes, np.stack([fast, slow], axis=-1))

    def time_to_case_temperature(
        self,
        t_winding_c: np.ndarray,
        t_case_c: np.ndarray,
        heat: Heat,
        ambient_c: Array,
        limit_c: Array,
        *,
        winding_heat_per_k: Array = 0.0,
        horizon_s: float = 24 * 3600.0,
    ) -> np.ndarray:
        """Seconds until the case reaches `limit_c` under constant heat, per servo (inf: not within
        `horizon_s`; 0: already there), from the closed-form response (`case_response`)."""
        response = self.case_response(t_winding_c, t_case_c, heat, ambient_c, winding_heat_per_k=winding_heat_per_k)
        return response.first_time_at(limit_c, horizon_s)


@dataclass(frozen=True)
class CaseResponse:
    """T_c(t) = final_c + Σ_m amplitudes[:, m]·exp(rates[:, m]·t) per servo, t ≥ 0 seconds from the start."""

    final_c: np.ndarray
    amplitudes: np.ndarray
    rates: np.ndarray

    def at(self, times_s: np.ndarray) -> np.ndarray:
        """Case temperatures at `times_s`: one series for every servo [k] → [n, k], or one per servo [n, k]."""
        return self.final_c[:, None] + self._modes(times_s).sum(axis=-1)

    def rate_at(self, times_s: np.ndarray) -> np.ndarray:
        """dT_c/dt [K/s] at `times_s` (shaped as in `at`)."""
        return (self._modes(times_s) * self.rates[:, None, :]).sum(axis=-1)

    def _modes(self, times_s: np.ndarray) -> np.ndarray:
        t = np.asarray(times_s, dtype=float)[..., None]
        with np.errstate(over="ignore", invalid="ignore"):
            modes = self.amplitudes[:, None, :] * np.exp(self.rates[:, None, :] * t)
        return np.where(self.amplitudes[:, None, :] == 0.0, 0.0, modes)

    def first_time_at(self, limit_c: Array, horizon_s: float) -> np.ndarray:
        """Seconds until the case first reaches `limit_c` (0: already there; inf: not within `horizon_s`;
        NaN: the state is not known).

        A sum of two exponentials has at most one extremum, so the response is monotone before and after
        it: the first segment that ends at or above the limit holds exactly one crossing, found by Newton's
        method kept inside the bracket (bisection where a Newton step would leave it).
        """
        n = self.final_c.shape[0]
        limit = np.broadcast_to(np.asarray(limit_c, dtype=float), (n,))
        (a1, a2), (r1, r2) = self.amplitudes.T, self.rates.T
        with np.errstate(divide="ignore", invalid="ignore"):
            turn = np.log(-(a2 * r2) / (a1 * r1)) / (r1 - r2)  # where dT/dt = 0
        turns = np.isfinite(turn) & (turn > 0.0) & (turn < horizon_s)
        end_first = np.where(turns, turn, horizon_s)

        def excess(t: np.ndarray) -> np.ndarray:
            return self.at(t[:, None])[:, 0] - limit

        start = excess(np.zeros(n))
        first = excess(end_first) >= 0.0
        second = ~first & turns & (excess(np.full(n, float(horizon_s))) >= 0.0)
        low = np.where(second, end_first, 0.0)
        high = np.where(first, end_first, horizon_s)
        searching = first | second
        with np.errstate(divide="ignore", invalid="ignore"):  # start from the slow mode alone: close once the fast one has decayed
            guess = np.log((limit - self.final_c) / a2) / r2
        t = np.where((guess > low) & (guess < high), guess, 0.5 * (low + high))
        for _ in range(CROSSING_ITERATIONS):
            value = excess(t)
            over = value >= 0.0
            high, low = np.where(over, t, high), np.where(over, low, t)
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = t - value / self.rate_at(t[:, None])[:, 0]
            inside = (newton > low) & (newton < high)
            step = np.where(inside, newton, 0.5 * (low + high))
            done = np.abs(step - t) <= CROSSING_TOLERANCE_S
            t = step
            if done[searching].all():
                break
        seconds = np.where(searching, t, np.inf)
        return np.where(np.isnan(start) | np.isnan(self.final_c), np.nan, np.where(start >= 0.0, 0.0, seconds))


def expm(matrices: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack of small matrices [..., k, k]: scaling and squaring of a 16-term Taylor
    series (exact to rounding for the network's few-by-few blocks; scipy's expm costs ~10 ms per call here)."""
    norm = float(np.abs(matrices).sum(axis=-1).max()) if matrices.size else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    scaled = matrices / 2.0**squarings
    identity = np.broadcast_to(np.eye(matrices.shape[-1]), matrices.shape)
    result, term = identity.copy(), identity.copy()
    for k in range(1, 17):
        term = term @ scaled / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def idle_temperature(ambient_c: Array, idle_heat_w: Array, network: ThermalNetwork) -> Array:
    """Steady case temperature [°C] of a servo that only powers its electronics."""
    if not network.cooled:
        return ambient_c
    return ambient_c + idle_heat_w * network.r_case_ambient_k_per_w


@dataclass(frozen=True)
class Forecast:
    """Where each servo's temperatures head at a constant load, and when the case reaches a limit."""

    steady_case_c: np.ndarray
    steady_winding_c: np.ndarray
    seconds_to_limit: np.ndarray
    """inf: the steady state stays below the limit (or is not reached within the horizon); 0: already there."""
    case_path_c: np.ndarray | None = None
    """[n, len(path_s)] case temperature at the times asked for (`forecast(path_s=...)`), else None."""


STEADY_ITERATIONS = 12
"""Chord steps towards the steady state of a heat that grows with temperature (each step's error shrinks by
the heat curve's relative curvature over the rise: a few per cent, so a dozen reach a millikelvin)."""


def forecast(
    model: ServoModel,
    *,
    motor_current_a: Array,
    voltage_v: Array,
    case_c: Array,
    ambient_c: Array,
    limit_c: Array,
    winding_c: Array | None = None,
    current_per_k: Array = 0.0,
    horizon_s: float = 24 * 3600.0,
    path_s: np.ndarray | None = None,
) -> Forecast:
    """One call for the actuator-health forecast, vectorised over servos: the model's own network, its
    resistance hooks (copper's R(T), taken affine in T_w — exact for copper_tempco) and the board's idle heat
    V·I_idle, for the Joule heat P(T_w) = i(T_w)²·R(T_w) of a constant mechanical load.

    The motor current at that load may rise with the winding temperature, i(T_w) = i·(1 + s·(T_w − T_w,now))
    with `current_per_k` s [1/K] (a held torque needs more current as the magnets weaken:
    `held_torque_current_per_k`). P(T_w) then grows faster than linearly, so:

    - the steady state solves T = T_amb + R_th·P(T) exactly, by chords of P anchored at the present winding
      temperature (each chord's equilibrium is the next point; they converge monotonically);
    - the response integrates the network in closed form with P replaced by its chord from now to where it
      matters — the steady state, or the winding's temperature when the case is at the limit — so the heat is
      exact at both ends and the crossing time, for a convex P, at most slightly early.

    The winding starts at the case temperature unless given (it leads by P·R_wc under load). `path_s`: seconds
    from now at which to also return the case temperature (`Forecast.case_path_c`)."""
    current = np.atleast_1d(np.asarray(motor_current_a, dtype=float))
    case = np.broadcast_to(np.asarray(case_c, dtype=float), current.shape)
    start = case if winding_c is None else np.broadcast_to(np.asarray(winding_c, dtype=float), current.shape)
    r0, _ = model.motor_constants(np.zeros(current.shape))
    r1, _ = model.motor_constants(np.ones(current.shape))
    joule = _JouleHeat(current, np.asarray(current_per_k, dtype=float), start, np.asarray(r0), np.asarray(r1) - np.asarray(r0))
    idle_w = np.broadcast_to(np.asarray(voltage_v, dtype=float) * model.motor.idle_current_a, current.shape)
    network = model.thermal_network()
    steady_winding, steady_case = joule.steady_state(start, idle_w, ambient_c, network)
    for _ in range(STEADY_ITERATIONS if np.any(joule.current_per_k) else 0):  # else P is affine: exact at once
        target = np.where(np.isfinite(steady_winding), steady_winding, start)
        steady_winding, steady_case = joule.steady_state(target, idle_w, ambient_c, network)
    with np.errstate(invalid="ignore"):
        crosses = steady_case >= np.asarray(limit_c, dtype=float)
    target = np.where(crosses | ~np.isfinite(steady_winding), joule.winding_at_case(limit_c, network), steady_winding)
    heat, per_k = joule.chord(target, idle_w)
    response = network.case_response(start, case, heat, ambient_c, winding_heat_per_k=per_k)
    return Forecast(
        np.broadcast_to(steady_case, current.shape),
        np.broadcast_to(steady_winding, current.shape),
        response.first_time_at(limit_c, horizon_s),
        None if path_s is None else response.at(np.asarray(path_s, dtype=float)),
    )


@dataclass(frozen=True)
class _JouleHeat:
    """P(T_w) = i²·(1 + s·(T_w − T_now))²·(r0 + r_per_k·T_w): a constant mechanical load's Joule heat [W]."""

    current_a: np.ndarray
    current_per_k: np.ndarray
    now_c: np.ndarray
    r0_ohm: np.ndarray
    r_per_k_ohm: np.ndarray

    def at(self, winding_c: np.ndarray) -> np.ndarray:
        current = self.current_a * np.maximum(1.0 + self.current_per_k * (winding_c - self.now_c), 0.0)
        return current**2 * (self.r0_ohm + self.r_per_k_ohm * winding_c)

    def chord(self, target_c: np.ndarray, idle_w: np.ndarray) -> tuple[Heat, np.ndarray]:
        """The network's heat input and its slope [W/K] on T_w along the chord of P from now to `target_c`
        (the tangent where they coincide)."""
        span = target_c - self.now_c
        tangent = self.current_a**2 * (2.0 * self.current_per_k * self.r0_ohm + self.r_per_k_ohm * (1.0 + 2.0 * self.current_per_k * self.now_c))
        with np.errstate(divide="ignore", invalid="ignore"):
            secant = (self.at(target_c) - self.at(self.now_c)) / span
        slope = np.where(np.abs(span) > 1e-9, secant, tangent)
        return Heat(self.at(self.now_c) - slope * self.now_c, idle_w), slope

    def steady_state(self, target_c: np.ndarray, idle_w: np.ndarray, ambient_c: Array, network: ThermalNetwork) -> tuple[Array, Array]:
        """The network's equilibrium (winding, case) [°C] with P along its chord from now to `target_c`."""
        heat, per_k = self.chord(target_c, idle_w)
        return network.steady_state(heat, ambient_c, per_k)

    def winding_at_case(self, case_c: Array, network: ThermalNetwork) -> np.ndarray:
        """The winding temperature with the case at `case_c` once the fast winding node has settled: it leads
        by the heat it passes on, T_w = T_c + P(T_w)·R_wc (fixed-point steps; P·R_wc changes little)."""
        case = np.broadcast_to(np.asarray(case_c, dtype=float), self.current_a.shape)
        if not network.coupled:
            return case.copy()
        winding = case
        for _ in range(4):
            winding = case + self.at(winding) * network.r_winding_case_k_per_w
        return winding


def held_torque_current_per_k(model: ServoModel, winding_c: Array) -> np.ndarray:
    """Relative rise per kelvin [1/K] of the current that holds a constant torque at winding temperature(s)
    `winding_c`: i = τ/kt(T_w), with kt through the model's torque-constant hooks (kt_derating)."""
    winding = np.asarray(winding_c, dtype=float)
    _, kt = model.motor_constants(winding)
    _, kt_warmer = model.motor_constants(winding + 1.0)
    return np.broadcast_to(np.asarray(kt, dtype=float) / np.asarray(kt_warmer, dtype=float) - 1.0, winding.shape).copy()
