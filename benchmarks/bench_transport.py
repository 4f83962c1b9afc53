"""Speed of one bounce of the plane-model solver, and of the Monte Carlo.

Prints a table: milliseconds per bounce (median of several runs) against the
memory-bandwidth floor measured in the same run (``np.add(a, b, out=c)`` on
float32 arrays the size of one light field), and Monte Carlo collisions per
second. Run: ``python benchmarks/bench_transport.py``.
"""

from __future__ import annotations

import platform
import statistics
import time

import numpy as np

from scatterscope import Geometry, Medium, PlanePhase, render_mc
from scatterscope.transport import propagate
from scatterscope.transport.solver import scatter_matrix

REPEATS = 9


def median_seconds(fn, repeats=REPEATS):
    fn()  # warm up (compilation, page faults)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bounce_case(n, n_angles, sigma_t=0.1, g=0.5):
    """One bounce on an n x n grid: propagate every bin, image, scatter (the solver's loop body)."""
    rng = np.random.default_rng(0)
    field = rng.random((n_angles, n, n), dtype=np.float32)
    angles = 2 * np.pi / n_angles * np.arange(n_angles)
    scatter = scatter_matrix(PlanePhase(g), n_angles)

    def one_bounce():
        out = propagate(field, angles, sigma_t)
        out.sum(axis=0, dtype=np.float64)
        (scatter @ out.reshape(n_angles, -1)).reshape(out.shape)

    a, b, c = (np.ones(field.shape, np.float32) for _ in range(3))
    floor = median_seconds(lambda: np.add(a, b, out=c))
    return median_seconds(one_bounce), floor


def mc_case(estimator, photons=4_000_000):
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)
    m = Medium(0.25, 0.8, 0.4)
    render_mc(m, geo, bounces=8, photons=10_000, estimator=estimator)  # compile
    rates = [(r.collisions / r.seconds) for r in
             (render_mc(m, geo, bounces=8, photons=photons, seed=s, estimator=estimator) for s in range(5))]
    return statistics.median(rates)


def main():
    print(f"# {platform.processor() or platform.machine()}, {platform.python_version()}, numpy {np.__version__}")
    print("| grid | ms per bounce | floor ms (np.add) | ratio to floor |")
    print("|---|---|---|---|")
    for n, na in ((256, 64), (128, 32)):
        t, floor = bounce_case(n, na)
        print(f"| {n} x {n} x {na} | {t * 1e3:.1f} | {floor * 1e3:.2f} | {t / floor:.1f} |")
    print()
    print("| Monte Carlo estimator | collisions per second (median of 5) |")
    print("|---|---|")
    for est in ("collision", "track"):
        print(f"| {est} | {mc_case(est) / 1e6:.1f} M |")


if __name__ == "__main__":
    main()
