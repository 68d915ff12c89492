"""Monte Carlo simulation of the participants' stochastic model: the independent reference.

The simulated model is the continuous one that the Markov chain abstracts: the state
``(s, v)`` evolves by the exact dynamics under an input ``u`` that is drawn uniformly
from the current input cell and held over the step; after each step the next input cell
is drawn from the driver's ``Gamma`` column of the current input cell, evaluated at the
continuous state (not at a cell centre). The initial state is uniform on the
participant's initial box, the initial input cell drawn from ``p_input0``, the path
hypothesis from the hypothesis weights. Occupancy statistics use the same instants as
``Phi([0, T])`` (``j T / n_substeps``, ``j = 0..n_substeps``), so both methods estimate the
same quantities.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from reach._validate import check_count
from reach.errors import ReachConfigError
from reach.prediction import HypothesisPrediction, Participant, PathHypothesis, Prediction, PredictionSettings

__all__ = ["simulated_trajectories", "simulate_monte_carlo", "l1_disagreement"]


def _histogram(cells: NDArray[np.int64], n: int, n_total: int) -> NDArray[np.float64]:
    return np.bincount(cells.ravel(), minlength=n) / n_total


def simulated_trajectories(
    participant: Participant, settings: PredictionSettings, n_samples: int, seed: int
) -> Iterator[tuple[PathHypothesis, int, NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]]:
    """Simulate ``n_samples`` trajectories (vectorised over samples), one step at a time.

    Yields, for every hypothesis (in order, with its multinomial share of the samples, also
    when that share is zero) and step ``k``: ``(hypothesis, k, s, v, gone)`` with ``s``,
    ``v`` of shape ``(n_substeps + 1, m)`` at the instants ``t_k + j T / n_substeps`` and
    ``gone`` True where a sample has left the partition's position range (at that instant
    or before). Before the first step of each hypothesis it yields ``k = -1`` with the
    initial states (one instant).

    Parameters
    ----------
    participant : Participant
    settings : PredictionSettings
    n_samples : int
        Number of trajectories (all hypotheses together).
    seed : int
        Seed of the ``np.random.Generator``.
    """
    participant.check_against(settings)
    n_samples = check_count("n_samples", n_samples)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ReachConfigError("seed", seed, "an integer")
    rng = np.random.default_rng(seed)
    part, inputs, model, driver = settings.partition, settings.inputs, participant.model, participant.driver
    free, restricted = driver.free_and_restricted(inputs)
    weights = np.array([h.p_weight for h in participant.hypotheses])
    counts = rng.multinomial(n_samples, weights)
    times = settings.dt_s * np.arange(settings.n_substeps + 1) / settings.n_substeps
    u_edges = inputs.edges
    p_input0 = participant.input_distribution()
    for h, m in zip(participant.hypotheses, counts, strict=True):
        s = rng.uniform(*participant.initial_s_m, size=m)
        v = rng.uniform(*participant.initial_v_mps, size=m)
        alpha = rng.choice(inputs.n_u, size=m, p=p_input0)
        upper = settings.conventions == "cora"
        gone = part.cell_of(s, v, upper) == part.outside
        yield h, -1, s[None], v[None], gone[None]
        for k in range(settings.n_steps):
            u = rng.uniform(u_edges[alpha], u_edges[alpha + 1])
            s_t, v_t = model.trajectory(s, v, u, times)
            gone_t = gone[None] | (part.cell_of(s_t, v_t, upper) == part.outside)
            yield h, k, s_t, v_t, gone_t
            s, v = s_t[-1], v_t[-1]
            gone = gone_t[-1]
            p_r = driver.p_restricted(h.path, s, v)
            column = (1.0 - p_r)[:, None] * free[:, alpha].T + p_r[:, None] * restricted[:, alpha].T
            cum = np.cumsum(column, axis=1)
            draw = rng.random(m)[:, None] * cum[:, -1:]
            alpha = np.minimum((draw >= cum).sum(axis=1), inputs.n_u - 1)


def simulate_monte_carlo(
    participant: Participant, settings: PredictionSettings, n_samples: int, seed: int
) -> Prediction:
    """Simulate ``n_samples`` trajectories (vectorised over samples) and bin them into the state cells.

    Parameters
    ----------
    participant : Participant
    settings : PredictionSettings
        Step, horizon and the cells used for binning and for the driver's input sets.
    n_samples : int
        Number of trajectories (all hypotheses together).
    seed : int
        Seed of the ``np.random.Generator`` (recorded in the result).

    Returns
    -------
    Prediction
        ``method = "monte_carlo"``; each hypothesis' distributions are conditional on the
        hypothesis (all zero if it drew no sample) and ``p_weight`` is its share of the
        samples. ``pruned_mass`` is zero.
    """
    part = settings.partition
    n = part.n_cells + 1
    upper = settings.conventions == "cora"
    first = 1 if upper else 0  # CORA's time interval: the instants T/n .. T
    out = []
    for h, k, s_t, v_t, gone in simulated_trajectories(participant, settings, n_samples, seed):
        m = s_t.shape[1]
        cells = np.where(gone, part.outside, part.cell_of(s_t, v_t, upper))
        if k < 0:
            p_time = np.zeros((settings.n_steps + 1, n))
            p_interval = np.zeros((settings.n_steps, n))
            if m > 0:
                p_time[0] = _histogram(part.cell_of(s_t[0], v_t[0], upper), n, m)
            continue
        if m > 0:
            p_interval[k] = _histogram(cells[first:], n, cells[first:].size)
            p_time[k + 1] = _histogram(cells[-1], n, m)
        if k == settings.n_steps - 1:
            out.append(HypothesisPrediction(h, m / n_samples, p_time, p_interval, np.zeros(settings.n_steps)))
    return Prediction(participant, settings, tuple(out), method="monte_carlo", n_samples=n_samples, seed=int(seed))


def l1_disagreement(
    a: Prediction, b: Prediction, kind: Literal["time", "interval"] = "interval"
) -> NDArray[np.float64]:
    """L1 distance per time step between two predictions' joint (hypothesis, cell) distributions.

    .. math:: e_k = \\sum_{h, i} |w^a_h p^a_h(k, i) - w^b_h p^b_h(k, i)|  \\in [0, 2]

    Both predictions must use the same participant hypotheses and partition.

    Parameters
    ----------
    a, b : Prediction
        E.g. the Markov chain's and the Monte Carlo simulator's prediction.
    kind : {"interval", "time"}
        Compare the interval distributions (``n_steps`` values) or the time points
        (``n_steps + 1`` values).

    Returns
    -------
    ndarray
        ``e_k`` per step.
    """
    if a.settings.partition != b.settings.partition or len(a.hypotheses) != len(b.hypotheses):
        raise ReachConfigError("b", b.settings.partition, "a prediction on the same partition and hypotheses")
    ja, jb = a.joint(kind), b.joint(kind)
    if ja.shape != jb.shape:
        raise ReachConfigError("b", jb.shape, f"distributions of shape {ja.shape}")
    return np.abs(ja - jb).sum(axis=1)
