"""scatterscope: bounce-by-bounce analysis of light scattering in translucent media.

It implements and extends Y. Mukaigawa, R. Raskar and Y. Yagi, "Analysis of
Scattering Light Transport in Translucent Media", IPSJ Transactions on
Computer Vision and Applications 3, 122-133 (2011),
doi:10.2197/ipsjtcva.3.122 ("the paper" throughout: its equations are
cited as ``Eq. (9)``).
"""

__version__ = "0.1.0"  # before the imports: the writers record it

from .analysis import ChannelResult, Result, analyze
from .batch import BatchError, batch  # the function; its module stays importable as scatterscope.batch
from .capture import Capture, CaptureError, read_capture
from .fit import AnalysisError, Estimate
from .geometry import Geometry
from .limits import LimitError
from .medium import Medium
from .patterns import Pattern
from .phase import PlanePhase, flatland_hg, henyey_greenstein, inplane_share
from .separate import Separation, separate
from .simulate import Rig, simulate
from .store import OutputError
from .transport import Bounces, MCResult, beam_fluence, render_bounces, render_mc
from .transport.slab import Slab, SlabBounces, render_slab

__all__ = [
    "analyze", "Result", "ChannelResult", "Estimate", "batch", "read_capture", "Capture", "separate", "Separation", "simulate", "Rig",
    "Geometry", "Pattern", "Medium", "PlanePhase", "henyey_greenstein", "flatland_hg", "inplane_share",
    "Bounces", "MCResult", "beam_fluence", "render_bounces", "render_mc", "Slab", "SlabBounces", "render_slab",
    "CaptureError", "AnalysisError", "LimitError", "OutputError", "BatchError",
]
