"""From a model of the road ahead to the arrays of its Bellman operator.

Two kinds of model are solved:

* :class:`~rapq_verify.mdp.LocalMDP`: the exact model; cost moments come in closed
  form from the reward distributions (:meth:`RewardModel.log_mgf_table`);
* :class:`PreviewSamples`: the paper's Algorithm 1, ``N_l`` imagined next states and
  costs per ``(s, a)`` drawn from the preview; the empirical distribution replaces
  :math:`\\bar P` and the reward law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..mdp import LocalMDP
from ..safety import SafetyState
from ._kernel import Kernel, Variant, build_kernel

__all__ = ["PreviewSamples", "draw_preview_samples", "kernel_of"]


@dataclass(frozen=True, slots=True)
class PreviewSamples:
    """Imagined samples of Algorithm 1 for every ``(s, a)``.

    Attributes
    ----------
    mdp : LocalMDP
        The model the samples were drawn from (its terminal states, discount, grid).
    next_state : ndarray of int, shape (S, A, N)
    exits : ndarray of bool, shape (S, A, N)
        Sample left the grid (no cost, run ends).
    cost : ndarray of float, shape (S, A, N)
        Sampled immediate costs :math:`\\bar R(s, s', a)`.
    seed : int or None
        Seed of the generator, when it was created from one.
    """

    mdp: LocalMDP
    next_state: np.ndarray
    exits: np.ndarray
    cost: np.ndarray
    seed: int | None

    @property
    def n_samples(self) -> int:
        return self.next_state.shape[2]


def draw_preview_samples(mdp: LocalMDP, n_samples: int, rng: np.random.Generator | int) -> PreviewSamples:
    """Draw ``n_samples`` next states and costs per ``(s, a)`` (Algorithm 1, data collection).

    Vectorised over all state-action pairs: next states by inverse-CDF of
    :math:`\\bar P(\\cdot\\mid s, a)`, then costs from the distribution of each sample's
    next safety state.

    Parameters
    ----------
    rng : numpy.random.Generator or int
        The generator, or a seed for ``numpy.random.default_rng``.
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ConfigError("n_samples", n_samples, "a positive integer number of samples per (s, a)")
    seed = None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        seed = int(rng)
        rng = np.random.default_rng(seed)
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", rng, "a numpy.random.Generator or an integer seed")
    tr = mdp.transitions
    cdf = np.cumsum(tr.prob, axis=2)
    cdf[:, :, -1] = 1.0
    u = rng.random((mdp.n_states, mdp.n_actions, int(n_samples)))
    pick = (u[..., None] >= cdf[:, :, None, :]).sum(axis=3)
    pick = np.minimum(pick, tr.prob.shape[2] - 1)
    nxt = np.take_along_axis(tr.next_state, pick, axis=2)
    exits = np.take_along_axis(tr.exits, pick, axis=2)
    # every swept cell of the sampled outcome draws its own cost, discounted by its delay
    delay = np.take_along_axis(tr.sweep_delay, pick[..., None], axis=2)
    zone = np.where(delay >= 0, np.take_along_axis(mdp.swept_safety, pick[..., None], axis=2), -1)
    cell_cost = np.zeros(zone.shape)
    for state in SafetyState:
        mask = zone == state.code
        count = int(mask.sum())
        if count:
            cell_cost[mask] = mdp.rewards.distribution(state).sample(rng, count)
    cost = (cell_cost * mdp.gamma ** np.maximum(delay, 0)).sum(axis=3)
    return PreviewSamples(mdp=mdp, next_state=nxt, exits=exits, cost=cost, seed=seed)


def swept_cost_moments(mdp: LocalMDP, scales: tuple[float, ...]) -> tuple[list[np.ndarray], np.ndarray]:
    """Cost moments of every successor entry ``(s, a, k)`` from the cells it sweeps.

    The cost of an entry is :math:`C = \\sum_j \\gamma^{d_j} R_j` over its swept cells
    (:attr:`Transitions.sweep_state`, delays :math:`d_j`), the :math:`R_j` independent
    with the law of their cell's safety state. Returns
    :math:`\\log\\mathbb{E}e^{tC} = \\sum_j \\log\\mathbb{E}e^{t\\gamma^{d_j}R_j}` for each
    ``t`` in ``scales``, and :math:`\\mathbb{E}C`, each of shape (S, A, K). For the
    paper's one-cell moves this is the landing cell's moment (0 for an exit).
    Raises OverflowError when a moment overflows.
    """
    tr = mdp.transitions
    used = tr.sweep_delay >= 0
    delay = np.maximum(tr.sweep_delay, 0)
    zone = mdp.swept_safety
    factors = [float(mdp.gamma) ** d for d in range(int(tr.steps.max()))]     # Python floats: overflow raises
    logmgf = []
    for t in scales:
        table = np.stack([mdp.rewards.log_mgf_table(float(t) * f) for f in factors])        # (D, Z)
        logmgf.append(np.where(used, table[delay, zone], 0.0).sum(axis=3))
    mean = np.where(used, np.array(factors)[delay] * mdp.rewards.mean_table()[zone], 0.0).sum(axis=3)
    return logmgf, mean


def kernel_of(model: LocalMDP | PreviewSamples, alpha: float, variant: Variant) -> Kernel:
    """The operator arrays of ``model`` for risk factor ``alpha`` and ``variant``."""
    if isinstance(model, PreviewSamples):
        mdp = model.mdp
        nxt, exits = model.next_state, model.exits
        prob = np.full(nxt.shape, 1.0 / model.n_samples)
        cost = np.where(exits, 0.0, model.cost)
        with np.errstate(over="ignore"):
            lm_a, lm_ag, mean = alpha * cost, alpha * mdp.gamma * cost, cost
    elif isinstance(model, LocalMDP):
        mdp = model
        tr = mdp.transitions
        nxt, exits, prob = tr.next_state, tr.exits, tr.prob
        try:
            (lm_a, lm_ag), mean = swept_cost_moments(mdp, (alpha, alpha * mdp.gamma))
        except OverflowError:
            lm_a = lm_ag = np.full(prob.shape, np.inf)
            mean = np.zeros(prob.shape)
    else:
        raise ConfigError("model", type(model).__name__, "a LocalMDP or PreviewSamples")
    if not (np.all(np.isfinite(lm_a)) and np.all(np.isfinite(lm_ag))):
        raise ConfigError("alpha", alpha, "a risk factor for which log E exp(alpha R) of every cost is a finite "
                                          "double (alpha times the largest cost far below 1e308)")
    cont = (prob > 0) & ~exits & ~mdp.terminal[nxt]
    return build_kernel(nxt, cont, prob, logmgf_alpha=lm_a, logmgf_alpha_gamma=lm_ag, mean_cost=mean,
                        terminal=mdp.terminal, alpha=alpha, gamma=mdp.gamma, variant=variant,
                        horizon=mdp.horizon, steps=mdp.transitions.steps)
