"""Estimating the medium from separated images (paper Sec. 5, Fig. 13; Eqs. 9-10).

Two estimates are made of each channel:

- ``naive``: the paper's pipeline. ``sigma_t`` from the decay of ``I1``
  (Eq. 9), then ``g`` and ``sigma_s`` so that ``sum_k sigma_s^(k-1) I_k^(g)``
  matches ``IM`` (Eq. 10), the scale fixed by ``I1``. It takes the separated
  images for the pure components, which they are not: the multiple
  scattering of a pixel's own stripe leaks into ``Imax - Imin``.
- ``corrected`` (the main one): the forward model renders the capture
  itself, every pattern image, bounce by bounce at ``sigma_s = 1``; the
  same separation estimator is applied to the modelled images
  (``separate.separate``), and ``sigma_t``, ``g``, ``sigma_s`` and the scale
  ``c`` are fitted so that the modelled separation matches the measured one.
  ``sigma_s`` still only weights the bounces (Sec. 5.3), so the search
  renders only over ``(sigma_t, g)``.

Lengths are pixels and coefficients 1/px throughout; images are camera frames.
"""

from .attenuation import AnalysisError, Attenuation, attenuation
from .calibration import entry_pixels, estimate_blur
from .corrected import fit_corrected, landscape
from .estimate import Estimate
from .models import CaptureModel, SlabCaptureModel, separated_components
from .naive import fit_naive
from .objective import MODEL_ERROR, fit_weights
from .parameters import NAMES, PARAMETERS, Parameter

__all__ = ["AnalysisError", "Attenuation", "Estimate", "CaptureModel", "SlabCaptureModel", "attenuation", "fit_naive",
           "fit_corrected", "fit_weights", "estimate_blur", "entry_pixels", "landscape", "separated_components",
           "MODEL_ERROR", "NAMES", "PARAMETERS", "Parameter"]
