"""Could the default solve skip its robust outlier fit when the plain fit looks clean? (issue 16)

    python bench/outlier_screen.py [--seeds 6] [--boundary 150] [--shared ../shared/datasets]

Every robust fit of the outlier test (``rwhe.estimation.outliers.robust_flags``) is recorded beside
the plain fit of the same captures under the same noise: the plain fit's largest capture score (the
statistics of ``flag_outliers``: the robot reading's whitened correction, the corners' chi-square as
a normal score, the board pose's whitened residual) in units of ``outlier_threshold``, and how many
captures the robust fit named.  A skip rule "no capture above a fraction f of the threshold" is safe
only if every robust fit that named something had a plain score above f.  Three sets of data:

- ``sim``: bench/outliers.py's regimes (``--seeds`` trials each) and clean simulated sets of 8-88
  captures, with and without ``estimate_noise``;
- ``boundary``: ``--boundary`` simulated sets of 12-50 captures with one robot reading moved by 3-12
  sigma in a random direction (the outliers near the threshold, where masking matters);
- ``real``: the public datasets (bench/real_datasets.py's cases), default and ``estimate_noise``.

Prints per set: the lowest plain score among the fits that named a capture (per capture count for
``boundary``), and the quantiles of the plain score where nothing was named.  Then the deletion
screen (``rwhe.estimation.deletion``, issue 16) on the fits it applies to (a robust fit of all
captures of a default solve, which starts from the plain fit of the same captures): its misses
(it would have skipped a robust fit that named a capture; must be 0), the fraction of clean fits
it skips, and the deletion scores.  The screen is off while this runs (every robust fit is made).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

import rwhe.estimation.outliers as O  # noqa: E402
from rwhe import solve  # noqa: E402
from rwhe.datasets.synthetic import simulate  # noqa: E402
from rwhe.estimation.deletion import SCREEN_MARGIN, deletion_scores, robust_fit_needed, screenable  # noqa: E402
from rwhe.estimation.fit import capture_corner_residuals, fit  # noqa: E402
from rwhe.estimation.model import robot_sigmas  # noqa: E402
from rwhe.factors.chain import evaluate  # noqa: E402
from rwhe.factors.posechain import pose_residual, sqrt_information  # noqa: E402
from rwhe.geometry import se3_exp, se3_log  # noqa: E402
from rwhe.setups import invert  # noqa: E402

RECORD: list[dict] = []
ALL: list[dict] = []            # every row of RECORD, for --dump
ROBUST: list[float] = []        # the robust fit's largest score (fraction of the threshold), by flag_outliers
LABEL = [""]


def robust_scores(flag_outliers):
    """``flag_outliers`` that records the largest score at the robust estimate (the first call of a robust fit)."""
    def recorded(pb, X, Z, B_corr, *a, **kw):
        if not ROBUST and kw.get("robot_reference") is None and pb.options.method == "stochastic":
            ROBUST.append(float(scores_at(pb, X, Z, B_corr).max()) / pb.options.outlier_threshold)
        return flag_outliers(pb, X, Z, B_corr, *a, **kw)
    return recorded


def plain_scores(pb, result) -> np.ndarray:
    """Per capture the largest of its flag_outliers statistics at the fit ``result``, in sigmas."""
    return scores_at(pb, result.X, result.Z, np.stack([c.T_base_tool_corrected for c in result.captures]))


def scores_at(pb, X, Z, B) -> np.ndarray:
    """Per capture the largest of its flag_outliers statistics at X, Z and robot poses B, in sigmas."""
    ds, noise = pb.dataset, pb.dataset.noise
    score = np.linalg.norm(se3_log(invert(ds.tool_poses) @ B) / robot_sigmas(ds.setup, noise), axis=1)
    k = ds.camera.intrinsics_vector() if ds.camera is not None else None
    res = capture_corner_residuals(ds, X, Z, B, k) if ds.has_corners else [None] * len(ds.captures)
    board_R = sqrt_information(np.diag(noise.board_sigmas() ** 2))
    for i, c in enumerate(ds.captures):
        if res[i] is not None:
            r = res[i] / noise.pixel_px
            dof = max(r.size - 6, 1)
            score[i] = max(score[i], math.sqrt(max(float(np.sum(r ** 2)) - dof, 0.0) / math.sqrt(2 * dof)))
        elif c.board_pose is not None:
            implied = evaluate([X, B[i], Z], [-1, ds.setup.robot_sign, 1])[0]
            score[i] = max(score[i], float(np.linalg.norm(pose_residual([implied], [1], c.board_pose, board_R))))
    return score


def recording(robust_flags):
    """``robust_flags`` that also records the plain fit's largest score, what it named (or spared as
    systematic: a skipped fit would lose that warning too), and the deletion screen's verdict
    (``rwhe.estimation.deletion``; ``screened``: the screen applies to this problem and fit)."""
    def recorded(pb, shared=None, start=None, corrected=True):
        names = [c.name for c in pb.dataset.captures]
        given = start is not None and [c.name for c in start.captures] == names
        if not given:
            start = fit(replace(pb, options=replace(pb.options, outliers=None, estimate_noise=False)))
        top = float(plain_scores(pb, start).max()) / pb.options.outlier_threshold
        screened = given and screenable(pb)
        dele = deletion_scores(pb, start) if screened else None
        sh = [] if shared is None else shared
        n0 = len(sh)
        ROBUST.clear()
        found = robust_flags(pb, sh, start, corrected=corrected)
        RECORD.append(dict(n=len(names), top=top, named=len(found) + len(sh) - n0, screened=screened,
                           deletion=None if dele is None else float(dele.max()),
                           robust=ROBUST[0] if ROBUST else None, label=LABEL[0],
                           skip=given and not robust_fit_needed(pb, start)))
        ALL.append(RECORD[-1])
        return found
    return recorded


def summary(label, rows):
    named = [r["top"] for r in rows if r["named"]]
    clean = np.array([r["top"] for r in rows if not r["named"]])
    low = f"{min(named):.3f}" if named else "-"
    q = np.round(np.quantile(clean, [0.5, 0.95, 1.0]), 3) if len(clean) else "-"
    print(f"{label}: {len(rows)} robust fits, {len(named)} named; lowest plain score among those: {low}; "
          f"nothing named: median / 95 % / max {q}", flush=True)
    scr = [r for r in rows if r["screened"]]
    if not scr:
        return
    sn = [r for r in scr if r["named"]]
    sc = [r for r in scr if not r["named"]]
    miss = [r for r in sn if r["skip"]]
    dn = [r["deletion"] for r in sn if r["deletion"] is not None]
    dc = np.array([r["deletion"] for r in sc if r["deletion"] is not None])
    print(f"  deletion screen (margin {SCREEN_MARGIN}): {len(scr)} screened fits; named {len(sn)}, MISSES {len(miss)}"
          f" (skipped though the robust fit named a capture); clean {len(sc)}, skipped "
          f"{sum(r['skip'] for r in sc)} ({100 * sum(r['skip'] for r in sc) / max(len(sc), 1):.0f} %); deletion score: "
          f"lowest where named {min(dn) if dn else float('nan'):.3f}; clean median / 95 % / max "
          f"{np.round(np.quantile(dc, [0.5, 0.95, 1.0]), 3) if len(dc) else '-'}", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--boundary", type=int, default=150)
    ap.add_argument("--dump", type=Path, help="write every recorded robust fit here (JSON lines)")
    ap.add_argument("--shared", type=Path, default=HERE.parent / ".." / "shared" / "datasets")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    O.robust_flags = recording(O.robust_flags)
    O.SCREEN = False                    # every robust fit runs; the screen's verdict is recorded beside it
    O.flag_outliers = robust_scores(O.flag_outliers)
    from support.outliers import REGIMES, SETUPS, contaminated

    LABEL[0] = "sim"

    for regime in REGIMES:
        for setup in SETUPS:
            for seed in range(args.seeds):
                ds, _, _, _ = contaminated(regime, setup, seed)
                solve(ds, estimate_noise=True) if regime == "prior 5x too tight" else solve(ds)
    for setup in SETUPS:
        for n in (8, 15, 30, 88):
            for seed in range(args.seeds):
                ds, _ = simulate(setup, n_captures=n, seed=seed)
                for en in (False, True):
                    solve(ds, estimate_noise=en)
    summary("sim", RECORD)
    RECORD.clear()
    rng = np.random.default_rng(1)
    LABEL[0] = "boundary"
    rows = []
    for trial in range(args.boundary):
        setup = SETUPS[trial % 2]
        n = int(rng.choice([12, 20, 30, 50]))
        ds, _ = simulate(setup, n_captures=n, seed=int(rng.integers(1_000_000)))
        i, d, s = int(rng.integers(n)), rng.normal(size=6), float(rng.uniform(3, 12))
        caps = list(ds.captures)
        caps[i] = replace(caps[i], tool_pose=caps[i].tool_pose
                          @ se3_exp(s * d / np.linalg.norm(d) * robot_sigmas(ds.setup, ds.noise)))
        RECORD.clear()
        solve(ds.replace(captures=tuple(caps)))
        rows.append(RECORD[0])                          # the first robust fit: all captures
    for n in (12, 20, 30, 50):
        summary(f"boundary, {n} captures", [r for r in rows if r["n"] == n])
    RECORD.clear()
    from real_datasets import CASES

    from rwhe.datasets import public
    for label, folder, kw in CASES:
        ds = public.load_public(args.shared / folder, **kw)
        LABEL[0] = label
        for opts in ({}, {"estimate_noise": True}):
            k = len(RECORD)
            solve(ds, **opts)
            low = [r for r in RECORD[k:] if r["named"]]
            if low:
                d = [r["deletion"] for r in low if r["deletion"] is not None]
                print(f"  {label} {opts or ''}: named with plain score {min(r['top'] for r in low):.3f}, deletion "
                      f"score {min(d) if d else '-'}, skipped {sum(r['skip'] for r in low)} ({len(ds)} captures)")
    summary("real", RECORD)
    if args.dump:
        import json
        args.dump.write_text("".join(json.dumps(r) + "\n" for r in ALL))


if __name__ == "__main__":
    main()
