"""reach: Markov-chain stochastic reachability of traffic participants.

Depends on numpy and scipy only; never imports :mod:`hybrid` or :mod:`rapq_verify`.
"""

__all__: list[str] = []
