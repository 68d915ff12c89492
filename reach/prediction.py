"""Road users, their Markov chains and their predicted state distributions.

Online, one participant hypothesis is a single sparse mat-vec per step on the combined
state-input vector ``p[alpha * N + i]`` (``N = n_cells + 1``):

.. math::

    p(t_{k+1}) = \\Gamma\\, \\Phi(T)\\, p(t_k), \\qquad
    p([t_k, t_{k+1}]) = \\Phi([0, T])\\, p(t_k),

with ``Phi = blockdiag_alpha Phi^alpha`` and ``Gamma`` mixing the input cells inside
every state cell (:class:`reach.driver.DriverModel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from reach._validate import check_count, check_nonnegative, check_positive, check_probability_vector
from reach.driver import DriverModel, GammaEvaluation
from reach.errors import ReachConfigError
from reach.markov import MarkovChain
from reach.models import AlthoffLongitudinalModel, Body
from reach.partition import InputPartition, LateralStrips, StatePartition
from reach.path import Path
from reach.transitions import (
    Conventions,
    Method,
    TransitionMatrices,
    TransitionSpec,
    build_transition_matrices,
    cached_transition_matrices,
)

__all__ = [
    "PathHypothesis",
    "Participant",
    "PredictionSettings",
    "ParticipantChain",
    "HypothesisPrediction",
    "Prediction",
    "combined_chain",
    "build_participant_chains",
    "predict",
]


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class PathHypothesis:
    """One path a participant may follow, with its probability.

    Parameters
    ----------
    name : str
        Label (e.g. ``"turn_right"``).
    path : Path
        The path.
    p_weight : float
        Probability of the hypothesis; the weights of a participant sum to 1.
    """

    name: str
    path: Path
    p_weight: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.path, Path):
            raise ReachConfigError("path", self.path, "a Path")


@dataclass(frozen=True, slots=True)
class PredictionSettings:
    """Abstraction and horizon shared by all participants of a prediction.

    Parameters
    ----------
    dt_s : float
        Time step ``T`` [s], > 0 (Althoff: 0.5 s, docs/scenarios.md).
    n_steps : int
        Number of steps (Althoff: 18).
    partition : StatePartition
        (s, v) cells (default 40 x 10 cells of 5 m x 2 m).
    inputs : InputPartition
        Input cells (default 6 on [-1, 1]).
    method : {"simulation", "overapprox"}
        Offline matrices (:mod:`reach.transitions`).
    n_substeps, n_state_samples, n_input_samples : int
        Sampling of the offline matrices.
    prune_below : float
        Online pruning threshold on the combined vector (0 disables); the pruned mass is
        reported per step.
    region_boxes : int
        Boxes per position region for occupancy and collision geometry.
    gamma_evaluation : {"centre", "mean", "bound"}, optional
        Where the driver's curve restriction is evaluated in a state cell
        (:meth:`reach.DriverModel.input_matrices`); default ``"bound"`` (the whole cell:
        the support covers every state, also on curved paths) for ``method="overapprox"``
        and ``"centre"`` for ``"simulation"``.
    conventions : {"default", "cora"}
        ``"cora"`` reproduces CORA's Markov-chain conventions: ``Phi([0, T])`` from the
        instants ``T/n .. T``, cells ``(lo, hi]``, and CORA's pruning (after ``Phi(T)`` and
        before ``Gamma``, every entry ``<= 10 / (n_u (n_cells + 1))`` of the combined vector
        is removed, ``prune_below`` unused). For CORA's initial input distribution
        ``[0 0 0 1 0 0]`` and bicycle braking ``7 u`` use ``t_intersection(conventions="cora")``.
    """

    dt_s: float = 0.5
    n_steps: int = 18
    partition: StatePartition = StatePartition()
    inputs: InputPartition = InputPartition()
    method: Method = "simulation"
    n_substeps: int = 5
    n_state_samples: int = 5
    n_input_samples: int = 5
    prune_below: float = 1e-12
    region_boxes: int = 5
    gamma_evaluation: GammaEvaluation | None = None
    conventions: Conventions = "default"

    def __post_init__(self) -> None:
        check_positive("dt_s", self.dt_s)
        if self.gamma_evaluation not in (None, "centre", "mean", "bound"):
            raise ReachConfigError("gamma_evaluation", self.gamma_evaluation, "None, 'centre', 'mean' or 'bound'")
        check_count("n_steps", self.n_steps)
        check_nonnegative("prune_below", self.prune_below)
        check_count("region_boxes", self.region_boxes)
        self.transition_spec(AlthoffLongitudinalModel.car())  # validates the remaining fields

    @property
    def cora_prune_threshold(self) -> float:
        """CORA's pruning threshold ``10 / (n_u (n_cells + 1))`` on the combined vector."""
        return 10.0 / (self.inputs.n_u * (self.partition.n_cells + 1))

    @property
    def gamma_evaluation_used(self) -> GammaEvaluation:
        """The effective :attr:`gamma_evaluation` (its default resolved by ``method``)."""
        if self.gamma_evaluation is not None:
            return self.gamma_evaluation
        return "bound" if self.method == "overapprox" else "centre"

    def transition_spec(self, model: AlthoffLongitudinalModel) -> TransitionSpec:
        """The :class:`TransitionSpec` of ``model`` under these settings."""
        return TransitionSpec(
            model=model,
            partition=self.partition,
            inputs=self.inputs,
            dt_s=self.dt_s,
            n_substeps=self.n_substeps,
            n_state_samples=self.n_state_samples,
            n_input_samples=self.n_input_samples,
            method=self.method,
            conventions=self.conventions,
        )


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class Participant:
    """A traffic participant: dynamics, driver, body, lateral strips, path hypotheses, initial state.

    Parameters
    ----------
    name : str
        Label.
    model : AlthoffLongitudinalModel
        Longitudinal dynamics (translation invariant).
    body : Body
        Rectangular body.
    strips : LateralStrips
        Lateral deviation from the path.
    hypotheses : tuple of PathHypothesis
        Possible paths; their ``p_weight`` must sum to 1.
    initial_s_m : (float, float)
        Initial position interval along the path [m] (uniform).
    initial_v_mps : (float, float)
        Initial speed interval [m/s] (uniform), >= 0.
    driver : DriverModel
        Input chain.
    p_input0 : tuple of float, optional
        Initial input-cell distribution; default the driver's free-driving priorities.
    """

    name: str
    model: AlthoffLongitudinalModel
    body: Body
    strips: LateralStrips
    hypotheses: tuple[PathHypothesis, ...]
    initial_s_m: tuple[float, float]
    initial_v_mps: tuple[float, float]
    driver: DriverModel = DriverModel()
    p_input0: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, AlthoffLongitudinalModel):
            raise ReachConfigError("model", self.model, "an AlthoffLongitudinalModel (translation invariant)")
        hyps = tuple(self.hypotheses)
        if not hyps or not all(isinstance(h, PathHypothesis) for h in hyps):
            raise ReachConfigError("hypotheses", self.hypotheses, "a non-empty tuple of PathHypothesis")
        check_probability_vector("hypotheses.p_weight", [h.p_weight for h in hyps])
        object.__setattr__(self, "hypotheses", hyps)
        s_lo, s_hi = (float(x) for x in self.initial_s_m)
        if not (np.isfinite([s_lo, s_hi]).all() and 0.0 <= s_lo <= s_hi):
            raise ReachConfigError("initial_s_m", self.initial_s_m, "an interval 0 <= lo <= hi [m]")
        v_lo, v_hi = (float(x) for x in self.initial_v_mps)
        if not (np.isfinite([v_lo, v_hi]).all() and v_lo <= v_hi):
            raise ReachConfigError("initial_v_mps", self.initial_v_mps, "an interval lo <= hi [m/s]")
        if v_lo < 0.0:
            raise ReachConfigError("initial_v_mps", self.initial_v_mps, "speeds >= 0")
        object.__setattr__(self, "initial_s_m", (s_lo, s_hi))
        object.__setattr__(self, "initial_v_mps", (v_lo, v_hi))
        if self.p_input0 is not None:
            p = check_probability_vector("p_input0", self.p_input0, self.driver.n_u)
            object.__setattr__(self, "p_input0", tuple(float(x) for x in p))

    def input_distribution(self) -> NDArray[np.float64]:
        """Initial input-cell distribution."""
        return np.asarray(self.driver.p_free if self.p_input0 is None else self.p_input0, dtype=float)

    def check_against(self, settings: PredictionSettings) -> None:
        """Raise :class:`ReachConfigError` when the participant does not fit ``settings``.

        Every path must be at least one position cell long and cover the partition's
        position range; the initial speeds must lie in the partition's speed range.
        """
        part = settings.partition
        for h in self.hypotheses:
            if h.path.length_m < part.ds_m:
                raise ReachConfigError(
                    f"hypotheses[{h.name!r}].path.length_m", h.path.length_m, f">= one position cell (ds_m = {part.ds_m:g} m)"
                )
            if h.path.length_m < part.s_range_m[1] - 1e-9:
                raise ReachConfigError(
                    f"hypotheses[{h.name!r}].path.length_m", h.path.length_m,
                    f">= the partition's position range end {part.s_range_m[1]:g} m",
                )
        if self.initial_v_mps[1] > part.v_range_mps[1] or self.initial_v_mps[0] < part.v_range_mps[0]:
            raise ReachConfigError("initial_v_mps", self.initial_v_mps, f"speeds within {part.v_range_mps} m/s")
        if self.driver.n_u != settings.inputs.n_u:
            raise ReachConfigError("driver.p_free", self.driver.p_free, f"{settings.inputs.n_u} priorities")

    def initial_distribution(self, settings: PredictionSettings) -> NDArray[np.float64]:
        """Combined initial vector ``p[alpha * N + i] = p_input0[alpha] p_cell[i]``."""
        cells = settings.partition.box_distribution(self.initial_s_m, self.initial_v_mps)
        return np.outer(self.input_distribution(), cells).ravel()


def combined_chain(matrices: TransitionMatrices, gamma: NDArray[np.float64]) -> MarkovChain:
    """The participant's chain on the combined state-input vector.

    Parameters
    ----------
    matrices : TransitionMatrices
        ``Phi^alpha(T)``, ``Phi^alpha([0, T])``.
    gamma : ndarray, shape (N, n_u, n_u)
        Input transition matrix per state cell (:meth:`DriverModel.input_matrices`).

    Returns
    -------
    MarkovChain
        ``transition = Gamma Phi(T)``, ``interval = Phi([0, T])`` (block-diagonal over inputs).
    """
    n_u = len(matrices.phi_time)
    n = matrices.phi_time[0].shape[0]
    if gamma.shape != (n, n_u, n_u):
        raise ReachConfigError("gamma", gamma.shape, f"shape {(n, n_u, n_u)}")
    gamma_big = _gamma_operator(gamma)
    phi_time = sp.block_diag(matrices.phi_time, format="csc")
    phi_interval = sp.block_diag(matrices.phi_interval, format="csc")
    step = sp.csc_array(gamma_big @ phi_time)
    step.eliminate_zeros()
    return MarkovChain(step, sp.csc_array(phi_interval))


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class ParticipantChain:
    """Offline product for one path hypothesis: the combined Markov chain and its inputs.

    Attributes
    ----------
    hypothesis : PathHypothesis
    matrices : TransitionMatrices
    gamma : ndarray, shape (N, n_u, n_u)
    chain : MarkovChain
    """

    hypothesis: PathHypothesis
    matrices: TransitionMatrices
    gamma: NDArray[np.float64]
    chain: MarkovChain


def build_participant_chains(
    participant: Participant,
    settings: PredictionSettings,
    matrices: TransitionMatrices | None = None,
    cache_dir: FsPath | str | None = None,
    use_cache: bool = False,
) -> tuple[ParticipantChain, ...]:
    """Offline: matrices (shared by the hypotheses: translation invariance) and one chain per hypothesis.

    Parameters
    ----------
    participant : Participant
    settings : PredictionSettings
    matrices : TransitionMatrices, optional
        Precomputed matrices of ``settings.transition_spec(participant.model)``.
    cache_dir : path-like, optional
        Cache directory for :func:`reach.transitions.cached_transition_matrices`.
    use_cache : bool
        Load/save the matrices through the npz cache (default: build in memory).
    """
    participant.check_against(settings)
    spec = settings.transition_spec(participant.model)
    if matrices is None:
        matrices = cached_transition_matrices(spec, cache_dir=cache_dir) if use_cache else build_transition_matrices(spec)
    elif matrices.spec != spec:
        raise ReachConfigError("matrices.spec", matrices.spec, "the transition spec of these settings and model")
    chains = []
    for h in participant.hypotheses:
        gamma = participant.driver.input_matrices(
            h.path, settings.partition, settings.inputs, settings.gamma_evaluation_used, settings.n_state_samples
        )
        chains.append(ParticipantChain(h, matrices, gamma, combined_chain(matrices, gamma)))
    return tuple(chains)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class HypothesisPrediction:
    """Predicted state distribution of one path hypothesis.

    Attributes
    ----------
    hypothesis : PathHypothesis
    p_weight : float
        Weight of the hypothesis in the prediction (the hypothesis' probability for the
        Markov chain; the share of samples for Monte Carlo).
    p_state_time : ndarray, shape (n_steps + 1, n_cells + 1)
        Probability of each state cell (last: outside) at ``t_k``, conditional on the hypothesis.
    p_state_interval : ndarray, shape (n_steps, n_cells + 1)
        Same for the time intervals ``[t_k, t_{k+1}]``.
    pruned_mass : ndarray, shape (n_steps,)
        Mass removed by pruning per step; ``p_state_time[k].sum() + pruned_mass[:k].sum() == 1``.
    """

    hypothesis: PathHypothesis
    p_weight: float
    p_state_time: NDArray[np.float64]
    p_state_interval: NDArray[np.float64]
    pruned_mass: NDArray[np.float64]

    @property
    def p_outside_time(self) -> NDArray[np.float64]:
        """Probability of the outside cell at ``t_k``, shape (n_steps + 1,)."""
        return self.p_state_time[:, -1]


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class Prediction:
    """Predicted distributions of one participant over a horizon.

    Attributes
    ----------
    participant : Participant
    settings : PredictionSettings
    hypotheses : tuple of HypothesisPrediction
    method : {"markov_chain", "monte_carlo"}
        Producer.
    n_samples : int or None
        Monte Carlo sample count.
    seed : int or None
        Monte Carlo seed.
    """

    participant: Participant
    settings: PredictionSettings
    hypotheses: tuple[HypothesisPrediction, ...]
    method: Literal["markov_chain", "monte_carlo"] = "markov_chain"
    n_samples: int | None = None
    seed: int | None = None

    def joint(self, kind: Literal["time", "interval"] = "interval") -> NDArray[np.float64]:
        """Joint distribution over (hypothesis, state cell): shape (n_times, n_hyp * (n_cells + 1))."""
        name = "p_state_time" if kind == "time" else "p_state_interval"
        return np.concatenate([h.p_weight * getattr(h, name) for h in self.hypotheses], axis=1)


def _gamma_operator(gamma: NDArray[np.float64]) -> sp.csc_array:
    """Block matrix of the per-cell input chains on the combined vector ``p[alpha * N + i]``."""
    n, n_u = gamma.shape[0], gamma.shape[1]
    a, b = np.meshgrid(np.arange(n_u), np.arange(n_u), indexing="ij")
    i = np.arange(n)
    rows = (a[None] * n + i[:, None, None]).ravel()
    cols = (b[None] * n + i[:, None, None]).ravel()
    return sp.csc_array((gamma.ravel(), (rows, cols)), shape=(n * n_u, n * n_u))


def _propagate_cora(
    chain: ParticipantChain, p0: NDArray[np.float64], settings: PredictionSettings
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """CORA's ``drivingOptimized`` loop: ``p <- Phi(T) p``, remove entries ``<= 10 / n_combined``, then ``p <- Gamma p``."""
    phi_time = sp.csr_array(sp.block_diag(chain.matrices.phi_time, format="csr"))
    phi_interval = sp.csr_array(sp.block_diag(chain.matrices.phi_interval, format="csr"))
    gamma = sp.csr_array(_gamma_operator(chain.gamma))
    threshold = settings.cora_prune_threshold
    p = np.asarray(p0, dtype=float)
    p_time = np.empty((settings.n_steps + 1, p.size))
    p_interval = np.empty((settings.n_steps, p.size))
    pruned = np.zeros(settings.n_steps)
    p_time[0] = p
    for k in range(settings.n_steps):
        p_interval[k] = phi_interval @ p
        p = phi_time @ p
        small = p <= threshold
        pruned[k] = float(p[small].sum())
        p[small] = 0.0
        p = gamma @ p
        p_time[k + 1] = p
    return p_time, p_interval, pruned


def predict(
    participant: Participant, settings: PredictionSettings, chains: Sequence[ParticipantChain] | None = None
) -> Prediction:
    """Online prediction: propagate every hypothesis' chain over ``settings.n_steps`` steps.

    Parameters
    ----------
    participant : Participant
    settings : PredictionSettings
    chains : sequence of ParticipantChain, optional
        From :func:`build_participant_chains` (built here when omitted).
    """
    if chains is None:
        chains = build_participant_chains(participant, settings)
    if len(chains) != len(participant.hypotheses):
        raise ReachConfigError("chains", len(chains), f"{len(participant.hypotheses)} chains (one per hypothesis)")
    p0 = participant.initial_distribution(settings)
    n = settings.partition.n_cells + 1
    out = []
    for h, c in zip(participant.hypotheses, chains, strict=True):
        if settings.conventions == "cora":
            p_comb, p_int, pruned = _propagate_cora(c, p0, settings)
        else:
            prop = c.chain.propagate(p0, settings.n_steps, settings.prune_below)
            if prop.p_interval is None:
                raise ReachConfigError("chains", c, "chains with an interval matrix (from combined_chain)")
            p_comb, p_int, pruned = prop.p_time, prop.p_interval, prop.pruned_mass
        p_time = p_comb.reshape(-1, settings.inputs.n_u, n).sum(axis=1)
        p_interval = p_int.reshape(-1, settings.inputs.n_u, n).sum(axis=1)
        out.append(HypothesisPrediction(h, h.p_weight, p_time, p_interval, pruned))
    return Prediction(participant, settings, tuple(out))
