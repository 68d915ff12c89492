"""The highway-env plug-in, headless, on short seeded episodes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
pytest.importorskip("highway_env")

from rapq_verify import highway_env as he
from rapq_verify import traffic
from rapq_verify.errors import ConfigError
from rapq_verify.fcu import FeasibilityResult

SHORT = he.HighwayEnvConfig(duration_s=2.0)
IDLE_CRASH_SEED = 2
"""A seed whose constant-IDLE episode (highway-fast-v0, 4 lanes, 50 vehicles, density 1) crashes at 8.8 s."""


@pytest.mark.parametrize("policy", he.POLICIES)
def test_every_policy_runs_a_short_episode_headless(policy: str) -> None:
    config = he.HighwayEnvConfig(duration_s=2.0, policy=policy)
    episode = he.run_episode(config, 5)
    # 2 s at 5 Hz (highway-env adds 0.2 s per step in floating point: the 10th step may end just short of 2 s)
    assert episode.steps in (10, 11) and len(episode.trace["t_s"]) == episode.steps
    assert episode.duration_s == pytest.approx(0.2 * episode.steps) and episode.duration_s >= 2.0 - 1e-9
    assert episode.monitored and not episode.crashed
    assert episode.mean_speed_mps > 15.0
    if policy == "planner":
        assert len(episode.planner_s) == episode.steps and episode.certificate_max < 1e-6
        assert all(a in he.META_ACTIONS.values() for a in episode.trace["action"])
    else:
        assert episode.planner_s == ()
    if policy == "idm":
        assert set(episode.trace["action"]) == {None}     # the IDM ego drives itself
    json.loads(he.episode_trace_json(episode))


def test_a_recorded_episode_replays_byte_for_byte_from_its_seed() -> None:
    config = he.HighwayEnvConfig(duration_s=3.0)
    first = he.run_episode(config, 3)
    again = he.run_episode(config, 3)
    assert he.episode_trace_json(first) == he.episode_trace_json(again)
    actions = iter(first.trace["action"])                 # the recorded actions, open loop, from the same seed
    replayed = he.run_episode(config, 3, policy=lambda _env, _info: next(actions))
    for key in ("t_s", "x_m", "y_m", "speed_mps", "heading_rad", "lane", "action", "flagged"):
        assert json.dumps(replayed.trace[key]) == json.dumps(first.trace[key]), key
    other = he.run_episode(config, 4)
    assert he.episode_trace_json(other) != he.episode_trace_json(first)


def test_the_road_frame_turns_highway_env_left_into_plus_y() -> None:
    config = he.HighwayEnvConfig(duration_s=4.0, vehicles_count=0, lanes_count=3)
    env = he.make_env(config)
    env.reset(seed=0)
    u = env.unwrapped
    ego, others, lanes = he.observe(env, config.preview_m)
    assert others == ()
    assert [ln.centre_y_m for ln in lanes] == [0.0, -4.0, -8.0]            # highway-env lane i: y_env = 4 i
    assert ego.y_m == pytest.approx(-float(u.vehicle.position[1]))
    lane = u.vehicle.lane_index[2]
    action = he.META_ACTIONS["LANE_LEFT"] if lane > 0 else he.META_ACTIONS["LANE_RIGHT"]
    for _ in range(5):
        env.step(action)
    after, _, _ = he.observe(env, config.preview_m)
    sign = 1.0 if lane > 0 else -1.0
    assert sign * (after.y_m - ego.y_m) > 3.0                               # LANE_LEFT: towards +y
    assert he.planner_action(lane, lane - 1, 25.0, 25.0) == he.META_ACTIONS["LANE_LEFT"]
    env.close()


def test_planner_action_slows_first_then_changes_lane_then_speeds_up() -> None:
    a = he.META_ACTIONS
    assert he.planner_action(1, 0, 25.0, 20.0) == a["SLOWER"]
    assert he.planner_action(1, 0, 25.0, 25.0) == a["LANE_LEFT"]
    assert he.planner_action(1, 2, 25.0, 30.0) == a["LANE_RIGHT"]
    assert he.planner_action(1, 1, 25.0, 30.0) == a["FASTER"]
    assert he.planner_action(1, 1, 25.0, 25.0) == a["IDLE"]


def test_the_monitor_flags_a_constant_idle_crash_before_it_happens() -> None:
    config = he.HighwayEnvConfig(duration_s=10.0, policy="idle")
    episode = he.run_episode(config, IDLE_CRASH_SEED)
    assert episode.crashed and episode.crash_time_s is not None and episode.crash_time_s < 10.0
    assert episode.flagged_before_crash
    assert episode.lead_time_s is not None and episode.lead_time_s >= 1.0                     # flagged for a second or more before the crash
    first = episode.flags[0]
    assert first.time_s < episode.crash_time_s
    x0, x1, y0, y1 = first.box_m
    touch = traffic.REFERENCE_POINT_M                   # the ego's point meets the box: inside or on its edge
    assert x0 - touch <= first.ego_xy_m[0] <= x1 + touch and y0 - touch <= first.ego_xy_m[1] <= y1 + touch
    assert first.p_collision >= config.tau_p
    assert first.box_s[0] <= first.witness_time_s <= first.box_s[1] + 1e-9


def test_a_monitor_whose_fcu_never_objects_misses_the_crash(monkeypatch) -> None:
    """The test above depends on the FCU's verdicts: with a stub that passes every check, the flag is gone."""
    def passes(_local, _feet, _checker=None):
        return FeasibilityResult(True, 0.0, None, 0, np.zeros((0, 2), dtype=np.int64))
    monkeypatch.setattr(he, "check_intended", passes)
    episode = he.run_episode(he.HighwayEnvConfig(duration_s=10.0, policy="idle"), IDLE_CRASH_SEED)
    assert episode.crashed and episode.flagged_before_crash is False and episode.flags == ()


def test_lane_change_time_is_measured_from_highway_env() -> None:
    times = [he.lane_change_s(v) for v in (20.0, 25.0, 30.0)]
    assert all(1.0 < t < 2.5 for t in times)
    assert times[0] >= times[1] >= times[2]              # its heading controller turns faster at speed


@pytest.mark.parametrize("table, match", [
    ({"env_id": "merge-v0"}, r"highway_env\.env_id = 'merge-v0'"),
    ({"policy": "random"}, r"highway_env\.policy = 'random'"),
    ({"lanes": 3}, r"highway_env\.lanes = 3: expected one of the keys"),
    ({"lanes_count": 2.5}, r"highway_env\.lanes_count = 2\.5: expected an integer"),
    ({"target_speeds_mps": [30, 20]}, r"highway_env\.target_speeds_mps = \[30\.0, 20\.0\]"),
    ({"vehicles_density": -1}, r"highway_env\.vehicles_density = -1"),
    ({"monitor": 1}, r"highway_env\.monitor = 1: expected true or false"),
])
def test_bad_config_names_the_key(table, match) -> None:
    with pytest.raises(ConfigError, match=match):
        he.parse_config(table)


def test_config_round_trips_through_its_mapping() -> None:
    config = he.HighwayEnvConfig(policy="idm", vehicles_density=2.0, target_speeds_mps=(18.0, 24.0, 30.0))
    assert he.parse_config(config.to_mapping()) == config
    assert he.parse_config(config.to_mapping(), alpha=0.0).alpha == 0.0
    assert config.env_config()["action"] == {"type": "DiscreteMetaAction", "target_speeds": [18.0, 24.0, 30.0]}


def _cli(*args: str) -> "subprocess.CompletedProcess[str]":
    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    return subprocess.run([sys.executable, "-m", "rapq_verify", *args], capture_output=True, text=True, env=env,
                          timeout=600)


SCENARIO = str(Path(he.__file__).parent / "scenarios" / "highway-env.toml")


def test_the_scenario_file_loads_and_its_keys_are_checked() -> None:
    from rapq_verify.scenario_files import ScenarioFileError, load

    sf = load(SCENARIO)
    assert sf.kind == "highway-env" and sf.config == he.HighwayEnvConfig(duration_s=10.0)   # short episodes shipped
    assert sf.with_overrides(alpha=0.0).config.alpha == 0.0
    assert sf.with_settings([("highway_env.vehicles_density", 2.0)]).config.vehicles_density == 2.0
    with pytest.raises(ScenarioFileError, match=r"highway-env\.toml \(--set\): highway_env\.policy = 'x'"):
        sf.with_settings([("highway_env.policy", "x")])


def test_rapq_verify_run_judges_highway_env_episodes() -> None:
    calm = _cli("run", SCENARIO, "--runs", "1", "--set", "highway_env.duration_s=2")
    assert calm.returncode == 0, calm.stderr
    assert "0/1 episodes crash" in calm.stdout and "VERIFIED" in calm.stdout
    crash = _cli("run", SCENARIO, "--runs", "1", "--seed", str(IDLE_CRASH_SEED), "--set", "highway_env.policy=idle",
                 "--set", "highway_env.duration_s=10")
    assert crash.returncode == 1, crash.stderr
    assert "VIOLATED: 1/1 episodes crash; the first, seed 2, at 8.8 s" in crash.stdout
    assert "1/1 crashes flagged before" in crash.stdout


def test_a_bad_table_value_is_one_line_naming_the_file_and_the_key() -> None:
    from rapq_verify.scenario_files import ScenarioFileError, load

    sf = load("highway-env")
    with pytest.raises(ScenarioFileError, match=r"highway-env\.toml \(--set\): highway_env\.lanes_count = 0"):
        sf.with_settings([("highway_env.lanes_count", 0)])
    with pytest.raises(ScenarioFileError, match=r"highway_env\.target_speeds_mps\[1\] = 'fast': expected a number"):
        sf.with_settings([("highway_env.target_speeds_mps[1]", "fast")])
    bad = _cli("run", "highway-env", "--set", "highway_env.policy=x")
    assert bad.returncode != 0 and "highway_env.policy = 'x'" in bad.stderr and len(bad.stderr.splitlines()) == 1


def test_run_writes_the_report_and_the_recording_of_a_crash(tmp_path: Path) -> None:
    from rapq_verify.recording import verify_rrd
    from rapq_verify.schemas import check_run_report

    out, rrd = tmp_path / "report", tmp_path / "episodes.rrd"
    crash = _cli("run", "highway-env", "--runs", "1", "--seed", str(IDLE_CRASH_SEED), "--set",
                 "highway_env.policy=idle", "--set", "highway_env.duration_s=10", "--out", str(out), "--rrd", str(rrd))
    assert crash.returncode == 1, crash.stderr
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    check_run_report("report.json", doc)
    assert doc["kind"] == "highway-env" and doc["verdict"]["status"] == "violated"
    assert doc["verdict"]["witness"]["seed"] == IDLE_CRASH_SEED
    q = doc["verdict"]["qualification"]["variants"]["idle"]
    assert q["runs"] == 1 and q["collisions"] == 1 and 0 < q["wilson_low"] < q["wilson_high"] == 1.0
    (episode,) = doc["figures"]["episodes"]
    assert episode["crashed"] and episode["n_flags"] == len(episode["flags"]) > 0
    assert doc["figures"]["outcomes"]["recall"]["count"] == 1
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("<figure id='fig-") == 2 and "data:image/png;base64," in html
    verify_rrd(rrd)
    again = _cli("report", str(out))                     # the figures re-drawn from report.json alone
    assert again.returncode == 0, again.stderr


def test_the_trace_holds_the_other_vehicles_per_decision() -> None:
    episode = he.run_episode(SHORT, 0)
    vehicles = episode.trace["vehicles"]
    assert len(vehicles) == episode.steps and all(len(v) > 0 and all(len(b) == 5 for b in v) for v in vehicles)


def test_a_campaign_sweeps_seeds_and_densities(tmp_path: Path) -> None:
    from rapq_verify.kinds import kind_named
    from rapq_verify.schemas import check_campaign_report

    spec = tmp_path / "density.toml"
    spec.write_text('name = "density"\ndescription = "two densities"\nscenario = "highway-env"\nfirst_seed = 0\n'
                    'seeds = 2\nconfidence = 0.95\n\n[sweep]\n"highway_env.vehicles_density" = [1.0, 2.0]\n'
                    '"highway_env.duration_s" = [1.0]\n', encoding="utf-8")
    done = _cli("campaign", str(spec), "--out", str(tmp_path / "c"))
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "c" / "report.json").read_text(encoding="utf-8"))
    check_campaign_report("report.json", report)
    assert report["scenario_kind"] == "highway-env" and report["n_runs"] == 4
    assert "crash rate" in done.stdout
    rows = (tmp_path / "c" / "runs.csv").read_text(encoding="utf-8").splitlines()
    assert len(rows) == 5 and "exposure_s" in rows[0]
    part = kind_named("highway-env").campaign
    for path in sorted((tmp_path / "c" / "runs").rglob("*.json")):
        record = json.loads(path.read_text(encoding="utf-8"))
        if "crashed" in record:
            assert part.check_record(record) is None, path
