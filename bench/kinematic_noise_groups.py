"""The variance components of kinematic calibration with ``estimate_noise``, round by round (issue 15).

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/kinematic_noise_groups.py [--set fr3] [--rounds 6]
        [--mode geometric] [--kinematic-tolerance 1mm,0.1deg,1deg]

Solves the public set (``../shared/datasets``, the readers of ``bench/kinematic_holdout.py``) on all
captures with ``calibrate_kinematics`` and ``estimate_noise`` and prints, at every variance-component
round of the final solve (after the outlier test), each noise group's whitened residual sum of squares,
its redundancy (:func:`rwhe.estimation.noise.variance_components`) and their ratio, the factor its
variance is scaled by; the group ``prior`` is the kinematic parameters' prior (and any other ungrouped
factor), whose sigmas are given, not estimated: its ratio says how far the parameters moved in units of
their tolerance.  Then the noise estimated and the free offsets with their sigmas.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

import rwhe.estimation.noise as noise_mod
from rwhe import SolveOptions, solve

sys.path.insert(0, str(Path(__file__).resolve().parent))
from kinematic_holdout import ROOT, SETS, load  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", default="fr3", choices=list(SETS))
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--mode", default="geometric", choices=["offsets", "geometric"])
    ap.add_argument("--kinematic-tolerance")
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared" / "datasets")
    a = ap.parse_args(argv)
    ds = load(a.set, a.shared)
    log = []

    def factors(graph, values, groups, global_keys, dims):
        parts = noise_mod.variance_components(graph, values, groups, global_keys, dims, ungrouped=True)
        log.append({(g or "prior"): v for g, v in parts.items()})
        return {g: rr / red for g, (rr, red) in parts.items() if g and red > 1.0}

    noise_mod.variance_factors = factors
    opt = SolveOptions(calibrate_kinematics=a.mode, estimate_noise=True, noise_rounds=a.rounds,
                       kinematic_tolerance=a.kinematic_tolerance)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = solve(ds, options=opt)
    final = log[-r.noise_estimated["rounds"]:]
    print(f"{a.set}: {len(ds)} captures, {len(r.outliers)} outlier(s) dropped, the final solve's rounds:")
    print("| round | group | r^T r | redundancy | factor |")
    print("|---|---|---|---|---|")
    for k, row in enumerate(final, 1):
        for g, (rr, red) in row.items():
            print(f"| {k} | {g} | {rr:.1f} | {red:.1f} | {rr / red:.3f} |")
    est = r.noise_estimated
    print("estimated:", {k: (round(v, 5) if isinstance(v, float) else v) for k, v in est.items()})
    kin = r.kinematics
    names = ds.kinematics.param_names()
    offs = [(names[i], math.degrees(kin.params[i]), math.degrees(kin.sigmas[i])) for i in np.flatnonzero(kin.free)
            if names[i].endswith("offset")]
    print("free offsets (deg, sigma):", "; ".join(f"{n} {v:+.3f} ({s:.3f})" for n, v, s in offs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
