"""Planning an experiment: the stripe-width study of the paper's Fig. 10.

For each stripe width the rig's capture is simulated (1-px shifts over one
period, the rig's blur and noise), separated, and compared with the true
single and multiple scattering. Two effects bound the useful widths: coarse
stripes let a pixel's own stripe's multiple scattering into ``Imax - Imin``
(and out of ``2 Imin``); fine stripes are washed out by the projector's blur.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .separate import separate
from .simulate import simulate

__all__ = ["WidthStudy", "width_study"]


@dataclass(frozen=True)
class WidthStudy:
    """Errors of the separation per stripe width (relative L2 over the beam).

    Attributes
    ----------
    widths : ndarray
        Lit stripe widths, px.
    single_error, multiple_error : ndarray
        Of ``I1`` against the true single scattering and ``IM`` against the true multiple.
    single_bias : ndarray
        ``sum(I1 - truth) / sum(truth)``: negative where blur washes the
        stripes out, positive where the stripe's own multiple scattering leaks in.
    """

    widths: np.ndarray
    single_error: np.ndarray
    multiple_error: np.ndarray
    single_bias: np.ndarray

    @property
    def error(self):
        """The mean of the two relative errors, the figure the recommendation minimises."""
        return 0.5 * (self.single_error + self.multiple_error)

    @property
    def recommended(self):
        return float(self.widths[int(np.argmin(self.error))])


def _relative(estimate, truth, where):
    return float(np.linalg.norm(estimate[where] - truth[where]) / np.linalg.norm(truth[where]))


def width_study(medium, geometry, rig, widths=range(1, 12), *, estimator="minmax", supersample=1, n_angles=32):
    """Simulate, separate and score a capture at each stripe width.

    Parameters
    ----------
    medium : Medium
        Coefficients in 1/px.
    geometry : Geometry
    rig : Rig
        Blur, noise and black level of the rig to plan for (each width gets seed ``rig.seed + width``).
    widths : iterable of int
        Stripe widths in px; each is shifted by 1 px over its period (``2 w`` images).
    estimator : {"minmax", "fit"}
    supersample, n_angles
        Solver resolution; a study needs trends, not the last percent.

    Returns
    -------
    WidthStudy
    """
    beam = geometry.beam_mask()
    rows = []
    for w in widths:
        sim = simulate(medium, geometry, width=w, shifts=2 * int(w), rig=replace(rig, seed=rig.seed + int(w)),
                       supersample=supersample, n_angles=n_angles)
        sep = separate(sim.images(), sim.patterns, geometry, projector_black=rig.projector_black, estimator=estimator)
        single = sep.single[..., 0]
        rows.append((w, _relative(single, sim.single, beam), _relative(sep.multiple[..., 0], sim.multiple, beam),
                     float(np.nansum(single[beam] - sim.single[beam]) / sim.single[beam].sum())))
    return WidthStudy(*(np.array(c, float) for c in zip(*rows)))


