"""Benchmark of the reach package: offline build, cached load, online propagation, chain vs Monte Carlo.

Run: ``.venv/bin/python bench/reach.py``. Prints medians of repeated runs; nothing is
asserted. The cache timings use a temporary directory that is removed afterwards.

Chain vs Monte Carlo at equal accuracy: a Monte Carlo run with ``N_REF`` samples is the
reference. The chain's accuracy is its L1 disagreement with the reference (joint
(hypothesis, state cell) interval distributions, mean over the 18 steps). The smallest
power-of-two sample count whose Monte Carlo estimate is at least as accurate (mean over
``N_SEEDS`` seeds) is timed against the chain's online propagation of the same model.
"""

from __future__ import annotations

import tempfile

from _bench import median_s  # first: keeps bench/ off sys.path, so `import reach` is the package

import numpy as np  # noqa: E402

from reach import (  # noqa: E402
    PredictionSettings,
    RoadGrid,
    StatePartition,
    build_participant_chains,
    build_transition_matrices,
    collision_probability,
    l1_disagreement,
    load_transition_matrices,
    occupancy,
    predict,
    save_transition_matrices,
    simulate_monte_carlo,
    t_intersection,
)

N_REF = 400_000
N_SEEDS = 5
N_MC_AGREEMENT = 100_000


def row(label: str, value: str, note: str = "") -> None:
    print(f"| {label:<58} | {value:>12} | {note:<44} |")


def main() -> None:
    scenario = t_intersection(p_turn_right=0.5, p_turn_left=0.5)
    settings = PredictionSettings()
    print("reach benchmark: T-intersection participants, 40 x 10 cells x 6 inputs, 18 steps of 0.5 s\n")
    print(f"| {'quantity (median)':<58} | {'value':>12} | {'note':<44} |")
    print(f"|{'-' * 60}|{'-' * 14}|{'-' * 46}|")

    spec = settings.transition_spec(scenario.side_car.model)
    row("offline build Phi(T), Phi([0,T]), simulation (car)", f"{1e3 * median_s(lambda: build_transition_matrices(spec), 7):.1f} ms",
        "5x5 states x 5 inputs per cell; target <= 2 s")
    over = PredictionSettings(method="overapprox").transition_spec(scenario.side_car.model)
    row("offline build, over-approximation (car)", f"{1e3 * median_s(lambda: build_transition_matrices(over), 7):.1f} ms", "")
    for part in scenario.participants:
        row(f"offline chains incl. driver Gamma ({part.name}, {len(part.hypotheses)} path(s))",
            f"{1e3 * median_s(lambda: build_participant_chains(part, settings), 5):.1f} ms", "")

    matrices = build_transition_matrices(spec)
    with tempfile.TemporaryDirectory() as cache:
        save_transition_matrices(matrices, cache)
        load = median_s(lambda: load_transition_matrices(spec, cache_dir=cache), 21)
    row("cached load of the matrices (npz)", f"{1e3 * load:.2f} ms", "target <= 20 ms")

    chains = {p.name: build_participant_chains(p, settings) for p in scenario.participants}
    online = {}
    for part in scenario.participants:
        online[part.name] = median_s(lambda: predict(part, settings, chains[part.name]), 51)
        row(f"online propagation, 18 steps ({part.name})", f"{1e3 * online[part.name]:.2f} ms",
            f"{len(part.hypotheses)} hypothesis(es); target <= 5 ms each")
    preds = [predict(p, settings, chains[p.name]) for p in scenario.participants]
    highway = RoadGrid((-8.0, -8.0 + 16.0), (0.0, 203.0), 2.0, 3.5)
    row("occupancy on a 8 x 58 grid along the main road (both)",
        f"{1e3 * median_s(lambda: [occupancy(p, highway) for p in preds], 11):.2f} ms", "incl. swept-region indicator")
    grid = scenario.ego_grid
    ego_regions = grid.body_regions(scenario.ego_body)
    p_ego = np.zeros((settings.n_steps, grid.n_d * grid.n_s))
    p_ego[np.arange(settings.n_steps), grid.n_s + np.arange(settings.n_steps) * 2] = 1.0
    row("collision probability, ego path grid (both)",
        f"{1e3 * median_s(lambda: collision_probability(ego_regions, p_ego, preds), 11):.2f} ms", "incl. intersection indicator")

    print("\nchain vs Monte Carlo at equal accuracy (reference: Monte Carlo with "
          f"{N_REF:,} samples; accuracy = mean L1 per step)\n")
    print(f"| {'participant':<11} | {'cells':<12} | {'chain L1':>8} | {'chain ms':>8} | {'MC N':>7} | {'MC L1':>6} | {'MC ms':>8} | {'MC/chain':>8} |")
    print(f"|{'-' * 13}|{'-' * 14}|{'-' * 10}|{'-' * 10}|{'-' * 9}|{'-' * 8}|{'-' * 10}|{'-' * 10}|")
    for ds, dv in ((5.0, 2.0), (2.5, 1.0)):
        st = PredictionSettings(partition=StatePartition(ds_m=ds, dv_mps=dv))
        for part in scenario.participants:
            ch = build_participant_chains(part, st)
            chain = predict(part, st, ch)
            ref = simulate_monte_carlo(part, st, N_REF, 99)
            chain_err = float(l1_disagreement(chain, ref).mean())
            t_chain = median_s(lambda: predict(part, st, ch), 21)
            n, mc_err = 4, np.inf
            while mc_err > chain_err and n < N_REF // 4:
                n *= 2
                mc_err = float(np.mean([l1_disagreement(simulate_monte_carlo(part, st, n, s), ref).mean() for s in range(N_SEEDS)]))
            t_mc = median_s(lambda: simulate_monte_carlo(part, st, n, 0), 11)
            print(f"| {part.name:<11} | {f'{ds:g}m x {dv:g}m/s':<12} | {chain_err:>8.3f} | {1e3 * t_chain:>8.2f} | {n:>7} | "
                  f"{mc_err:>6.3f} | {1e3 * t_mc:>8.2f} | {t_mc / t_chain:>8.2f} |")

    print(f"\nL1 disagreement per time step, chain vs Monte Carlo ({N_MC_AGREEMENT:,} samples, seed 2026), "
          "default 5 m x 2 m cells, interval distributions [t_k, t_k+1]:")
    for part in scenario.participants:
        chain = predict(part, settings, chains[part.name])
        mc = simulate_monte_carlo(part, settings, N_MC_AGREEMENT, 2026)
        print(f"  {part.name:<9}", " ".join(f"{x:.3f}" for x in l1_disagreement(chain, mc)))
    fine = PredictionSettings(partition=StatePartition(ds_m=1.25, dv_mps=0.5))
    print("same on 1.25 m x 0.5 m/s cells:")
    for part in scenario.participants:
        chain = predict(part, fine)
        mc = simulate_monte_carlo(part, fine, N_MC_AGREEMENT, 2026)
        print(f"  {part.name:<9}", " ".join(f"{x:.3f}" for x in l1_disagreement(chain, mc)))


if __name__ == "__main__":
    main()
