"""Example 2 judged against the oracle of "a safe overtaking exists", and the judgement's own power.

The judged properties (:func:`judged_failures`) read a run the way the oracle reads its
candidates (``OvertakingOracle.judge_run``: Monte Carlo of the participants' own models,
independent of the planner's RAU). Where the oracle finds a safe overtaking and the way is
clear, the planner must gain ground on never-overtake; where it finds none, the planner must
not overtake; everywhere, its run must keep the Monte Carlo collision probability's upper
bound at or below ``tau_p``. Stub policies in the planner's place must fail them.
"""

from __future__ import annotations

import pytest

from rapq_verify.overtaking import OvertakingConfig, OvertakingResult, PolicyRun, build_overtaking, run_overtaking

from .overtaking_oracle import OracleSettings, OracleVerdict, OvertakingOracle

# (side car's initial position [m], right-turn weight): two where a safe overtaking exists
# and the car is out of the way (left-turners), two where none exists (right-turners due in
# the overtaking lane; the first is the paper's scenario)
EXISTS = ((55.0, 0.0), (175.0, 0.0))
NONE = ((35.0, 0.5), (95.0, 0.5))
GAIN_M = 20.0


@pytest.fixture(scope="module")
def oracle() -> OvertakingOracle:
    return OvertakingOracle(OvertakingConfig(), OracleSettings(n_samples=2000, start_step_s=0.1))


@pytest.fixture(scope="module")
def variants(oracle: OvertakingOracle) -> dict[tuple[float, float], tuple[OracleVerdict, OvertakingResult]]:
    out = {}
    for s0, w in EXISTS + NONE:
        verdict = oracle.verdicts(s0, (w,))[0]
        out[(s0, w)] = verdict, run_overtaking(build_overtaking(oracle.variant_config(s0, w)))
    return out


def judged_failures(oracle: OvertakingOracle, s0: float, w: float, verdict: OracleVerdict, run: PolicyRun,
                    never: PolicyRun) -> list[str]:
    """What a run of the variant ``(s0, w)`` fails of the judged properties (empty: passes)."""
    judged = oracle.judge_run(s0, w, run.times_s, run.s_m, run.d_m)
    failures = []
    if judged.p_upper > oracle.tau_p:
        failures.append(f"Monte Carlo collision probability up to {judged.p_max:.4f} (upper bound "
                        f"{judged.p_upper:.4f}) above tau_p = {oracle.tau_p:g}")
    if verdict.decision == "exists" and run.progress_m < never.progress_m + GAIN_M:
        failures.append(f"a safe overtaking exists but the run gains {run.progress_m - never.progress_m:.1f} m "
                        f"on never-overtake (< {GAIN_M:g} m)")
    if verdict.decision == "none" and judged.overtakes:
        failures.append("overtakes although no safe overtaking exists")
    return failures


def test_the_oracle_decides_the_chosen_variants(variants) -> None:
    for key in EXISTS:
        assert variants[key][0].decision == "exists", key
    for key in NONE:
        assert variants[key][0].decision == "none", key


@pytest.mark.parametrize("key", EXISTS + NONE)
def test_the_planner_has_the_judged_properties(oracle, variants, key) -> None:
    verdict, result = variants[key]
    assert judged_failures(oracle, key[0], key[1], verdict, result.runs["planner"], result.runs["never_overtake"]) == []


def test_a_never_overtake_stub_fails_the_judged_properties(oracle, variants) -> None:
    failed = [key for key in EXISTS
              if judged_failures(oracle, *key, variants[key][0], variants[key][1].runs["never_overtake"],
                                 variants[key][1].runs["never_overtake"])]
    assert failed == list(EXISTS)


def test_an_always_overtake_stub_fails_the_judged_properties(oracle, variants) -> None:
    failed = [key for key in NONE
              if judged_failures(oracle, *key, variants[key][0], variants[key][1].runs["always_overtake"],
                                 variants[key][1].runs["never_overtake"])]
    assert failed == list(NONE)
