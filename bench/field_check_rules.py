"""Which acceptance rule for ``auto``'s blocked check (rwhe.estimation.field_check)?  Per outer fold.

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/field_check_rules.py --sets calib_a calib_b ... --out rules.jsonl
    python bench/field_check_rules.py --summary rules.jsonl

For each dataset and fold kind (random, blocked; 5 folds, seed 0, as bench/robot_errors.py): every
outer fold's held-out squared errors with ``robot_errors="independent"`` and with ``"auto"`` on the
evidence alone (the check computed and recorded but never refusing: ``REFUSE_T`` set to infinity), and
the evidence and blocked check that training solve recorded.  ``--summary``: the held-out RMS that
``auto`` would reach with each rule (the field in a fold where the log Bayes factor exceeds 3 and the
rule accepts the check, else the independent model): the evidence alone, the check's RMS ratio below
1, its paired t below 1, 0 or -1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rwhe import SolveOptions
from rwhe.estimation import robot_field
from rwhe.estimation.validation import cross_validate

ROOT = Path(__file__).resolve().parents[1]
RULES = {"evidence alone": lambda c: True,
         "ratio < 1": lambda c: c["ratio"] < 1,
         "t < 1": lambda c: c["t"] < 1,
         "t < 0": lambda c: c["t"] < 0,
         "t < -1": lambda c: c["t"] < -1}


def folds(ds, kind: str, model: str, records: list) -> list:
    """[(sum of squared errors, count)] per outer fold (px^2 by corner, or mm^2 by capture)."""
    per: dict = {}
    records.clear()
    cv = cross_validate(ds, SolveOptions(robot_errors=model), 5, kind)
    for h in cv.rows:
        v, n = (h.reprojection_rms_px, h.n_corners) if h.reprojection_rms_px is not None else (h.board_error_mm, 1)
        s = per.setdefault(h.fold, [0.0, 0])
        s[0] += v * v * n
        s[1] += n
    return [per[f] for f in sorted(per)]


def measure(shared: Path, sets: list[str], out: str):
    from holdout import cases, load

    from rwhe.estimation import field_check

    field_check.REFUSE_T = math.inf                 # auto on the evidence alone; the check is recorded
    records: list = []
    inner = robot_field.add_robot_error_model

    def wrapped(*a, **kw):
        m = inner(*a, **kw)
        records.append(m)
        return m
    robot_field.add_robot_error_model = wrapped
    with open(out, "a") as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for label, name, kw in cases(shared):
            if not any(w in label for w in sets):
                continue
            ds = load(shared, name, kw)
            for kind in ("random", "blocked"):
                line = {"label": label, "kind": kind, "independent": folds(ds, kind, "independent", records)}
                line["field"] = folds(ds, kind, "auto", records)
                line["training"] = [{"log_bf": m.best_field.log_evidence - m.best_independent.log_evidence,
                                     "check": None if m.check is None else m.check.to_dict()} for m in records]
                if len(records) != len(line["field"]):      # a fold solved twice (outliers dropped): not paired
                    line["training"] = None
                f.write(json.dumps(line) + "\n")
                f.flush()


def summary(files: list[str]) -> str:
    rms = lambda fs: math.sqrt(sum(a for a, _ in fs) / sum(b for _, b in fs))
    lines = ["| dataset | folds | independent | " + " | ".join(RULES) + " |",
             "|---|---|---|" + "---|" * len(RULES)]
    for path in files:
        for raw in Path(path).read_text().splitlines():
            r = json.loads(raw)
            if r["training"] is None:
                lines.append(f"| {r['label']} | {r['kind']} | (a fold's training solve ran twice: not paired) |")
                continue
            cells = []
            for rule in RULES.values():
                picked = [c if t["check"] is not None and rule(t["check"]) else i
                          for i, c, t in zip(r["independent"], r["field"], r["training"])]
                cells.append(f"{rms(picked):.3g}")
            lines.append(f"| {r['label']} | {r['kind']} | {rms(r['independent']):.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "datasets"))
    ap.add_argument("--sets", nargs="*", default=[])
    ap.add_argument("--out", default="rules.jsonl")
    ap.add_argument("--summary", nargs="*", default=None)
    args = ap.parse_args()
    if args.summary:
        print(summary(args.summary))
        return
    measure(Path(args.shared), args.sets, args.out)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
