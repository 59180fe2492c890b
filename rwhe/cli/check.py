"""``rwhe check DATASET``: test the dataset's pose conventions (:mod:`rwhe.checks.conventions`)."""

from __future__ import annotations

from rwhe.cli import args as A
from rwhe.errors import InputError


def register(subparsers) -> None:
    """Add ``rwhe check DATASET``."""
    from rwhe.checks.conventions import ALARM_RATIO
    p = A.command(
        subparsers, "check", cmd_check,
        help="test the dataset's pose conventions (inverted poses, units, Euler order, quaternions)",
        description="Fit the pose chain under each reading of the file's poses (inverted tool or board poses, "
                    "mm vs m, deg vs rad, every Euler order, wxyz vs xyzw) and report when another reading "
                    "explains the data far better than the declared one. Exit 0: the declared conventions "
                    "are the best; 1: another reading is far better (the message names the edit); "
                    "2: the input cannot be read.")
    A.add_input(p, "dataset", help="rwhe-dataset/1 file, or a folder (dataset.yaml or a public dataset)")
    p.add_argument("--ratio", type=float, default=ALARM_RATIO,
                   help=f"report a reading whose residual is this many times lower (default {ALARM_RATIO:g})")


def cmd_check(args) -> int:
    """One parse of the file: a several-camera file is checked per camera
    (:mod:`rwhe.checks.conventions_multi`), any other as before."""
    import sys
    from pathlib import Path

    from rwhe.checks.conventions import check_conventions
    from rwhe.datasets.format import read_dataset_document
    from rwhe.rig import MultiDataset
    try:
        ds, doc = read_dataset_document(args.dataset)
        if isinstance(ds, MultiDataset):
            from rwhe.checks.conventions_multi import check_multi_conventions
            rep = check_multi_conventions(ds, ratio=args.ratio)
        elif doc is not None:
            rep = check_conventions(doc, dataset=ds, base_dir=Path(ds.source).resolve().parent, ratio=args.ratio)
        else:
            rep = check_conventions(args.dataset, dataset=ds, ratio=args.ratio)
    except InputError as e:
        print(f"rwhe: error: {e}", file=sys.stderr)     # as rwhe.cli.main prints bad input
        return 2
    print(rep.format())
    return rep.exit_code
