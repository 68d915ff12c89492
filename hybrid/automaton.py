r"""The hybrid automaton :math:`\mathcal H = \langle \mathcal Q, \Theta, \Pi, \mathcal T\rangle` of Section IV.

Hybrid state :math:`q = (S_k, S_o, \Delta)`: the environment's global state :math:`S_k`
(opaque to this package), the vehicle state :math:`S_o` (:class:`~hybrid.vehicle.VehicleState`)
and the flag :math:`\Delta \in \{+, \neg\}`. :class:`HybridState` also carries what an
execution needs: the controller mode (tracking the plan or safety mode), the current plan,
the safety manoeuvre and three clocks (steps since the last env, pl and rpl transition).

Discrete transitions (:func:`transition_table`; guards and resets are data):

``env``
    guard :math:`t_{env} = \tau_{env}`; reset :math:`S_k \leftarrow \mathbf{En}(S_k)`, then
    :math:`S_k \leftarrow \mathbf{AE}(S_k, S_o)`; while tracking, the feasibility check sets
    :math:`\Delta`; :math:`t_{env} \leftarrow 0`; :math:`S_o` unchanged.
``rpl``
    guard :math:`\Delta = +` while tracking; reset: safety mode
    :math:`\xi_{safe} = \mathbf{SM}(S_k, S_o)` for :math:`\tau_{safe} \ge \tau_{env}`.
``pl``
    guard :math:`t_{pl} = \tau_{pl} = n\,\tau_{env}` and :math:`\Delta = \neg` while tracking,
    or :math:`t_{safe} = \tau_{safe}` in safety mode (the pl that follows rpl); reset: a new
    plan from the planner, :math:`\Delta` from the feasibility check of the new plan,
    :math:`t_{pl} \leftarrow 0`, back to tracking.

At one instant enabled transitions fire in table order (env, rpl, pl after safety mode,
periodic pl) until none is enabled, each separated by a zero-duration trajectory. Between
transitions the vehicle flows (eq. (7)) under the LQR tracker of :mod:`hybrid.simulate`:
along the plan's reference at constant speed (Example 1: :math:`X = X_0 + v t`) or along the
plan's speed profile (Example 2), or along
the safety manoeuvre while braking. All times are whole numbers of the integration step
``dt_s``, so clocks are exact integers. :meth:`HybridAutomaton.simulate` returns a closed
execution fragment (Definition 1): :math:`\xi_0 \ell_1 \xi_1 \ldots \xi_n`, each transition
with its time, label, cause, pre- and post-state.

Interface for the consumer (the end-to-end pipeline plugs in plain callables):

``planner(env_state, vehicle) -> waypoints | (waypoints, reference) | (waypoints, reference, profile)``
    :math:`pl(S_k)`: array (N, 2) of waypoints :math:`(x_m, y_m)` covering the plan horizon,
    ``x`` strictly increasing (e.g. the centres of the planned grid cells). Waypoints alone
    are turned into a smooth reference by :func:`~hybrid.reference.reference_from_waypoints`;
    a planner whose plan already is a followable :class:`~hybrid.reference.LateralReference`
    returns it with the waypoints, and the vehicle tracks exactly that. A plan that changes
    speed adds its :class:`~hybrid.simulate.LongitudinalProfile` (Example 2), which the flow
    follows while the LQR tracks the reference.
``feasibility(env_state, vehicle, plan) -> bool | FeasibilityVerdict``
    The FCU: ``True`` / ``FeasibilityVerdict(True)`` means :math:`\Delta = \neg`. Called at
    every env transition while tracking and for every new plan (our reading of "the FCU
    monitors the environment": the environment only changes at env transitions). A
    set-based FCU computes :func:`~hybrid.tube.reach_tube` from ``plan.reference``.
``environment_update(env_state, time_s) -> env_state``
    :math:`\mathbf{En}`; default: identity.
``agent_update(env_state, vehicle) -> env_state``
    :math:`\mathbf{AE}` (e.g. re-centre the local MDP on the ego); default: identity.
``safety_mode(env_state, vehicle) -> SafetyManoeuvre``
    :math:`\mathbf{SM}`; default :class:`~hybrid.safety.HoldLaneAndBrake`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from hybrid._checks import positive, steps_of
from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.reference import LateralReference, check_accel_fraction, reference_from_waypoints
from hybrid.safety import HoldLaneAndBrake, SafetyManoeuvre, SafetyMode
from hybrid.simulate import LongitudinalProfile, TrackingTrajectory, simulate_tracking
from hybrid.vehicle import VehicleState

__all__ = [
    "Delta", "Label", "Mode", "Clock", "AutomatonTiming", "Plan", "FeasibilityVerdict", "HybridState",
    "Guard", "Reset", "Transition", "transition_table", "Event", "TrajectoryPiece", "ExecutionFragment",
    "HybridAutomaton",
]


class Delta(Enum):
    """Feasibility flag :math:`\\Delta`: ``PLUS`` (+) the plan is infeasible, ``NOT`` (¬) it is feasible."""

    PLUS = "+"
    NOT = "not"


class Label(Enum):
    """Transition labels :math:`\\mathcal D_{Tr} = \\{env, pl, rpl\\}`."""

    ENV = "env"
    PL = "pl"
    RPL = "rpl"


class Mode(Enum):
    """Which controller drives the vehicle: the plan's tracker or the safety mode."""

    TRACK = "track"
    SAFE = "safe"


class Clock(Enum):
    """The automaton's clocks: steps since the last env, pl and rpl transition."""

    ENV = 0
    PL = 1
    SAFE = 2


@dataclass(frozen=True, slots=True)
class AutomatonTiming:
    """Periods of the automaton; all are whole multiples of the integration step.

    Parameters
    ----------
    tau_env_s : float
        :math:`\\tau_{env}` [s] (Example 1: 0.2), a multiple of ``dt_s``.
    tau_pl_s : float
        :math:`\\tau_{pl} = n\\,\\tau_{env}` [s] (Example 1: n = 39, 7.8 s).
    tau_safe_s : float
        :math:`\\tau_{safe} \\ge \\tau_{env}` [s], a multiple of ``dt_s``.
    dt_s : float
        Integration step [s] of the flow.
    """

    tau_env_s: float = 0.2
    tau_pl_s: float = 7.8
    tau_safe_s: float = 1.0
    dt_s: float = 0.01
    env_steps: int = field(init=False)
    pl_steps: int = field(init=False)
    safe_steps: int = field(init=False)

    def __post_init__(self) -> None:
        dt = positive("dt_s", self.dt_s)
        env = steps_of("tau_env_s", self.tau_env_s, dt)
        n = steps_of("tau_pl_s", self.tau_pl_s, env * dt)
        safe = positive("tau_safe_s", self.tau_safe_s)
        if safe < env * dt * (1.0 - 1e-12):
            raise HybridConfigError("tau_safe_s", self.tau_safe_s, f">= tau_env_s = {self.tau_env_s}")
        object.__setattr__(self, "env_steps", env)
        object.__setattr__(self, "pl_steps", n * env)
        object.__setattr__(self, "safe_steps", steps_of("tau_safe_s", safe, dt))

    @property
    def n(self) -> int:
        """:math:`n = \\tau_{pl} / \\tau_{env}`."""
        return self.pl_steps // self.env_steps


@dataclass(frozen=True, slots=True)
class Plan:
    """A plan: the planner's waypoints, the reference built from them, and when it was made.

    Parameters
    ----------
    waypoints_m : ndarray, shape (N, 2)
        The planner's waypoints :math:`(x, y)` [m].
    reference : LateralReference
        :math:`Y_p(x)` built from them (:func:`~hybrid.reference.reference_from_waypoints`).
    created_s : float
        Time [s] of the pl transition (0 for the initial plan).
    longitudinal : LongitudinalProfile or None
        The plan's speed profile on the absolute clock, which the flow follows while the LQR
        tracks ``reference``; ``None``: constant speed (Example 1).
    """

    waypoints_m: np.ndarray
    reference: LateralReference
    created_s: float
    longitudinal: LongitudinalProfile | None = None


@dataclass(frozen=True, slots=True)
class FeasibilityVerdict:
    """The feasibility check's answer.

    Parameters
    ----------
    feasible : bool
        ``True``: :math:`\\Delta = \\neg`; ``False``: :math:`\\Delta = +`.
    reason : str
        Why (e.g. the first colliding cell and time); becomes part of the transitions' causes.
    """

    feasible: bool
    reason: str = ""


@dataclass(frozen=True, slots=True)
class HybridState:
    """Hybrid state :math:`q = (S_k, S_o, \\Delta)` with the execution's bookkeeping.

    Parameters
    ----------
    env : Any
        :math:`q.S_k`, the environment's global state (opaque).
    vehicle : VehicleState
        :math:`q.S_o`.
    delta : Delta
        :math:`q.\\Delta`.
    mode : Mode
        Tracking the plan or in safety mode.
    plan : Plan
        The plan being tracked (or last tracked).
    safety : SafetyManoeuvre or None
        The active safety manoeuvre (in safety mode).
    clocks : tuple of 3 int
        Steps since the last env, pl and rpl transition (:class:`Clock` indexes it).
    step : int
        Time in integration steps.
    verdict : str
        The last feasibility check's answer (the cause of :math:`\\Delta`).
    """

    env: Any
    vehicle: VehicleState
    delta: Delta
    mode: Mode
    plan: Plan
    safety: SafetyManoeuvre | None
    clocks: tuple[int, int, int]
    step: int
    verdict: str = ""

    def clock(self, which: Clock) -> int:
        """Value of one clock [steps]."""
        return self.clocks[which.value]

    def with_clocks_zeroed(self, which: tuple[Clock, ...]) -> tuple[int, int, int]:
        """The clocks with ``which`` reset to 0."""
        zeroed = {w.value for w in which}
        env, pl, safe = (0 if c.value in zeroed else v for c, v in zip(Clock, self.clocks, strict=True))
        return env, pl, safe


@dataclass(frozen=True, slots=True)
class Guard:
    """A guard as data: a clock reaching its period, a flag value, a mode; all given parts must hold."""

    clock: Clock | None = None
    period_steps: int | None = None
    delta: Delta | None = None
    mode: Mode | None = None

    def __post_init__(self) -> None:
        if (self.clock is None) != (self.period_steps is None):
            raise HybridConfigError("Guard", f"clock = {self.clock}, period_steps = {self.period_steps}",
                                    "a clock together with its period, or neither")

    def holds(self, q: HybridState) -> bool:
        """Whether the guard is satisfied at ``q``."""
        return (
            (self.clock is None or self.period_steps is None or q.clock(self.clock) >= self.period_steps)
            and (self.delta is None or q.delta is self.delta)
            and (self.mode is None or q.mode is self.mode)
        )

    def steps_until(self, q: HybridState) -> int | None:
        """Steps of flow until the clock part is satisfied (``None``: flow never enables it)."""
        if self.clock is None or self.period_steps is None or (self.delta is not None and q.delta is not self.delta):
            return None
        if self.mode is not None and q.mode is not self.mode:
            return None
        return max(self.period_steps - q.clock(self.clock), 0)

    def describe(self, dt_s: float) -> str:
        """The guard as text, e.g. ``t_env = 0.2 s and Delta = not``."""
        parts = []
        if self.clock is not None and self.period_steps is not None:
            parts.append(f"t_{self.clock.name.lower()} = {self.period_steps * dt_s:g} s")
        if self.delta is not None:
            parts.append(f"Delta = {self.delta.value}")
        if self.mode is not None:
            parts.append(f"mode = {self.mode.value}")
        return " and ".join(parts)


@dataclass(frozen=True, slots=True)
class Reset:
    """A reset as data: which updates a transition applies, in this order.

    ``environment``: :math:`S_k \\leftarrow \\mathbf{AE}(\\mathbf{En}(S_k), S_o)`, then (while
    tracking) :math:`\\Delta` from the feasibility check; ``safety``: enter safety mode with
    :math:`\\mathbf{SM}(S_k, S_o)`; ``replan``: new plan, :math:`\\Delta` from its feasibility
    check, back to tracking; ``zero_clocks``: clocks set to 0.
    """

    environment: bool = False
    safety: bool = False
    replan: bool = False
    zero_clocks: tuple[Clock, ...] = ()


@dataclass(frozen=True, slots=True)
class Transition:
    """One row of the transition table: label, guard, reset and a name for the record."""

    label: Label
    guard: Guard
    reset: Reset
    name: str


def transition_table(timing: AutomatonTiming) -> tuple[Transition, ...]:
    """The env / rpl / pl transitions of Section IV for ``timing``, in firing priority order."""
    return (
        Transition(Label.ENV, Guard(Clock.ENV, timing.env_steps), Reset(environment=True, zero_clocks=(Clock.ENV,)),
                   "environment update"),
        Transition(Label.RPL, Guard(delta=Delta.PLUS, mode=Mode.TRACK), Reset(safety=True, zero_clocks=(Clock.SAFE,)),
                   "re-plan request: safety mode"),
        Transition(Label.PL, Guard(Clock.SAFE, timing.safe_steps, mode=Mode.SAFE),
                   Reset(replan=True, zero_clocks=(Clock.PL,)), "plan after safety mode"),
        Transition(Label.PL, Guard(Clock.PL, timing.pl_steps, delta=Delta.NOT, mode=Mode.TRACK),
                   Reset(replan=True, zero_clocks=(Clock.PL,)), "periodic plan"),
    )


@dataclass(frozen=True, slots=True)
class Event:
    """One discrete transition :math:`(q, \\ell, q') \\in \\mathcal D` of an execution.

    Parameters
    ----------
    time_s : float
        When it fired [s].
    label : Label
        :math:`\\ell \\in \\{env, pl, rpl\\}`.
    transition : str
        Name of the transition-table row that fired.
    cause : str
        Its guard and what the reset did (FCU verdicts, safety manoeuvre, new plan).
    pre, post : HybridState
        :math:`q` and :math:`q'`.
    """

    time_s: float
    label: Label
    transition: str
    cause: str
    pre: HybridState
    post: HybridState


@dataclass(frozen=True, slots=True)
class TrajectoryPiece:
    """One trajectory :math:`\\xi_l` of an execution: flow with constant :math:`S_k`, mode and :math:`\\Delta`.

    Parameters
    ----------
    start_s, end_s : float
        Its time domain [s] (equal for a point trajectory between simultaneous transitions).
    istate, fstate : HybridState
        :math:`\\xi_l.istate` and :math:`\\xi_l.fstate`.
    samples : TrackingTrajectory or None
        Time-stamped vehicle states of the flow (``None`` for a point trajectory).
    """

    start_s: float
    end_s: float
    istate: HybridState
    fstate: HybridState
    samples: TrackingTrajectory | None

    @property
    def dur_s(self) -> float:
        """Duration [s] (0 for a point trajectory between simultaneous transitions)."""
        return self.end_s - self.start_s


@dataclass(frozen=True, slots=True)
class ExecutionFragment:
    """A closed execution fragment :math:`\\eta = \\xi_0 \\ell_1 \\xi_1 \\ldots \\ell_n \\xi_n` (Definition 1).

    Parameters
    ----------
    pieces : tuple of TrajectoryPiece
        :math:`\\xi_0 \\ldots \\xi_n`, one more than ``events``.
    events : tuple of Event
        :math:`\\ell_1 \\ldots \\ell_n`; ``events[l]`` sits between ``pieces[l]`` and
        ``pieces[l + 1]``: ``pieces[l].fstate is events[l].pre`` and
        ``events[l].post is pieces[l + 1].istate``.
    timing : AutomatonTiming
        The periods the automaton ran with.
    """

    pieces: tuple[TrajectoryPiece, ...]
    events: tuple[Event, ...]
    timing: AutomatonTiming

    @property
    def istate(self) -> HybridState:
        """:math:`\\eta.istate = \\xi_0.istate`."""
        return self.pieces[0].istate

    @property
    def fstate(self) -> HybridState:
        """:math:`\\eta.fstate = \\xi_n.fstate`."""
        return self.pieces[-1].fstate

    @property
    def dur_s(self) -> float:
        """:math:`\\eta.dur`: the sum of the trajectories' durations [s]."""
        return float(sum(p.dur_s for p in self.pieces))

    @property
    def labels(self) -> tuple[Label, ...]:
        """:math:`\\ell_1 \\ldots \\ell_n`."""
        return tuple(e.label for e in self.events)

    def times_s(self, label: Label) -> np.ndarray:
        """Times [s] at which transitions with ``label`` fired."""
        return np.array([e.time_s for e in self.events if e.label is label])

    def samples(self) -> TrackingTrajectory:
        """All flow samples of the fragment joined in time order (shared end points once)."""
        runs = [p.samples for p in self.pieces if p.samples is not None]
        keep = [slice(None)] + [slice(1, None)] * (len(runs) - 1)
        names = TrackingTrajectory.__slots__
        return TrackingTrajectory(*(np.concatenate([getattr(r, n)[s] for r, s in zip(runs, keep, strict=True)]) for n in names))


def _identity_env(env: Any, _: Any) -> Any:
    return env


@dataclass(frozen=True, slots=True)
class HybridAutomaton:
    """The executable automaton of Section IV with pluggable planner, FCU, environment and safety mode.

    Parameters
    ----------
    planner : callable
        ``planner(env_state, vehicle) -> waypoints (N, 2)`` [m], or ``(waypoints, reference)``
        when the plan already is a :class:`~hybrid.reference.LateralReference`.
    feasibility : callable
        ``feasibility(env_state, vehicle, plan) -> bool | FeasibilityVerdict``.
    timing : AutomatonTiming
        :math:`\\tau_{env}, \\tau_{pl}, \\tau_{safe}` and the integration step.
    environment_update : callable
        :math:`\\mathbf{En}`: ``(env_state, time_s) -> env_state``.
    agent_update : callable
        :math:`\\mathbf{AE}`: ``(env_state, vehicle) -> env_state``.
    safety_mode : callable
        :math:`\\mathbf{SM}`: ``(env_state, vehicle) -> SafetyManoeuvre``.
    tracker : LateralTracker
        Vehicle model and LQR weights of the flow.
    accel_fraction : float
        Fraction of :math:`\\mu g` the plan references may use (see :mod:`hybrid.reference`).
    flow_disturbance : callable or None
        ``flow_disturbance(time_s, steps) -> array (steps, 4)``: the disturbance :math:`w_k`
        added to the vehicle's lateral state derivative during a flow of ``steps``
        integration steps starting at ``time_s`` (e.g. seeded noise); ``None``: none.
    """

    planner: Callable[[Any, VehicleState], npt.ArrayLike | tuple[npt.ArrayLike, LateralReference]
                      | tuple[npt.ArrayLike, LateralReference, LongitudinalProfile]]
    feasibility: Callable[[Any, VehicleState, Plan], bool | FeasibilityVerdict]
    timing: AutomatonTiming = AutomatonTiming()
    environment_update: Callable[[Any, float], Any] = _identity_env
    agent_update: Callable[[Any, VehicleState], Any] = _identity_env
    safety_mode: SafetyMode = HoldLaneAndBrake()
    tracker: LateralTracker = LateralTracker()
    accel_fraction: float = 0.5
    flow_disturbance: Callable[[float, int], np.ndarray] | None = None
    transitions: tuple[Transition, ...] = field(init=False)

    def __post_init__(self) -> None:
        for name in ("planner", "feasibility", "environment_update", "agent_update", "safety_mode"):
            if not callable(getattr(self, name)):
                raise HybridConfigError(name, getattr(self, name), "a callable")
        if self.flow_disturbance is not None and not callable(self.flow_disturbance):
            raise HybridConfigError("flow_disturbance", self.flow_disturbance, "a callable or None")
        if not isinstance(self.timing, AutomatonTiming):
            raise HybridConfigError("timing", self.timing, "an AutomatonTiming")
        object.__setattr__(self, "accel_fraction", check_accel_fraction(self.accel_fraction))
        object.__setattr__(self, "transitions", transition_table(self.timing))

    # -- the pieces of a transition -------------------------------------------------------
    def _plan(self, env: Any, vehicle: VehicleState, time_s: float) -> Plan:
        out = self.planner(env, vehicle)
        if (isinstance(out, tuple) and len(out) == 3 and isinstance(out[1], LateralReference)
                and isinstance(out[2], LongitudinalProfile)):
            return Plan(np.array(out[0], dtype=float), out[1], time_s, out[2])   # reference and speed profile
        if isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], LateralReference):
            waypoints, reference = np.array(out[0], dtype=float), out[1]     # the plan is the reference
        else:
            waypoints = np.array(out, dtype=float)
            reference = reference_from_waypoints(waypoints, vehicle.speed_mps, self.tracker.params,
                                                 self.accel_fraction)
        return Plan(waypoints, reference, time_s)

    def _check(self, env: Any, vehicle: VehicleState, plan: Plan) -> tuple[Delta, str]:
        verdict = self.feasibility(env, vehicle, plan)
        if isinstance(verdict, (bool, np.bool_)):
            verdict = FeasibilityVerdict(bool(verdict))
        if not isinstance(verdict, FeasibilityVerdict):
            raise HybridConfigError("feasibility", verdict, "a callable returning bool or FeasibilityVerdict")
        text = "feasible" if verdict.feasible else "infeasible"
        if verdict.reason:
            text += f": {verdict.reason}"
        return (Delta.NOT if verdict.feasible else Delta.PLUS), text

    def _fire(self, q: HybridState, t: Transition) -> tuple[HybridState, str]:
        dt = self.timing.dt_s
        time_s = q.step * dt
        env, delta, mode, plan, safety, verdict = q.env, q.delta, q.mode, q.plan, q.safety, q.verdict
        notes = [t.guard.describe(dt) + (f" ({q.verdict})" if t.guard.delta is Delta.PLUS else "")]
        if t.reset.environment:
            env = self.agent_update(self.environment_update(env, time_s), q.vehicle)
            if mode is Mode.TRACK:
                delta, text = self._check(env, q.vehicle, plan)
                verdict = f"FCU at t = {time_s:g} s on the current plan: {text}"
                notes.append(verdict)
            else:
                notes.append("FCU idle in safety mode")
        if t.reset.safety:
            safety = self.safety_mode(env, q.vehicle)
            if not isinstance(safety, SafetyManoeuvre):
                raise HybridConfigError("safety_mode", safety, "a callable returning a SafetyManoeuvre")
            mode = Mode.SAFE
            notes.append(f"safety mode for {self.timing.safe_steps * dt:g} s: {safety.description}")
        if t.reset.replan:
            plan = self._plan(env, q.vehicle, time_s)
            mode, safety = Mode.TRACK, None
            delta, text = self._check(env, q.vehicle, plan)
            verdict = f"FCU at t = {time_s:g} s on the new plan: {text}"
            notes.append(f"new plan with {plan.waypoints_m.shape[0]} waypoints; {verdict}")
        clocks = q.with_clocks_zeroed(t.reset.zero_clocks)
        post = HybridState(env, q.vehicle, delta, mode, plan, safety, clocks, q.step, verdict)
        return post, "; ".join(notes)

    def _flow(self, q: HybridState, steps: int) -> tuple[HybridState, TrackingTrajectory]:
        dt = self.timing.dt_s
        w = None if self.flow_disturbance is None else self.flow_disturbance(q.step * dt, steps)
        if q.mode is Mode.TRACK:
            profile = (None if q.plan.longitudinal is None
                       else q.plan.longitudinal.sample(q.step * dt, dt, steps))
            run = simulate_tracking(self.tracker, q.plan.reference, q.vehicle, steps * dt, dt, disturbance=w,
                                    profile=profile)
        else:
            assert q.safety is not None, "safety mode without a safety manoeuvre"
            run = simulate_tracking(self.tracker, q.safety.reference, q.vehicle, steps * dt, dt, disturbance=w,
                                    decel_mps2=q.safety.decel_mps2, floor_mps=q.safety.floor_mps)
        run = replace(run, time_s=dt * (q.step + np.arange(steps + 1)))
        env, pl, safe = q.clocks
        clocks = (env + steps, pl + steps, safe + steps)
        vehicle = run.state(steps)
        post = HybridState(q.env, vehicle, q.delta, q.mode, q.plan, q.safety, clocks, q.step + steps, q.verdict)
        return post, run

    # -- execution ------------------------------------------------------------------------
    def initial_state(self, env0: Any, vehicle0: VehicleState) -> HybridState:
        """:math:`q_0 \\in \\Theta`: the first plan from the planner at t = 0 and its feasibility."""
        self.tracker.params.check_speed(vehicle0.speed_mps, "vehicle0.speed_mps")
        plan = self._plan(env0, vehicle0, 0.0)
        delta, text = self._check(env0, vehicle0, plan)
        verdict = f"FCU at t = 0 s on the initial plan: {text}"
        return HybridState(env0, vehicle0, delta, Mode.TRACK, plan, None, (0, 0, 0), 0, verdict)

    def simulate(self, env0: Any, vehicle0: VehicleState, horizon_s: float) -> ExecutionFragment:
        """Run the automaton from :meth:`initial_state` for ``horizon_s`` and record the fragment.

        Parameters
        ----------
        env0 : Any
            Initial environment state :math:`S_k`.
        vehicle0 : VehicleState
            Initial vehicle state (speed inside the model's range).
        horizon_s : float
            Duration [s], a whole multiple of ``timing.dt_s``.

        Returns
        -------
        ExecutionFragment
            :math:`\\xi_0 \\ell_1 \\xi_1 \\ldots`; transitions due exactly at the horizon fire
            and end the fragment with a point trajectory.
        """
        dt = self.timing.dt_s
        end = steps_of("horizon_s", horizon_s, dt)
        q = self.initial_state(env0, vehicle0)
        pieces: list[TrajectoryPiece] = []
        events: list[Event] = []
        start, samples = q, None
        while True:
            # terminates: every firing disables its own guard, and rpl leads to safety mode
            # with t_safe = 0 < tau_safe, where nothing else is enabled (at most 4 per instant)
            while (t := next((t for t in self.transitions if t.guard.holds(q)), None)) is not None:
                pieces.append(TrajectoryPiece(start.step * dt, q.step * dt, start, q, samples))
                post, cause = self._fire(q, t)
                events.append(Event(q.step * dt, t.label, t.name, cause, q, post))
                start, samples, q = post, None, post
            if q.step >= end:
                break
            # flow until the next clock guard (its flag and mode parts already hold, and flow
            # does not change them, so a transition fires there) or until the horizon
            waits = [w for t in self.transitions if (w := t.guard.steps_until(q)) is not None]
            q, samples = self._flow(q, min([end - q.step] + [w for w in waits if w > 0]))
        pieces.append(TrajectoryPiece(start.step * dt, q.step * dt, start, q, samples))
        return ExecutionFragment(tuple(pieces), tuple(events), self.timing)
