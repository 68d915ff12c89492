"""rapq-verify: risk-averse preview-based Q planning, checked by reachability analysis."""

__version__ = "0.1.0"
