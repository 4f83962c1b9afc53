"""Coverage of the 95 % intervals: seeded slab captures with a realistic rig, analysed, scored against their truth.

Every case is ``scatterscope simulate --model slab`` (its own Monte Carlo,
photon noise in the light, shot and read noise, 16 bits, projector blur
and black level) then ``scatterscope analyze --no-compare``, both through
the command line. The cases span ``g`` in {0, 0.3, 0.6, 0.8}, albedo in
{0.6, 0.8, 0.95}, and four patterns (1-, 2- and 4-px stripes, sinusoids of
period 8 px), with ``sigma_t`` cycling over 0.3-0.6 /mm and every other
case slanted by 20 degrees: 48 in all. Prints, for each parameter, the
share of cases whose interval holds the truth and the median interval
width, and writes every case to ``--json``. ``--pattern`` keeps the cases of
one pattern; ``--model-seed`` draws the analysis' Monte Carlo anew (the
captures stay the same), to tell a change's effect from the draw's;
``--capture-offset`` draws the captures anew (each case's ``simulate``
seed moved by it): a capture's own draw is shared by every model seed,
and decided most of the 1-px stripes' misses (docs/validation.md).

    python benchmarks/bench_coverage.py [--cases 48] [--size 80x60] [--json coverage.json]
    python benchmarks/bench_coverage.py --pattern stripes-1 --model-seed 1
    python benchmarks/bench_coverage.py --capture-offset 5000
"""

from __future__ import annotations

import argparse
import contextlib
import io
import itertools
import json
import statistics
import tempfile
import time
from pathlib import Path

from bench_analyze_slab import seeded

from scatterscope.cli import main as cli

PATTERNS = {  # name: (kind, width px, shifts)
    "stripes-1": ("stripes", 1, 2),
    "stripes-2": ("stripes", 2, 4),
    "stripes-4": ("stripes", 4, 8),
    "sine-8": ("sine", 4, 4),
}
PARAMETERS = ("sigma_t", "albedo", "g")


def cases():
    """Every case: ``(name, sigma_t, albedo, g, pattern, direction, seed)``."""
    grid = itertools.product((0.0, 0.3, 0.6, 0.8), (0.6, 0.8, 0.95), PATTERNS)
    for i, (g, albedo, pattern) in enumerate(grid):
        sigma_t = (0.3, 0.45, 0.6)[i % 3]
        direction = 20.0 if i % 2 else 0.0
        yield f"{i:02d}-{pattern}-g{g}-a{albedo}-d{direction:g}", sigma_t, albedo, g, pattern, direction, 1000 + i


def quiet(args):
    with contextlib.redirect_stdout(io.StringIO()) as out, contextlib.redirect_stderr(io.StringIO()):
        code = cli([str(a) for a in args])
    return code, out.getvalue()


def run(case, folder, size, offset=0, photons=None):
    name, sigma_t, albedo, g, pattern, direction, seed = case
    kind, width, shifts = PATTERNS[pattern]
    cap = folder / name
    start = time.perf_counter()
    code, _ = quiet(["simulate", "--model", "slab", "--height", 4, "--sheet", "1.5,2.5", "--sigma-t", sigma_t,
                     "--albedo", albedo, "--g", g, "--kind", kind, "--width", width, "--shifts", shifts,
                     "--direction", direction, "--size", size, "--blur", 0.4, "--projector-black", 0.02,
                     "--seed", seed + offset, "--out", cap, *(["--photons", photons] if photons else [])])
    if code:
        raise SystemExit(f"simulate {name} failed with {code}")
    code, text = quiet(["analyze", cap, "--no-compare", "--json", "--force", "--out", folder / f"{name}-analysis"])
    seconds = time.perf_counter() - start
    if code:
        return {"case": name, "status": f"analyze exit {code}", "seconds": seconds}
    channel = json.loads(text)["channels"][0]
    truth = {"sigma_t": sigma_t, "albedo": albedo, "g": g}
    row = {"case": name, "status": "done", "seconds": seconds, "at_bound": channel.get("at_bound", []),
           "fit": channel["fit"]["message"], "evaluations": channel["fit"]["nfev"]}
    for p in PARAMETERS:
        lo, hi = channel["intervals_95"][p]
        row[p] = {"truth": truth[p], "estimate": channel[p], "interval": [lo, hi], "inside": lo <= truth[p] <= hi,
                  "width": hi - lo}
    return row


def summary(rows):
    done = [r for r in rows if r["status"] == "done"]
    lines = [f"{len(done)} of {len(rows)} cases analysed", "", "parameter   coverage   median width   worst error"]
    for p in PARAMETERS:
        inside = sum(r[p]["inside"] for r in done)
        width = statistics.median(r[p]["width"] for r in done)
        worst = max(abs(r[p]["estimate"] - r[p]["truth"]) for r in done)
        lines.append(f"{p:10s}  {inside:3d}/{len(done):<3d} {100 * inside / len(done):5.1f} %   {width:10.4f}   {worst:10.4f}")
    lines += ["", "by pattern (cases with every interval holding the truth):"]
    for pattern in PATTERNS:
        group = [r for r in done if f"-{pattern}-" in r["case"]]
        lines.append(f"  {pattern:10s} {sum(all(r[p]['inside'] for p in PARAMETERS) for r in group)}/{len(group)}")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=48, help="the first N cases (default all 48)")
    ap.add_argument("--size", default="80x60", help="frame WIDTHxHEIGHT (default 80x60)")
    ap.add_argument("--json", type=Path, help="write every case here")
    ap.add_argument("--pattern", choices=PATTERNS, help="only the cases of this pattern")
    ap.add_argument("--model-seed", type=int, default=0, help="the seed of the analysis' Monte Carlo (default 0)")
    ap.add_argument("--capture-offset", type=int, default=0,
                    help="added to every case's simulate seed: another draw of the captures (default 0)")
    ap.add_argument("--photons", type=int, help="the captures' Monte Carlo photons (default simulate's, 4e6): their "
                    "own noise, which the 1-px stripes' misses follow (docs/validation.md)")
    args = ap.parse_args()
    seeded(args.model_seed)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in itertools.islice(cases(), args.cases):
            if args.pattern and case[4] != args.pattern:
                continue
            rows.append(run(case, Path(tmp), args.size, args.capture_offset, args.photons))
            r = rows[-1]
            marks = " ".join(f"{p} {'in ' if r[p]['inside'] else 'OUT'} {r[p]['estimate']:.4f}/{r[p]['truth']:g}"
                             f" +-{r[p]['width'] / 2:.4f}" for p in PARAMETERS) if r["status"] == "done" else r["status"]
            print(f"{r['case']:36s} {marks}  {r['seconds']:.0f} s", flush=True)
            if args.json:  # after every case, so that an interrupted study keeps what it measured
                args.json.write_text(json.dumps(rows, indent=1) + "\n")
    print()
    print(summary(rows))


if __name__ == "__main__":
    main()
