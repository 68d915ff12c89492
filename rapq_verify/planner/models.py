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
from scipy.special import logsumexp

from ..errors import ConfigError
from ..mdp import _HAZARD_OF_CODE, LocalMDP, Transitions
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
        Sample left the grid (the run ends; it pays what it swept inside).
    outcome : ndarray of int, shape (S, A, N)
        Which successor entry ``k`` of :attr:`Transitions.next_state` each sample is.
    column_cost : ndarray of float, shape (S, A, N, D)
        Sampled undiscounted cost of each column ``d`` of the sample's move (``D`` the
        longest manoeuvre; one column for the paper's one-cell moves).
    seed : int or None
        Seed of the generator, when it was created from one.
    """

    mdp: LocalMDP
    next_state: np.ndarray
    exits: np.ndarray
    outcome: np.ndarray
    column_cost: np.ndarray
    seed: int | None

    @property
    def n_samples(self) -> int:
        return self.next_state.shape[2]

    @property
    def cost(self) -> np.ndarray:
        """Sampled discounted cost of each sample, :math:`\\sum_d \\gamma^d c_d`, shape (S, A, N)."""
        return self.column_cost @ _column_discounts(self.mdp, self.column_cost.shape[3])


def _column_discounts(mdp: LocalMDP, n_columns: int) -> np.ndarray:
    return _column_discounts_of(float(mdp.gamma), n_columns)


def _column_discounts_of(gamma: float, n_columns: int) -> np.ndarray:
    return gamma ** np.arange(n_columns, dtype=float)


def draw_preview_samples(mdp: LocalMDP, n_samples: int, rng: np.random.Generator | int) -> PreviewSamples:
    """Draw ``n_samples`` next states and costs per ``(s, a)`` (Algorithm 1, data collection).

    Vectorised over all state-action pairs: next states by inverse-CDF of
    :math:`\\bar P(\\cdot\\mid s, a)`, then one cost per charged swept cell of the sample's
    move (:attr:`LocalMDP.swept_charged`) from the distribution of its safety state,
    summed per column.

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
    # every charged swept cell of the sampled outcome draws its own cost
    delay = np.take_along_axis(tr.sweep_delay, pick[..., None], axis=2)
    charged = np.take_along_axis(mdp.swept_charged, pick[..., None], axis=2)
    zone = np.where(charged, np.take_along_axis(mdp.swept_safety, pick[..., None], axis=2), -1)
    cell_cost = np.zeros(zone.shape)
    for state in SafetyState:
        mask = zone == state.code
        count = int(mask.sum())
        if count:
            cell_cost[mask] = mdp.rewards.distribution(state).sample(rng, count)
    n_columns = int(tr.steps.max())
    column_cost = np.stack([np.where(delay == d, cell_cost, 0.0).sum(axis=3) for d in range(n_columns)], axis=3)
    return PreviewSamples(mdp=mdp, next_state=nxt, exits=exits, outcome=pick, column_cost=column_cost, seed=seed)


def swept_cost_moments(mdp: LocalMDP, scales: tuple[float, ...]) -> tuple[list[np.ndarray], np.ndarray]:
    """Cost terms of every successor entry ``(s, a, k)`` from the cells it pays (:attr:`LocalMDP.swept_charged`).

    A manoeuvre's columns are flown one after the other, so their costs nest like the
    paper's one-column steps: with :math:`R_j` the independent cost of charged cell ``j``
    and :math:`d_j` its column (delay), the entry's risk is the discounted sum of its
    columns' certainty equivalents, :math:`\\sum_j \\gamma^{d_j}\\,\\frac1t\\log\\mathbb{E}e^{tR_j}`.
    Returns :math:`\\sum_j \\gamma^{d_j}\\log\\mathbb{E}e^{tR_j}` for each ``t`` in ``scales``
    and the mean :math:`\\sum_j \\gamma^{d_j}\\mathbb{E}R_j`, each of shape (S, A, K). For the
    paper's one-cell moves this is the landing cell's moment (0 for an exit): a single
    entropic risk over the manoeuvre, :math:`\\log\\mathbb{E}e^{t\\sum_j\\gamma^{d_j}R_j}`,
    would discount a column's variance by :math:`\\gamma^{2d}` and make a long manoeuvre
    cheaper in risk than the steps it replaces (docs/manoeuvre-mdp.md).
    Raises OverflowError when a moment overflows.
    """
    weight = zone_weights(mdp)                                               # (S, A, K, Z)
    flat = weight.reshape(-1, weight.shape[-1])      # one matrix-vector product (the 4-d matmul loops per row)
    logmgf = [(flat @ mdp.rewards.log_mgf_table(float(t))).reshape(weight.shape[:-1]) for t in scales]
    return logmgf, (flat @ mdp.rewards.mean_table()).reshape(weight.shape[:-1])


def zone_weights(mdp: LocalMDP) -> np.ndarray:
    """``W[s, a, k, z]``: the summed discount :math:`\\sum_j \\gamma^{d_j}` of the charged swept
    cells of entry ``(s, a, k)`` whose safety state has code ``z``, shape (S, A, K, 6).

    Every cost term of an entry is linear in its cells' per-state terms, ``W @ table``
    (:func:`swept_cost_moments`): one pass over the swept entries for all of them. What
    depends on the transitions and the discount only (which swept entries are used, their
    discounts, their slots; :class:`SweepLayout`) is computed once per them; a replan on the
    same grid and controller pays only for its new safety states.
    """
    tr = mdp.transitions
    lay = sweep_layout(tr, mdp.gamma)
    if mdp.sweep_safety is not None:
        zone = mdp.sweep_safety.reshape(-1)[lay.used]
    else:
        zone = mdp.safety[lay.cell]
    # an uncharged swept cell adds an exact 0.0 to its slot: the sums are those over the charged ones
    paid = np.where(lay.centre | np.take(_HAZARD_OF_CODE, zone), lay.factor, 0.0)
    n_zones = len(SafetyState)
    weight = np.bincount(lay.slot + zone, weights=paid, minlength=tr.prob.size * n_zones)
    return weight.reshape(tr.prob.shape + (n_zones,))


@dataclass(frozen=True, slots=True)
class SweepLayout:
    """The swept entries of one :class:`~rapq_verify.mdp.Transitions` that carry a cost, flattened.

    Attributes
    ----------
    transitions : Transitions
        The transitions it was computed from (kept: the cache checks identity).
    gamma : float
        The discount the factors are powers of.
    used : ndarray of int, shape (U,)
        Flat indices into the (S, A, K, J) swept arrays of the entries with ``delay >= 0``, in
        row-major order.
    cell : ndarray of int, shape (U,)
        The swept cell (state index) of each.
    centre : ndarray of bool, shape (U,)
        Whether the ego's centre is in it (it pays whatever its state).
    slot : ndarray of int, shape (U,)
        ``6 * (flat index of its entry (s, a, k))``: its row of the zone-weight table.
    factor : ndarray of float, shape (U,)
        :math:`\\gamma^{delay}`.
    """

    transitions: object
    gamma: float
    used: np.ndarray
    cell: np.ndarray
    centre: np.ndarray
    slot: np.ndarray
    factor: np.ndarray


_LAYOUTS: dict[tuple[int, float], SweepLayout] = {}


def sweep_layout(tr: Transitions, gamma: float) -> SweepLayout:
    """The :class:`SweepLayout` of ``tr`` at ``gamma``, computed once per them (transitions are
    shared per grid and controller, :func:`rapq_verify.mdp.grid_transitions`)."""
    key = (id(tr), float(gamma))
    hit = _LAYOUTS.get(key)
    if hit is not None and hit.transitions is tr:
        return hit
    delay = tr.sweep_delay.reshape(-1)
    used = np.flatnonzero(delay >= 0)
    n_j = tr.sweep_delay.shape[3]
    factor = _column_discounts_of(float(gamma), int(tr.steps.max()))[delay[used]]
    arrays = dict(used=used, cell=tr.sweep_state.reshape(-1)[used], centre=tr.sweep_centre.reshape(-1)[used],
                  slot=(used // n_j) * len(SafetyState), factor=factor)
    for arr in arrays.values():
        arr.setflags(write=False)
    if len(_LAYOUTS) >= 32:
        _LAYOUTS.clear()
    hit = _LAYOUTS[key] = SweepLayout(transitions=tr, gamma=float(gamma), **arrays)
    return hit


def sampled_cost_moment(samples: PreviewSamples, t: float) -> np.ndarray:
    """The empirical counterpart of :func:`swept_cost_moments` per sample, shape (S, A, N).

    Sample ``n`` of outcome ``k`` weighs :math:`t c_{n,0} + \\sum_{d \\ge 1}\\gamma^d
    \\log\\frac{1}{N_k}\\sum_{m:\\,k_m = k} e^{t c_{m,d}}`: its own first column, and for
    later columns the log-mean-exp over the samples of the same outcome. The operator's
    :math:`\\frac1N\\sum_n e^{w_n}` is then the plug-in estimate of the exact model's term,
    and for one-column moves it is the paper's Algorithm 1 unchanged,
    :math:`\\frac1N\\sum_n e^{t c_n}`.
    """
    col = samples.column_cost
    with np.errstate(over="ignore"):
        out = float(t) * col[..., 0]
        if col.shape[3] == 1:
            return out
        later = float(t) * col[..., 1:]
    discount = _column_discounts(samples.mdp, col.shape[3])[1:]
    for k in range(samples.mdp.transitions.prob.shape[2]):
        member = samples.outcome == k
        count = member.sum(axis=2)
        if not count.any():
            continue
        with np.errstate(divide="ignore", invalid="ignore"):      # outcomes without samples are not used
            lme = logsumexp(np.where(member[..., None], later, -np.inf), axis=2) - np.log(np.maximum(count, 1))[..., None]
        term = np.where(count > 0, lme @ discount, 0.0)
        out = np.where(member, out + term[:, :, None], out)
    return out


def kernel_of(model: LocalMDP | PreviewSamples, alpha: float, variant: Variant) -> Kernel:
    """The operator arrays of ``model`` for risk factor ``alpha`` and ``variant``."""
    if isinstance(model, PreviewSamples):
        mdp = model.mdp
        nxt, exits = model.next_state, model.exits
        prob = np.full(nxt.shape, 1.0 / model.n_samples)
        if alpha > 0:
            lm_a, lm_ag = sampled_cost_moment(model, alpha), sampled_cost_moment(model, alpha * mdp.gamma)
        else:
            lm_a = lm_ag = np.zeros(nxt.shape)
        mean = model.cost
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
