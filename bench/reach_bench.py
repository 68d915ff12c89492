"""Benchmark of the reach package: accuracy and speed of the chain, the sound bound, the cache, Monte Carlo.

Run: ``.venv/bin/python bench/reach_bench.py [chain] [bound] [sources] [conventions] [cache]`` (all sections by default). Prints medians of repeated runs and ratios against
baselines measured in the same run; nothing is asserted. The cache timings use a temporary
directory that is removed afterwards.

Per participant and resolution (the T-intersection, 18 steps of 0.5 s):

- ``L1``: mean over the steps of the L1 distance between the chain's estimate and a Monte
  Carlo reference (``N_REF`` samples; joint (hypothesis, state cell) interval distributions);
- build (offline matrices) and online propagation times (median);
- Monte Carlo at equal accuracy: the smallest power-of-two sample count whose estimate is at
  least as close to the reference (mean over ``N_SEEDS`` seeds), and its time;
- the footprint collision probability (ego at 16 m/s on its path): the interval sum of the
  estimate, of the sound upper bound (``reach.reach_tube``) and of Monte Carlo, the bound's
  coverage (share of intervals with ``upper_bound >= `` the Monte Carlo 99.9% limit) and time;
- the side car's bound with exact positions (Monte Carlo samples against the contact table):
  the excess of the spatial enclosure alone, apart from the tube's widths.
"""

from __future__ import annotations

import sys
import tempfile

from _bench import median_s  # first: keeps bench/ off sys.path, so `import reach` is the package

import numpy as np

from reach import (
    EgoTrajectory,
    Participant,
    PredictionSettings,
    StatePartition,
    TubeSettings,
    build_participant_chains,
    build_transition_matrices,
    collision_estimate,
    collision_upper_bound,
    contact_table,
    l1_disagreement,
    load_transition_matrices,
    monte_carlo_collision,
    predict,
    reach_tube,
    save_transition_matrices,
    simulate_monte_carlo,
    t_intersection,
)
from reach.bound import ReachTube
from reach.prediction import ParticipantChain, Prediction
from reach.transitions import Conventions, TransitionMatrices, TransitionSpec

N_REF = 200_000
N_SEEDS = 3
N_MC_COLLISION = 100_000
CONVENTIONS: tuple[Conventions, ...] = ("default", "cora")
SECTIONS = ("chain", "bound", "sources", "conventions", "cache")
RESOLUTIONS = ((5.0, 2.0), (2.5, 1.0), (1.25, 0.5), (1.25, 0.25))
TUBES = {
    "quantile, 1 sub-strip": TubeSettings(coupling="quantile", lateral_splits=1),  # the former default
    "quantile": TubeSettings(coupling="quantile"),
    "per_cell": TubeSettings(),  # the default
    "per_cell, 0.5 m x 0.1 m/s quanta": TubeSettings(s_quantum_m=0.5, v_quantum_mps=0.1),
}


def contact_table_only(participant: Participant, settings: PredictionSettings, ego: EgoTrajectory,
                       tube_settings: TubeSettings, n_samples: int, seed: int) -> float:
    """Interval sum of the bound with exact positions: Monte Carlo samples tested against the contact table.

    Each sample counts at an instant when the table flags its position bin and lateral sub-strip,
    so the ratio to Monte Carlo is the excess of the spatial enclosure alone (bins, strips,
    contact margin), without the tube's widths.
    """
    import dataclasses

    from reach.montecarlo import simulated_trajectories

    sub = dataclasses.replace(settings, n_steps=1)
    tube = dataclasses.replace(reach_tube(participant, sub, tube_settings), settings=settings)
    tables = {h.name: contact_table(tube, h.path, ego) for h in participant.hypotheses}
    edges = tube.bin_edges_m
    _, _, p_sub = tube.lateral_cells()
    rng = np.random.default_rng([seed, 1])
    n_sub = settings.n_substeps
    n_inst = settings.n_steps * n_sub + 1
    hit = np.zeros((n_samples, n_inst), dtype=bool)
    row = 0
    for h, k, s_t, _, gone in simulated_trajectories(participant, settings, n_samples, seed):
        if k < 0:
            continue
        if k == 0:
            strip = rng.choice(p_sub.size, size=s_t.shape[1], p=p_sub)
            rows = slice(row, row + s_t.shape[1])
            row += s_t.shape[1]
        b = np.clip(np.searchsorted(edges, s_t, side="right") - 1, 0, edges.size - 2)
        for j in range(n_sub + 1):
            hit[rows, k * n_sub + j] |= tables[h.name][k * n_sub + j, b[j], strip] & ~gone[j]
    idx = np.arange(settings.n_steps)[:, None] * n_sub + np.arange(n_sub + 1)[None, :]
    return float(hit[:, idx].mean(axis=2).mean(axis=0).sum())


def main(sections: tuple[str, ...] = SECTIONS) -> None:
    """Run the named sections (all by default) and print their tables."""
    scenario = t_intersection(p_turn_right=0.5, p_turn_left=0.5)
    base = PredictionSettings()
    t = np.linspace(0.0, base.n_steps * base.dt_s, 91)
    ego = EgoTrajectory.along_path(scenario.ego_path, t, 16.0 * t, scenario.ego_body)
    mc_collision = {p.name: monte_carlo_collision(p, base, ego, N_MC_COLLISION, 2026) for p in scenario.participants}

    if "chain" in sections:
        print("reach benchmark: T-intersection participants, 6 inputs, 18 steps of 0.5 s\n")
        print(f"chain vs Monte Carlo (reference {N_REF:,} samples; L1 = mean per step) and at equal accuracy\n")
        print(f"| {'participant':<11} | {'cells':<13} | {'L1':>6} | {'build ms':>8} | {'chain ms':>8} | {'MC N':>7} | "
              f"{'MC L1':>6} | {'MC ms':>8} | {'MC/chain':>8} | {'P_c est':>7} | {'P_c MC':>7} |")
        print("|" + "|".join("-" * (w + 2) for w in (11, 13, 6, 8, 8, 7, 6, 8, 8, 7, 7)) + "|")
        for ds, dv in RESOLUTIONS:
            st = PredictionSettings(partition=StatePartition(ds_m=ds, dv_mps=dv))
            for part in scenario.participants:
                spec = st.transition_spec(part.model)

                def build_matrices(spec: TransitionSpec = spec) -> TransitionMatrices:
                    return build_transition_matrices(spec)

                t_build = median_s(build_matrices, 3)
                ch = build_participant_chains(part, st, build_transition_matrices(spec))
                chain = predict(part, st, ch)
                ref = simulate_monte_carlo(part, st, N_REF, 99)
                chain_err = float(l1_disagreement(chain, ref).mean())

                def chain_prediction(part: Participant = part, st: PredictionSettings = st,
                                     ch: tuple[ParticipantChain, ...] = ch) -> Prediction:
                    return predict(part, st, ch)

                t_chain = median_s(chain_prediction, 11)
                n, mc_err = 4, np.inf
                while mc_err > chain_err and n < N_REF // 4:
                    n *= 2
                    mc_err = float(np.mean([l1_disagreement(simulate_monte_carlo(part, st, n, s), ref).mean()
                                            for s in range(N_SEEDS)]))

                def monte_carlo(part: Participant = part, st: PredictionSettings = st, n: int = n) -> Prediction:
                    return simulate_monte_carlo(part, st, n, 0)

                t_mc = median_s(monte_carlo, 5)
                est = collision_estimate(part, st, ch, ego)[1].sum()
                print(f"| {part.name:<11} | {f'{ds:g} m x {dv:g} m/s':<13} | {chain_err:>6.3f} | {1e3 * t_build:>8.1f} | "
                      f"{1e3 * t_chain:>8.2f} | {n:>7} | {mc_err:>6.3f} | {1e3 * t_mc:>8.2f} | {t_mc / t_chain:>8.2f} | "
                      f"{est:>7.4f} | {mc_collision[part.name].interval.sum():>7.4f} |")

    if "bound" in sections:
        print(f"\nsound upper bound of the footprint collision probability (ego 16 m/s; Monte Carlo {N_MC_COLLISION:,}, "
              "interval sums; coverage = intervals with upper_bound >= Monte Carlo 99.9% limit)\n")
        print(f"| {'participant':<11} | {'tube':<33} | {'ub sum':>7} | {'MC sum':>7} | {'ub/MC':>7} | {'coverage':>8} | "
              f"{'tube s':>7} | {'boxes':>7} |")
        print("|" + "|".join("-" * (w + 2) for w in (11, 33, 7, 7, 7, 8, 7, 7)) + "|")
        for name, ts in TUBES.items():
            for part in scenario.participants:
                def tube_of(part: Participant = part, ts: TubeSettings = ts) -> ReachTube:
                    return reach_tube(part, base, ts)

                t_tube = median_s(tube_of, 1, warm_up=False)
                tube = reach_tube(part, base, ts)
                ub = collision_upper_bound(tube, ego)[1]
                mc = mc_collision[part.name]
                cover = float(np.mean(ub >= mc.interval_upper_confidence(0.999) - 1e-12))
                ratio = ub.sum() / mc.interval.sum() if mc.interval.sum() > 0 else np.inf
                print(f"| {part.name:<11} | {name:<33} | {ub.sum():>7.3f} | {mc.interval.sum():>7.4f} | {ratio:>7.1f} | "
                      f"{cover:>8.2f} | {t_tube:>7.1f} | {max(h.n_boxes.max() for h in tube.hypotheses):>7} |")

    if "sources" in sections:
        print("\nwhere the side car's bound comes from: the contact table alone (exact Monte Carlo positions, "
              f"{N_MC_COLLISION:,} samples, tested against the flagged bins and sub-strips)\n")
        car, mc_sum = scenario.side_car, mc_collision["side_car"].interval.sum()
        for n_lat in (1, 4):
            for bin_m in (0.25, 0.1):
                ts = TubeSettings(bin_m=bin_m, lateral_splits=n_lat)
                alone = contact_table_only(car, base, ego, ts, N_MC_COLLISION, 2026)
                print(f"  bins {bin_m:g} m, {n_lat} sub-strip(s): {alone:.4f} = {alone / mc_sum:.2f} x Monte Carlo")

    if "conventions" in sections:
        print("\nconventions: L1 per step of the chain's interval distributions vs Monte Carlo of the same conventions "
              f"({N_REF:,} samples), default 5 m x 2 m/s cells\n")
        for conventions in CONVENTIONS:
            scene = t_intersection(conventions=conventions)
            st = PredictionSettings(conventions=conventions)
            errs = [float(l1_disagreement(predict(p, st), simulate_monte_carlo(p, st, N_REF, 7)).mean())
                    for p in scene.participants]
            print(f"  {conventions:<8} bicycle {errs[0]:.3f}   side_car {errs[1]:.3f}")
        print("same scenario (default participants), only the time-interval instants and cells differ:")
        for conventions in CONVENTIONS:
            st = PredictionSettings(conventions=conventions)
            errs = [float(l1_disagreement(predict(p, st), simulate_monte_carlo(p, st, N_REF, 7)).mean())
                    for p in scenario.participants]
            print(f"  {conventions:<8} bicycle {errs[0]:.3f}   side_car {errs[1]:.3f}")

    if "cache" in sections:
        spec = base.transition_spec(scenario.side_car.model)
        matrices = build_transition_matrices(spec)
        with tempfile.TemporaryDirectory() as cache:
            save_transition_matrices(matrices, cache)
            load = median_s(lambda: load_transition_matrices(spec, cache_dir=cache), 11)
        build = median_s(lambda: build_transition_matrices(spec), 11)
        print(f"\ncached load with verification (digests, invariance, rebuilt columns): {1e3 * load:.1f} ms; "
              f"build: {1e3 * build:.1f} ms (load/build {load / build:.2f}); default cells, car")


if __name__ == "__main__":
    main(tuple(sys.argv[1:]) or SECTIONS)
