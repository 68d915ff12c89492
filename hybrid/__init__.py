"""hybrid: vehicle dynamics, LQR tracking, reach tubes and the env/pl/rpl hybrid automaton.

May import :mod:`reach`; never imports :mod:`rapq_verify`.
"""

__all__: list[str] = []
