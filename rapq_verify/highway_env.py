"""highway-env plug-in: the risk-averse planner as a Gymnasium policy, and the RAU + FCU as a monitor of any policy.

highway-env (Farama; ``pip install 'rapq-verify[highway-env]'``) is imported only when an
episode is run: the core install does not need it. Supported env ids are the straight
multi-lane highways, :data:`ENV_IDS`; the plug-in reads the true traffic state at every
decision from ``env.unwrapped.road.vehicles``, the ego ``env.unwrapped.vehicle`` and the
lanes of the ego's road segment (``road.network.graph``), and turns them into the
road frame of :mod:`rapq_verify.traffic` (``x`` along the road, ``y`` to the **left**):
highway-env's ``y`` points to the right (its ``LANE_LEFT`` lowers the lane index and ``y``),
so ``y``, lateral speeds and headings change sign, and highway-env's lane ``i`` is the
``i``-th lane of the list handed to :func:`~rapq_verify.traffic.traffic_local_mdp`.

Ego policies (:attr:`HighwayEnvConfig.policy`):

* ``"planner"``: :func:`~rapq_verify.traffic.plan_traffic` at every decision, among the
  env's target speeds; the plan's target lane and speed become one ``DiscreteMetaAction``
  (slower first, then a lane change one lane towards the target, then faster, else idle);
* ``"idm"``: highway-env's own IDM + MOBIL (the ego is made an ``IDMVehicle`` and steps
  with its own behaviour);
* ``"idle"``: ``IDLE`` at every decision (keeps its lane and speed: crash-prone);
* any callable ``policy(env, info) -> action`` (:func:`run_episode`'s ``policy``).

The monitor runs beside any of them: at every decision the RAU's high-risk set of the
instant, and the FCU on the ego's intended motion (its speed held, its target lane
after the decision reached along highway-env's measured lane-change time) over
:attr:`HighwayEnvConfig.monitor_horizon_s`. An infeasible check is a :class:`Flag` with its
witness (the time and the offending box).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ._validate import positive, positive_int, probability, real
from .errors import ConfigError
from .fcu import FeasibilityChecker
from .rau import RiskThresholds
from .traffic import (EgoState, Lane, LocalTraffic, TrafficSettings, TrafficVehicle, check_intended,
                      intended_footprints, plan_traffic, traffic_local_mdp)

__all__ = ["ENV_IDS", "POLICIES", "HighwayEnvConfig", "parse_config", "Flag", "Episode", "HighwayEnvResult",
           "run_episode", "run_episodes", "make_env", "observe", "lane_change_s", "META_ACTIONS", "planner_action",
           "episode_trace_json"]

ENV_IDS = ("highway-v0", "highway-fast-v0")
"""The env ids the plug-in reads: straight highways along ``+x`` (one road segment, parallel lanes)."""

POLICIES = ("planner", "idm", "idle")
"""Named ego policies of a scenario file."""

META_ACTIONS = {"LANE_LEFT": 0, "IDLE": 1, "LANE_RIGHT": 2, "FASTER": 3, "SLOWER": 4}
"""highway-env's ``DiscreteMetaAction`` indices (``DiscreteMetaAction.ACTIONS_ALL``)."""

SEARCH_M = 100.0
"""Vehicles further behind the ego, or further ahead than the preview, by more than this [m] are left out."""


def _modules() -> tuple[Any, Any]:
    """gymnasium and highway_env, imported on first use (a one-line error naming the extra without them)."""
    try:
        gym = importlib.import_module("gymnasium")
        highway_env = importlib.import_module("highway_env")
    except ImportError as err:
        raise ConfigError("highway-env", str(err), "highway-env and gymnasium installed: "
                                                   "pip install 'rapq-verify[highway-env]'") from None
    return gym, highway_env


@dataclass(frozen=True, slots=True)
class HighwayEnvConfig:
    """A highway-env scenario: the env, its config, the ego policy and the planner / monitor settings.

    Parameters
    ----------
    env_id : str
        One of :data:`ENV_IDS`.
    lanes_count, vehicles_count : int
        highway-env's ``lanes_count`` and ``vehicles_count``.
    vehicles_density : float
        highway-env's ``vehicles_density`` (1 default; 2 is twice as dense).
    duration_s : float
        Episode length [s] (``duration``).
    policy_frequency_hz : float
        Decisions per second (``policy_frequency``); must divide the env's simulation frequency.
    target_speeds_mps : tuple of float
        ``DiscreteMetaAction``'s target speeds [m/s], ascending; the planner's candidate speeds.
        Default 5 to 30 m/s in steps of 5: highway-env's own default (20, 25, 30) cannot slow
        below 20 m/s, and its IDM traffic slows to about 14 m/s when dense.
    policy : str
        ``"planner"``, ``"idm"`` or ``"idle"`` (:data:`POLICIES`).
    alpha : float
        The planner's risk factor (``>= 0``; 0 is risk neutral).
    monitor : bool
        Run the RAU + FCU monitor beside the policy.
    monitor_horizon_s, monitor_dt_s : float
        How far ahead [s] the FCU checks the intended motion, and its sampling step [s]
        (default 2 s: the two-second rule of following distance).
    lookahead_s : float or None
        Plan moves starting less than this from now [s] set the planner's target lane
        (default: one decision period, the moves that start before the next decision).
    cell_length_m, preview_m : float
        The local grid: cell length [m] and the distance ahead it covers [m].
    tau_p : float
        The RAU's risk threshold (:class:`~rapq_verify.rau.RiskThresholds`).
    gamma : float
        The MDP's discount factor.
    """

    env_id: str = "highway-fast-v0"
    lanes_count: int = 4
    vehicles_count: int = 50
    vehicles_density: float = 1.0
    duration_s: float = 40.0
    policy_frequency_hz: float = 5.0
    target_speeds_mps: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
    policy: str = "planner"
    alpha: float = 0.2
    monitor: bool = True
    monitor_horizon_s: float = 2.0
    monitor_dt_s: float = 0.1
    lookahead_s: float | None = None
    cell_length_m: float = 5.0
    preview_m: float = 200.0
    tau_p: float = 0.1
    gamma: float = 0.3

    def __post_init__(self) -> None:
        if self.env_id not in ENV_IDS:
            raise ConfigError("highway_env.env_id", self.env_id, f"one of {list(ENV_IDS)}")
        if self.policy not in POLICIES:
            raise ConfigError("highway_env.policy", self.policy, f"one of {list(POLICIES)}")
        for name in ("lanes_count", "vehicles_count"):
            if name == "vehicles_count" and getattr(self, name) == 0:
                continue
            object.__setattr__(self, name, positive_int(f"highway_env.{name}", getattr(self, name)))
        if isinstance(self.vehicles_count, bool) or not isinstance(self.vehicles_count, int) or self.vehicles_count < 0:
            raise ConfigError("highway_env.vehicles_count", self.vehicles_count, "an integer >= 0")
        for name in ("vehicles_density", "duration_s", "policy_frequency_hz", "monitor_horizon_s", "monitor_dt_s",
                     "cell_length_m", "preview_m"):
            object.__setattr__(self, name, positive(f"highway_env.{name}", getattr(self, name)))
        speeds = self.target_speeds_mps
        if not isinstance(speeds, (tuple, list)) or not speeds:
            raise ConfigError("highway_env.target_speeds_mps", speeds, "one or more speeds in m/s, ascending")
        speeds = tuple(positive(f"highway_env.target_speeds_mps[{i}]", s) for i, s in enumerate(speeds))
        if any(b <= a for a, b in itertools.pairwise(speeds)) or not 2.0 <= speeds[0] <= speeds[-1] <= 40.0:
            raise ConfigError("highway_env.target_speeds_mps", list(speeds),
                              "strictly ascending speeds in [2, 40] m/s (the tracked vehicle model's range)")
        object.__setattr__(self, "target_speeds_mps", speeds)
        alpha = real("highway_env.alpha", self.alpha)
        if alpha < 0:
            raise ConfigError("highway_env.alpha", alpha, "a risk factor >= 0")
        object.__setattr__(self, "alpha", alpha)
        if not isinstance(self.monitor, bool):
            raise ConfigError("highway_env.monitor", self.monitor, "true or false")
        if self.lookahead_s is not None:
            look = real("highway_env.lookahead_s", self.lookahead_s)
            if look < 0:
                raise ConfigError("highway_env.lookahead_s", look, "a time >= 0 s")
            object.__setattr__(self, "lookahead_s", look)
        tau = probability("highway_env.tau_p", self.tau_p)
        if not 0.0 < tau < 0.5:
            raise ConfigError("highway_env.tau_p", tau, "a risk threshold with 0 < tau_p < 0.5")
        object.__setattr__(self, "tau_p", tau)
        gamma = real("highway_env.gamma", self.gamma)
        if not 0.0 < gamma <= 1.0:
            raise ConfigError("highway_env.gamma", gamma, "a discount factor in (0, 1]")
        object.__setattr__(self, "gamma", gamma)

    def env_config(self) -> dict[str, Any]:
        """highway-env's ``config`` of this scenario."""
        return {"lanes_count": self.lanes_count, "vehicles_count": self.vehicles_count,
                "vehicles_density": self.vehicles_density, "duration": self.duration_s,
                "policy_frequency": self.policy_frequency_hz,
                "observation": {"type": "Kinematics"},
                "action": {"type": "DiscreteMetaAction", "target_speeds": list(self.target_speeds_mps)}}

    def traffic_settings(self, lane_change_time_s: float | None = None) -> TrafficSettings:
        """The :class:`~rapq_verify.traffic.TrafficSettings` of the planner and monitor."""
        return TrafficSettings(cell_length_m=self.cell_length_m, preview_m=self.preview_m,
                               thresholds=RiskThresholds(tau_p=self.tau_p),
                               gamma=self.gamma, lane_change_s=lane_change_time_s)

    def to_mapping(self) -> dict[str, Any]:
        """The config as a scenario file's ``[highway_env]`` table (TOML- and JSON-ready; a ``None`` is left out)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}
        out["target_speeds_mps"] = list(self.target_speeds_mps)
        return out


def parse_config(table: object, alpha: float | None = None) -> HighwayEnvConfig:
    """The :class:`HighwayEnvConfig` of a scenario file's ``[highway_env]`` table (every key type-checked).

    ``alpha``: the file's top-level ``alpha`` (it overrides the table's). Errors are
    :class:`~rapq_verify.errors.ConfigError` naming ``highway_env.KEY``.
    """
    if not isinstance(table, Mapping):
        raise ConfigError("highway_env", table, "a table of the highway-env scenario's settings")
    fields = {f.name: f for f in dataclasses.fields(HighwayEnvConfig)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(f"highway_env.{unknown[0]}", table[unknown[0]], f"one of the keys {sorted(fields)}")
    kinds = {"env_id": str, "policy": str, "monitor": bool, "lanes_count": int, "vehicles_count": int,
             "target_speeds_mps": list}
    values: dict[str, Any] = {}
    for key, value in table.items():
        want = kinds.get(key, float)
        ok = (isinstance(value, want) and not (want is int and isinstance(value, bool))) if want is not float else \
            (isinstance(value, (int, float)) and not isinstance(value, bool))
        if not ok:
            raise ConfigError(f"highway_env.{key}", value, {str: "a string", bool: "true or false", int: "an integer",
                                                            list: "a list of speeds in m/s", float: "a number"}[want])
        values[key] = tuple(value) if want is list else value
    if alpha is not None:
        values["alpha"] = alpha
    return HighwayEnvConfig(**values)


def make_env(config: HighwayEnvConfig, render_mode: str | None = None) -> Any:
    """The Gymnasium env of ``config`` (``gymnasium.make(env_id, config=...)``)."""
    gym, _ = _modules()
    return gym.make(config.env_id, config=config.env_config(), render_mode=render_mode)


def _lanes(env: Any) -> tuple[tuple[Lane, ...], list[Any]]:
    """The lanes of the ego's road segment in the road frame (highway-env lane ``i`` is lane ``i``) and the env's."""
    u = env.unwrapped
    _from, _to, _ = u.vehicle.lane_index
    env_lanes = u.road.network.graph[_from][_to]
    out = []
    for lane in env_lanes:
        s = lane.local_coordinates(u.vehicle.position)[0]
        out.append(Lane(-float(lane.position(s, 0.0)[1]), float(lane.width_at(s))))
    return tuple(out), env_lanes


def observe(env: Any, preview_m: float) -> tuple[EgoState, tuple[TrafficVehicle, ...], tuple[Lane, ...]]:
    """The ego, the other vehicles (within :data:`SEARCH_M` of the preview) and the lanes, in the road frame."""
    u = env.unwrapped
    ego_v = u.vehicle
    heading = -float(ego_v.heading)
    forward = float(ego_v.speed) * math.cos(heading)
    ego = EgoState(float(ego_v.position[0]), -float(ego_v.position[1]), forward, heading,
                   float(ego_v.LENGTH), float(ego_v.WIDTH))
    others = []
    for v in u.road.vehicles:
        if v is ego_v:
            continue
        dx = float(v.position[0]) - ego.x_m
        if -SEARCH_M <= dx <= preview_m + SEARCH_M:
            vel = v.velocity
            others.append(TrafficVehicle(float(v.position[0]), -float(v.position[1]), float(vel[0]), -float(vel[1]),
                                         -float(v.heading), float(v.LENGTH), float(v.WIDTH)))
    lanes, _ = _lanes(env)
    return ego, tuple(others), lanes


@functools.lru_cache(maxsize=64)
def lane_change_s(speed_mps: float, lane_width_m: float = 4.0, simulation_frequency_hz: float = 15.0,
                  settle_m: float = 0.2) -> float:
    """How long highway-env's ``ControlledVehicle`` takes to change lanes at ``speed_mps`` [s] (measured, cached).

    One vehicle on an empty two-lane straight road is sent one lane over and stepped at
    ``simulation_frequency_hz`` until its centre is within ``settle_m`` of the new lane's
    centre; the time it took is returned.
    """
    _modules()
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.road.lane import StraightLane
    from highway_env.vehicle.controller import ControlledVehicle

    speed = positive("speed_mps", speed_mps)
    width = positive("lane_width_m", lane_width_m)
    network = RoadNetwork()
    for i in range(2):
        network.add_lane("0", "1", StraightLane([0.0, i * width], [1e4, i * width], width=width))
    road = Road(network=network, np_random=np.random.default_rng(0))
    vehicle = ControlledVehicle(road, network.get_lane(("0", "1", 1)).position(0.0, 0.0), 0.0, speed)
    road.vehicles.append(vehicle)
    vehicle.act("LANE_LEFT")
    dt = 1.0 / positive("simulation_frequency_hz", simulation_frequency_hz)
    for step in range(1, int(30.0 / dt)):
        vehicle.act()
        vehicle.step(dt)
        if abs(float(vehicle.position[1])) < settle_m:
            return step * dt
    raise ConfigError("speed_mps", speed, "a speed at which highway-env's vehicle completes a lane change in 30 s")


def planner_action(current_lane: int, target_lane: int, target_speed_mps: float, chosen_speed_mps: float) -> int:
    """The ``DiscreteMetaAction`` that moves the env's ego towards a plan's lane and speed.

    Slowing down first (a lower speed is the planner's answer to high risk ahead), then one
    lane towards ``target_lane`` (highway-env's ``LANE_LEFT`` lowers the lane index: the
    road frame's left, ``+y``), then speeding up, else ``IDLE``.
    """
    if chosen_speed_mps < target_speed_mps - 1e-9:
        return META_ACTIONS["SLOWER"]
    if target_lane < current_lane:
        return META_ACTIONS["LANE_LEFT"]
    if target_lane > current_lane:
        return META_ACTIONS["LANE_RIGHT"]
    if chosen_speed_mps > target_speed_mps + 1e-9:
        return META_ACTIONS["FASTER"]
    return META_ACTIONS["IDLE"]


@dataclass(frozen=True, slots=True)
class Flag:
    """One infeasible FCU check of the monitor: when, and the witness.

    Attributes
    ----------
    time_s : float
        The decision's time [s] (env time).
    witness_time_s : float
        When the intended motion first meets the box [s].
    box_m : tuple of float
        The offending high-risk box ``(x_min, x_max, y_min, y_max)`` [m], road frame.
    box_s : tuple of float
        Its validity ``(t_start, t_end)`` [s].
    p_collision : float
        Its occupancy probability.
    ego_xy_m : tuple of float
        Where the intended motion meets it [m].
    """

    time_s: float
    witness_time_s: float
    box_m: tuple[float, float, float, float]
    box_s: tuple[float, float]
    p_collision: float
    ego_xy_m: tuple[float, float]


@dataclass(frozen=True, slots=True)
class Episode:
    """One episode: outcome, the monitor's flags and exposure, and the trace that replays it.

    Attributes
    ----------
    seed : int
    policy : str
    alpha : float
    vehicles_density : float
    steps : int
        Decisions taken.
    duration_s : float
        Env time at the end [s].
    crashed : bool
    crash_time_s : float or None
    mean_speed_mps : float
        Mean ego speed over the decisions [m/s].
    lane_changes : int
        Changes of the ego's target lane.
    exposure_s : float
        Time the ego spent in a high-risk cell (its cell now at occupancy >= ``tau_p``) [s].
    flags : tuple of Flag
        Every infeasible FCU check (empty without the monitor).
    monitored : bool
    flagged_before_crash : bool or None
        A flag at a decision before the crash (``None``: no crash or no monitor).
    lead_time_s : float or None
        Crash time minus the start of the run of flagged decisions that reaches up to it [s].
    planner_s : tuple of float
        Wall time of each planner decision [s] (planner policy only).
    env_s, monitor_s : float
        Wall time in ``env.step`` and in the monitor [s].
    certificate_max : float
        Largest relative certificate of the planner's results (0 without planner).
    trace : dict
        Per decision: time, ego ``x, y, speed, heading`` (road frame), lane, action, flagged, and
        ``vehicles`` (the other vehicles observed, each ``[x, y, heading, length, width]``,
        road frame); JSON-ready.
    """

    seed: int
    policy: str
    alpha: float
    vehicles_density: float
    steps: int
    duration_s: float
    crashed: bool
    crash_time_s: float | None
    mean_speed_mps: float
    lane_changes: int
    exposure_s: float
    flags: tuple[Flag, ...]
    monitored: bool
    flagged_before_crash: bool | None
    lead_time_s: float | None
    planner_s: tuple[float, ...] = field(repr=False)
    env_s: float = 0.0
    monitor_s: float = 0.0
    certificate_max: float = 0.0
    trace: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def flagged(self) -> bool:
        """The monitor flagged at least one decision."""
        return bool(self.flags)

    def summary(self) -> dict[str, Any]:
        """The episode's outcome as a JSON-ready dict (no trace, no timings)."""
        return {"seed": self.seed, "policy": self.policy, "alpha": self.alpha, "vehicles_density": self.vehicles_density,
                "steps": self.steps, "duration_s": self.duration_s, "crashed": self.crashed,
                "crash_time_s": self.crash_time_s, "mean_speed_mps": self.mean_speed_mps,
                "lane_changes": self.lane_changes, "exposure_s": self.exposure_s, "monitored": self.monitored,
                "flags": [dataclasses.asdict(f) for f in self.flags],
                "flagged_before_crash": self.flagged_before_crash, "lead_time_s": self.lead_time_s,
                "certificate_max": self.certificate_max}


def episode_trace_json(episode: Episode) -> bytes:
    """The episode's outcome and trace as canonical JSON bytes (sorted keys): equal bytes, equal episode."""
    return json.dumps({"summary": episode.summary(), "trace": episode.trace}, sort_keys=True,
                      separators=(",", ":")).encode()


def _make_idm(env: Any) -> None:
    """Make the ego highway-env's IDM + MOBIL vehicle (it then drives itself in ``road.act``)."""
    from highway_env.vehicle.behavior import IDMVehicle

    u = env.unwrapped
    old = u.vehicle
    new = IDMVehicle.create_from(old)
    u.road.vehicles[u.road.vehicles.index(old)] = new
    u.controlled_vehicles = [new]
    u.action_type.controlled_vehicle = new
    u.observation_type.observer_vehicle = new


def _flag(time_s: float, local: LocalTraffic, result: Any) -> Flag:
    w = result.witness
    r = local.risk
    if r is None:                       # a monitor's local MDP always carries its high-risk set
        raise ConfigError("risk", None, "the local traffic's high-risk set (traffic_local_mdp with high_risk)")
    b = w.box_index
    return Flag(time_s=time_s, witness_time_s=w.time_s,
                box_m=(float(r.x_min_m[b]), float(r.x_max_m[b]), float(r.y_min_m[b]), float(r.y_max_m[b])),
                box_s=(float(r.t_start_s[b]), float(r.t_end_s[b])), p_collision=float(w.p_collision),
                ego_xy_m=(float(w.ego_xy_m[0]), float(w.ego_xy_m[1])))


def run_episode(config: HighwayEnvConfig, seed: int,
                policy: Callable[[Any, dict], Any] | None = None, env: Any | None = None) -> Episode:
    """Run one seeded episode of ``config``'s env with its ego policy (or the callable ``policy``) and the monitor.

    Parameters
    ----------
    config : HighwayEnvConfig
    seed : int
        ``env.reset(seed=seed)``: the traffic and every draw of the episode.
    policy : callable, optional
        ``policy(env, info) -> action`` (a ``DiscreteMetaAction`` index) in place of
        ``config.policy``.
    env : gymnasium.Env, optional
        An env made by :func:`make_env` of the same config, to reuse.

    Returns
    -------
    Episode
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError("seed", seed, "an integer seed >= 0")
    if policy is not None and not callable(policy):
        raise ConfigError("policy", policy, "a callable policy(env, info) -> action")
    env = make_env(config) if env is None else env
    _obs, info = env.reset(seed=int(seed))
    u = env.unwrapped
    if policy is None and config.policy == "idm":
        _make_idm(env)
    sim_hz = float(u.config["simulation_frequency"])
    period = 1.0 / config.policy_frequency_hz
    checker = FeasibilityChecker(config.tau_p)
    trace: dict[str, list] = {k: [] for k in ("t_s", "x_m", "y_m", "speed_mps", "heading_rad", "lane", "action",
                                               "flagged", "vehicles")}
    flags: list[Flag] = []
    planner_s: list[float] = []
    certificate = 0.0
    exposure = env_s = monitor_s = 0.0
    lane_changes = 0
    crashed, crash_time = False, None
    last_target = u.vehicle.target_lane_index[2]
    done = False
    while not done:
        now = float(u.time)
        ego, others, lanes = observe(env, config.preview_m)
        # highway-env's lane-change time at the ego's speed, measured on a 0.5 m/s grid of speeds (cached)
        settings = config.traffic_settings(lane_change_s(max(round(2.0 * ego.speed_mps) / 2.0, 1.0),
                                                         lanes[0].width_m, sim_hz))
        vehicle = u.vehicle
        if policy is not None:
            action = policy(env, info)
        elif config.policy == "planner":
            decision = plan_traffic(others, lanes, ego, config.alpha, config.target_speeds_mps, settings,
                                    period if config.lookahead_s is None else config.lookahead_s, now)
            planner_s.append(decision.planner_s)
            certificate = max(certificate, float(decision.result.certificate.relative))
            action = planner_action(vehicle.target_lane_index[2], decision.target_lane,
                                    float(vehicle.target_speed), decision.speed_mps)
        elif config.policy == "idle":
            action = META_ACTIONS["IDLE"]
        else:
            action = None                                  # the IDM ego decides inside env.step
        flagged = False
        if config.monitor and ego.speed_mps >= 2.0:
            t0 = time.perf_counter()
            target = vehicle.target_lane_index[2]
            if action is not None and not isinstance(action, np.ndarray):
                step = {META_ACTIONS["LANE_LEFT"]: -1, META_ACTIONS["LANE_RIGHT"]: 1}.get(int(action), 0)
                target = min(max(target + step, 0), len(lanes) - 1)
            local = traffic_local_mdp(others, lanes, ego, settings, now)
            row = local.start[0]
            if local.occupancy[0, row, 0] >= config.tau_p:
                exposure += period
            feet = intended_footprints(local, lanes[target].centre_y_m, config.monitor_horizon_s, config.monitor_dt_s)
            result = check_intended(local, feet, checker)
            if not result.feasible:
                flagged = True
                flags.append(_flag(now, local, result))
            monitor_s += time.perf_counter() - t0
        for key, value in (("t_s", now), ("x_m", ego.x_m), ("y_m", ego.y_m), ("speed_mps", ego.speed_mps),
                           ("heading_rad", ego.heading_rad), ("lane", int(vehicle.lane_index[2])),
                           ("action", None if action is None else int(action)), ("flagged", flagged),
                           ("vehicles", [[v.x_m, v.y_m, v.heading_rad, v.length_m, v.width_m] for v in others])):
            trace[key].append(value)
        t0 = time.perf_counter()
        _obs, _reward, terminated, truncated, info = env.step(action)
        env_s += time.perf_counter() - t0
        target_now = u.vehicle.target_lane_index[2]
        lane_changes += int(target_now != last_target)
        last_target = target_now
        if info["crashed"] and not crashed:
            crashed, crash_time = True, float(u.time)
        done = bool(terminated or truncated)
    speeds = np.array(trace["speed_mps"])
    before, lead = None, None
    if crashed and config.monitor:
        flagged_steps = np.array(trace["flagged"], dtype=bool)
        before = bool(flagged_steps.any())             # every decision of the episode is before its crash
        if flagged_steps[-1]:
            start = len(flagged_steps) - 1
            while start > 0 and flagged_steps[start - 1]:
                start -= 1
            lead = crash_time - trace["t_s"][start]
    return Episode(seed=int(seed), policy="callable" if policy is not None else config.policy, alpha=config.alpha,
                   vehicles_density=config.vehicles_density, steps=len(trace["t_s"]), duration_s=float(u.time),
                   crashed=crashed, crash_time_s=crash_time, mean_speed_mps=float(speeds.mean()),
                   lane_changes=lane_changes, exposure_s=exposure, flags=tuple(flags), monitored=config.monitor,
                   flagged_before_crash=before, lead_time_s=lead, planner_s=tuple(planner_s), env_s=env_s,
                   monitor_s=monitor_s, certificate_max=certificate, trace=trace)


@dataclass(frozen=True, slots=True)
class HighwayEnvResult:
    """The episodes of a highway-env scenario run (one per seed).

    Attributes
    ----------
    config : HighwayEnvConfig
    episodes : tuple of Episode
    """

    config: HighwayEnvConfig
    episodes: tuple[Episode, ...]

    @property
    def crashes(self) -> int:
        return sum(e.crashed for e in self.episodes)

    def first_crash(self) -> Episode | None:
        """The first crashing episode (its seed and time are the verdict's witness)."""
        return next((e for e in self.episodes if e.crashed), None)


def run_episodes(config: HighwayEnvConfig, seeds: range | list[int] | tuple[int, ...],
                 on_episode: Callable[[Episode], None] | None = None) -> HighwayEnvResult:
    """:func:`run_episode` for every seed of ``seeds`` on one env; ``on_episode`` after each."""
    env = make_env(config)
    try:
        out = []
        for seed in seeds:
            out.append(run_episode(config, seed, env=env))
            if on_episode is not None:
                on_episode(out[-1])
    finally:
        env.close()
    return HighwayEnvResult(config, tuple(out))
