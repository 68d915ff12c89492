"""The lane closure's own report figure (:func:`closure_figure`): the runs past the closed stretch.

Drawn from ``report.json`` alone (``figures.closure`` and ``figures.paths``), like every
report figure; the other figures are Example 1's.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from .. import palette
from ..report import _arr, _colour, _draw_witnesses, _variant_label

__all__ = ["closure_figure"]


def closure_figure(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    """Every run's tracked path past the barrier, and where each left the closed lane.

    Parameters
    ----------
    fig : Figure
        The figure to draw on.
    report : Mapping
        A lane closure report (:func:`rapq_verify.report.build_report`).

    Returns
    -------
    tuple of (str, str)
        The title and the caption.
    """
    closure, paths = report["figures"]["closure"], report["figures"]["paths"]
    road = report["figures"]["road"]
    g = road["grid"]
    y_lo, y_hi = g["y_min_m"], g["y_min_m"] + g["rows"] * g["cell_width_m"]
    ax = fig.add_subplot()
    ax.axhspan(y_lo, y_hi, color="0.95", zorder=0)
    for y in road["lane_centres_m"]:
        ax.axhline(y, color="0.6", lw=0.8, ls=":")
    ax.add_patch(Rectangle((closure["start_x_m"], closure["lane_y_m"] - closure["width_m"] / 2), closure["length_m"],
                           closure["width_m"], fc=palette.SAFETY["hr"], ec="black", hatch="//", lw=1.2, zorder=3,
                           label="closed stretch (barrier)"))
    for name, data in paths.items():
        colour = _colour(report, name)
        distances = closure["merge_distance_m"].get(name, [])
        for j, run in enumerate(data["runs"]):
            ax.plot(_arr(run["x_m"]), _arr(run["y_m"]), color=colour, lw=0.8, alpha=0.6,
                    label=f"tracked path, {_variant_label(name, data['alpha'])}" if j == 0 else None)
        if distances:
            x = closure["start_x_m"] - np.asarray(distances, dtype=float)
            ax.plot(x, np.full(x.size, closure["lane_y_m"]), "|", color=colour, ms=14, mew=2, zorder=5,
                    label=f"ego's front when it left the lane for good, {name} (smallest "
                          f"{min(distances):.1f} m before the barrier)")
    _draw_witnesses(ax, report, None)
    ax.set_xlim(min(closure["start_x_m"] - 80.0, min(float(np.nanmin(_arr(r["x_m"]))) for d in paths.values()
                                                     for r in d["runs"]) - 5.0),
                closure["start_x_m"] + closure["length_m"] + 20.0)
    ax.set_ylim(y_lo - 1, y_hi + 1)
    ax.set_xlabel("longitudinal position x [m]")
    ax.set_ylabel("lateral position y [m]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return ("The runs past the closed lane",
            "Each line is one run's tracked path; the hatched box is the closed stretch, and each tick on the "
            "closed lane's centre marks where a run's ego had its body out of the closed lane for good (its "
            "front's position), the merge distance being how far that is before the barrier.")
