"""scatterscope: bounce-by-bounce analysis of light scattering in translucent media."""

from .geometry import Geometry, Pattern
from .medium import Medium
from .phase import PlanePhase, flatland_hg, henyey_greenstein, inplane_share
from .transport import Bounces, MCResult, beam_fluence, render_bounces, render_mc

__version__ = "0.1.0"

__all__ = [
    "Geometry", "Pattern", "Medium", "PlanePhase", "henyey_greenstein", "flatland_hg", "inplane_share",
    "Bounces", "MCResult", "beam_fluence", "render_bounces", "render_mc",
]
