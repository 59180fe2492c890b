"""Does the outlier test's deletion screen, under ``robot_errors`` auto and correlated, skip a robust fit
that would have named something?  (issue 14, docs/benchmarks.md "Cost of the correlated solve, again")

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/robot_errors_screen.py [--seeds 12]

Per seed: ``simulate(seed=s, n_captures=25, outlier_fraction=0 or 0.1)``, with or without
``with_error_field`` (scale 0.01, tilt 0.3 deg), each solved with auto and with correlated, once with the
screen (``rwhe.estimation.outliers.SCREEN``) and once without it; counts the robust fits the screen
skipped and the solves whose X, outliers or warnings differ.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from rwhe.datasets.synthetic import simulate, with_error_field
from rwhe.estimation import outliers
from rwhe.estimation.batch import solve


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=12)
    args = ap.parse_args()
    decisions = []
    needed = outliers.robust_fit_needed

    def spy(*a, **k):
        decisions.append(needed(*a, **k))
        return decisions[-1]

    outliers.robust_fit_needed = spy
    total = skipped = differ = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(args.seeds):
            for field in (False, True):
                for frac in (0.0, 0.1):
                    ds, truth = simulate(seed=seed, n_captures=25, outlier_fraction=frac)
                    if field:
                        ds = with_error_field(ds, truth, np.random.default_rng(seed), scale=0.01, tilt_deg=0.3)
                    for model in ("correlated", "auto"):
                        decisions.clear()
                        outliers.SCREEN = True
                        a = solve(ds, robot_errors=model)
                        outliers.SCREEN = False
                        b = solve(ds, robot_errors=model)
                        total += 1
                        skipped += bool(decisions) and not decisions[0]
                        same = (np.allclose(a.X, b.X, atol=1e-12) and a.warnings == b.warnings
                                and [o.name for o in a.outliers] == [o.name for o in b.outliers])
                        if not same:
                            differ += 1
                            print(f"differs: seed {seed}, field {field}, outliers {frac}, {model}")
    print(f"{total} solves: the screen skipped the robust fit in {skipped}, results differ in {differ}")


if __name__ == "__main__":
    main()
