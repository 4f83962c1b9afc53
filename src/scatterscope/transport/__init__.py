"""Light transport of the plane model: the beam, the bounce recursion, and a Monte Carlo reference."""

from .beam import beam_fluence
from .montecarlo import MCResult, render_mc
from .propagation import propagate, propagate_reference
from .solver import Bounces, render_bounces, render_patterns

__all__ = ["beam_fluence", "Bounces", "render_bounces", "render_patterns", "MCResult", "render_mc", "propagate", "propagate_reference"]
