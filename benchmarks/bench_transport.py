"""Speed of one bounce of the plane-model solver, of the Monte Carlo, and of the patterns on the photons.

Prints a table: milliseconds per bounce (median of several runs) against the
memory-bandwidth floor measured in the same run (``np.add(a, b, out=c)`` on
float32 arrays the size of one light field), and Monte Carlo collisions per
second; and what a set of shifted patterns puts on 2e6 photons (the reweighting's ``irradiances``, at every new
blur), the shifts sharing their work against pattern by pattern (``_lit``). Run:
``python benchmarks/bench_transport.py``.
"""

from __future__ import annotations

import platform
import statistics
import time
from contextlib import nullcontext

import numpy as np

from scatterscope import Geometry, Medium, Pattern, PlanePhase, render_bounces, render_mc
from scatterscope.transport import beam, propagate, solver
from scatterscope.transport.solver import _THREADS, scatter_matrix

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

    def limited():
        with _THREADS.limit(limits=1, user_api="blas"):  # as render_bounces runs it
            one_bounce()

    a, b, c = (np.ones(field.shape, np.float32) for _ in range(3))
    floor = median_seconds(lambda: np.add(a, b, out=c))
    return median_seconds(limited), floor


def render_case(size, supersample, n_angles):
    """A whole render (14 bounces), and the same with BLAS free to use every core (the baseline)."""
    geo = Geometry((0, 0, *size), ((0.0, size[1] / 6), (0.0, 5 * size[1] / 6)), 0.0)
    m = Medium(0.25, 0.8, 0.3)

    def render():
        render_bounces(m, geo, bounces=14, supersample=supersample, n_angles=n_angles)

    def unlimited():
        saved, solver._THREADS = solver._THREADS, _NoLimit()
        try:
            render()
        finally:
            solver._THREADS = saved

    return median_seconds(render, 5), median_seconds(unlimited, 5)


class _NoLimit:
    """Stands in for the BLAS thread limit of ``render_bounces``: the baseline without it."""

    def limit(self, **_):
        return nullcontext()


def mc_case(tally, photons=4_000_000):
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)
    m = Medium(0.25, 0.8, 0.4)
    render_mc(m, geo, bounces=8, photons=10_000, tally=tally)  # compile
    rates = [(r.collisions / r.seconds) for r in
             (render_mc(m, geo, bounces=8, photons=photons, seed=s, tally=tally) for s in range(5))]
    return statistics.median(rates)


def lit_case(kind, shifts, blur, photons=2_000_000):
    """Seconds of ``irradiances`` and of ``_lit`` (pattern by pattern) for ``shifts`` patterns of 4 px, value and slope."""
    u = np.random.default_rng(0).uniform(0.0, 60.0, photons)
    patterns = [Pattern(4.0, k * 8.0 / shifts, kind, blur) for k in range(shifts)]
    table = np.array([(float(p.code), p.width, p.shift, p.blur) for p in patterns])
    out = np.empty((photons, shifts), np.float32)

    def shared():
        for slope in (False, True):
            beam.irradiances(u, patterns, slope, np.float32)

    def each():
        for slope in (False, True):
            beam._lit(out, u, table, slope)
    return median_seconds(shared, 5), median_seconds(each, 5)


def main():
    print(f"# {platform.processor() or platform.machine()}, {platform.python_version()}, numpy {np.__version__}")
    print("| grid | ms per bounce | floor ms (np.add) | ratio to floor |")
    print("|---|---|---|---|")
    for n, na in ((256, 64), (128, 32)):
        t, floor = bounce_case(n, na)
        print(f"| {n} x {n} x {na} | {t * 1e3:.1f} | {floor * 1e3:.2f} | {t / floor:.1f} |")
    print()
    print("| render, 14 bounces | one BLAS thread (default) ms | BLAS on every core ms | speed-up |")
    print("|---|---|---|---|")
    for size, ss, na in (((40, 30), 1, 32), ((80, 60), 2, 64), ((128, 128), 2, 64)):
        t, base = render_case(size, ss, na)
        print(f"| {size[0]} x {size[1]}, supersample {ss}, {na} angles | {t * 1e3:.0f} | {base * 1e3:.0f} | {base / t:.2f} |")
    print()
    print("| Monte Carlo tally | collisions per second (median of 5) |")
    print("|---|---|")
    for est in ("collision", "track"):
        print(f"| {est} | {mc_case(est) / 1e6:.1f} M |")
    print()
    print("| patterns on 2e6 photons, value and slope | shifts sharing s | pattern by pattern s | ratio |")
    print("|---|---|---|---|")
    for kind, shifts, blur in (("stripes", 8, 0.14), ("stripes", 8, 0.5), ("sine", 4, 0.5)):
        t, base = lit_case(kind, shifts, blur)
        print(f"| {shifts} {kind} of 4 px, blur {blur} px | {t:.3f} | {base:.3f} | {t / base:.2f} |")


if __name__ == "__main__":
    main()
