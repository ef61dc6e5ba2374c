"""What a fleet is made of, in one short line for the dashboard and ``swarm plot``."""

from __future__ import annotations

from typing import Sequence

import numpy as np

DEFAULT_RADIUS = 0.25  # [m] every model's default radius (rlorca.dynamics): a fleet of it needs no label


def fleet_label(dynamics: Sequence[str], radii: Sequence[float]) -> str:
    """Nothing for bicycles of the default radius (runs as they were before robot models),
    else the models by count and the radii, e.g. ``4 bicycle, 4 unicycle, r 0.20-0.40 m``."""
    dynamics = list(dynamics)
    radii = np.asarray(radii, dtype=float)
    kinds = sorted(set(dynamics))
    if kinds in ([], ["bicycle"]) and (len(radii) == 0 or bool(np.all(radii == DEFAULT_RADIUS))):
        return ""
    parts = ", ".join(f"{dynamics.count(k)} {k}" for k in kinds)
    if len(radii) == 0:
        return parts
    size = f"r {radii.min():.2f} m" if np.ptp(radii) == 0 else f"r {radii.min():.2f}-{radii.max():.2f} m"
    return f"{parts}, {size}"
