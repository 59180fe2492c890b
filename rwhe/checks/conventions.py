"""Convention check: which reading of the file's poses explains the data best.

Most wrong calibrations come from the input, not the solver: tool poses given
as ``T_tool_base`` instead of ``T_base_tool``, millimetres read as metres, an
Euler order guessed wrong, quaternions in the other order.
:func:`check_conventions` re-reads the raw numbers of the file under each
alternative reading (a *hypothesis*), fits the pose chain of the setup to each
and compares how well they fit:

- the declared reading;
- tool poses inverted (the file holds ``T_tool_base``; indistinguishable from
  the other setup family, eye-in-hand vs eye-to-hand);
- board poses inverted (``board_pose`` captures only: the file holds
  ``T_board_camera``);
- tool translations 1000x smaller or larger than the camera side (tool poses
  and board geometry / board poses in different length units);
- the other angle unit (``xyz_euler``, ``xyz_rotvec``), every other Euler
  order (``xyz_euler``), the other quaternion order (``xyz_quat_*``).

Each fit: the camera observations ``T_camera_board`` once (PnP on the corners,
or the file's board poses), a closed form (:func:`rwhe.estimation.closed_form.initialise`) and a
few Levenberg-Marquardt steps on the pose-chain error
``e_i = Log(inv(A_i) @ inv(X) @ B_i^s @ Z)`` ([w rad, v m], GTSAM Pose3 local
coordinates), each whitened by its covariance: that of the observation (PnP's
reprojection model, or the board sigmas) plus the robot reading's noise
carried through the chain, the model of ``solve(..., "nonlinear")``, with
the noise sigmas as declared (a reading of the other angle unit rescales the
file's noise rotations with its poses, up to ``PLAUSIBLE_SIGMA_RAD``).  The
*residual* of a hypothesis is ``sqrt(median_i(e_i' S_i^-1 e_i) / 5.348)``
(5.348 is the median of chi-square with 6 degrees of freedom): about 1 where
the data agree with the noise model, robust to a few bad captures.  A reading
is reported when it is ``ALARM_RATIO`` times lower than the declared one's
and the declared one exceeds ``CONSISTENT``, provided it leaves a pose-chain
rotation RMS under ``EXPLAINED_ROTATION_DEG``.

A uniform length mistake (every length of the file in mm but declared m)
scales the whole scene and fits the chain exactly as well; it is caught by
plausibility instead: tool positions tens of metres from the base together
with a camera tens of metres from the board.  With board poses, inverted
tool poses and inverted board poses fit alike (X and Z trade places): the
warning names both, the one with the camera (eye-in-hand) or board
(eye-to-hand) nearer the flange first; both inverted at once fits as well as
the declared reading, which no fit can tell apart (the report notes it).

The check never changes the data: it reports, and names the edit to make.

Here: the thresholds, the entry point and the findings (one capture in the other unit, a
uniform unit mistake, the two inversions that fit alike); the readings are in
:mod:`rwhe.checks.conventions_readings`, the fit of each in :mod:`rwhe.checks.conventions_fit`,
the report in :mod:`rwhe.checks.conventions_report` (every public name of those three is
importable from here too).
"""

from __future__ import annotations

import bisect
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from rwhe.checks.conventions_fit import (
    CHI2_6_MEDIAN,
    ITERATIONS,
    PLAUSIBLE_SIGMA_RAD,
    Observations,
    evaluate,
    observations,
)
from rwhe.checks.conventions_readings import candidate_readings, raw_from_dataset, raw_from_document
from rwhe.checks.conventions_report import CheckReport, Hypothesis, residual_ratio, short_number
from rwhe.errors import InputError
from rwhe.numeric import median
from rwhe.problem import Dataset
from rwhe.setups import Setup

#: An alternative reading is reported when its residual is this many times
#: lower than the declared one's ...
ALARM_RATIO = 10.0
#: ... and the declared residual exceeds this (the data do not fit the noise model).
CONSISTENT = 3.0
#: A reading whose pose-chain rotation RMS stays above this explains nothing (deg).
EXPLAINED_ROTATION_DEG = 10.0

# Plausible magnitudes (metres) of the median tool distance from the base, the
# median camera-board distance and the board's extent.
REACH_M = (0.005, 20.0)
DISTANCE_M = (0.005, 20.0)
BOARD_M = (0.001, 10.0)


def _read_doc(path: Path) -> Any:
    from rwhe.datasets.format import read_document  # the reader's bounded, safe loader

    return read_document(path)


def _inversion_message(setup: Setup, tool: Hypothesis, board: Hypothesis) -> tuple[str, list[str]]:
    """Tool poses inverted and board poses inverted fit alike (X and Z trade places): name both,
    with the offsets each implies, the more plausible first (the camera, eye-in-hand, or the
    board, eye-to-hand, nearer the flange); returns the message and the two keys in that order."""
    cam_from, board_from = ("flange", "base") if setup.moving_camera else ("base", "flange")
    near = (lambda h: np.linalg.norm(h.X[:3, 3])) if setup.moving_camera else (lambda h: np.linalg.norm(h.Z[:3, 3]))
    first, second = sorted([(board, "board_pose", "T_board_camera"), (tool, "tool_pose", "T_tool_base")],
                           key=lambda c: near(c[0]))

    def text(c):
        h, what, held = c
        return (f"{held} (invert every {what}; the camera then sits {np.linalg.norm(h.X[:3, 3]):.3g} m from "
                f"the {cam_from}, the board {np.linalg.norm(h.Z[:3, 3]):.3g} m from the {board_from})")

    return ("either the tool poses or the board poses look inverted, and the pose chain fits both alike "
            "(they differ in which unknown is which): judge by the offsets, the likelier first: the file "
            f"holds {text(first)}, or {text(second)}", [first[0].key, second[0].key])


# --------------------------------------------------------------------------- one capture in the other unit

#: A capture whose translation is this many times the median of the others' (or that
#: fraction of it), and which 1000x smaller (larger) would lie among them, was written in
#: the other length unit.
SLIP_RATIO = 100.0


def unit_slips(ds: Dataset) -> list[tuple[int, str, str]]:
    """(capture index, field, message) for each capture whose tool_pose (or board_pose)
    translation looks written in the other length unit than the rest of the file: a value
    1000x too large or too small where 1000x the other way would put it among the others'.
    Needs at least 4 captures with that field; a uniform mistake is
    :func:`_plausibility`'s business."""
    unit = ds.units[0] if ds.units and ds.units[0] in ("m", "mm") else "m"
    scale = 1e-3 if unit == "mm" else 1.0
    other = "mm" if unit == "m" else "m"
    out = []
    for name, get in (("tool_pose", lambda c: c.tool_pose), ("board_pose", lambda c: c.board_pose)):
        idx = [i for i, c in enumerate(ds.captures) if get(c) is not None]
        if len(idx) < 4:
            continue
        norms = np.array([float(np.linalg.norm(get(ds.captures[i])[:3, 3])) for i in idx])
        pos = np.sort(norms[norms > 0]).tolist()     # the positive norms; "rest": these without capture j's
        r = len(pos) - 1
        for j, i in enumerate(idx):
            if r < 3 or norms[j] <= 0:
                continue
            q = bisect.bisect_left(pos, float(norms[j]))

            def rest(t, q=q):
                return pos[t] if t < q else pos[t + 1]
            med = rest(r // 2) if r % 2 else (rest(r // 2 - 1) + rest(r // 2)) / 2.0   # as np.median
            lo, hi = rest(0), rest(r - 1)
            # m file: a capture in mm is 1000x too large; mm file: a capture in m is 1000x too small
            k = 1e3 if unit == "m" else 1e-3
            off = norms[j] > SLIP_RATIO * med if k > 1 else norms[j] < med / SLIP_RATIO
            if off and lo / 3 <= norms[j] / k <= 3 * hi:
                out.append((i, name, (
                    f"its translation is {norms[j] / scale:.4g} {unit}, {norms[j] / med:.3g}x the median of the "
                    f"other captures ({med / scale:.4g} {unit}): it looks written in {other} while units.length "
                    f"is {unit}; {'divide' if k > 1 else 'multiply'} this capture's translation by 1000 (the "
                    "other captures agree with the file's unit)")))
    return sorted(out)


def refuse_unit_slips(ds: Dataset, fields=("tool_pose", "board_pose")) -> None:
    """InputError naming the first capture of :func:`unit_slips` in ``fields`` (and the others that slip):
    one capture in mm inside an m file makes a singular solve, or a prediction metres away."""
    slips = [sl for sl in unit_slips(ds) if sl[1] in fields]
    if slips:
        i, fld, msg = slips[0]
        more = [ds.captures[j].name for j, _, _ in slips[1:]]
        raise InputError(msg + (f" (so do captures {', '.join(more)})" if more else ""), file=ds.source, capture=i,
                         field=fld)


# --------------------------------------------------------------------------- plausibility


def _plausibility(ds: Dataset, obs: Observations, B: np.ndarray, unit: str) -> tuple[str, str] | None:
    """(key, warning) where every length of the file looks like the other unit."""
    reach = float(median(np.linalg.norm(B[:, :3, 3], axis=1)))
    dist = float(median(np.linalg.norm(obs.A[:, :3, 3], axis=1)))
    extent = None
    if ds.board is not None and ds.has_corners:
        extent = float(np.max(np.ptp(ds.board.points, axis=0)))
    side = [reach, dist]
    ranges = [REACH_M, DISTANCE_M]
    if extent is not None:
        side.append(extent)
        ranges.append(BOARD_M)
    evidence = (f"the tool a median {reach:.3g} m from the base, the camera {dist:.3g} m from the board"
                + (f", a board {extent:.3g} m across" if extent is not None else ""))
    if unit == "m" and all(v > r[1] for v, r in zip(side, ranges)):
        return "length_mm", (f"every length looks like millimetres, not metres ({evidence}): set "
                             "units.length: mm")
    if unit == "mm" and all(v < r[0] for v, r in zip(side, ranges)):
        return "length_m", (f"every length looks like metres, not millimetres ({evidence}): set "
                            "units.length: m")
    return None


# --------------------------------------------------------------------------- entry point


def check_conventions(source: str | Path | dict | Dataset, *, dataset: Dataset | None = None,
                      base_dir: str | Path | None = None, ratio: float = ALARM_RATIO,
                      consistent: float = CONSISTENT, warnings_only: bool = False) -> CheckReport:
    """Test the readings that could explain the data; see the module docstring.

    ``source``: an ``rwhe-dataset/1`` file, a folder (holding ``dataset.yaml``,
    or a public dataset), a parsed document (a dict; image paths resolve
    against ``base_dir``), or a :class:`Dataset` (its poses are written back in
    its own pose format to stand for the file's numbers).  ``dataset``: the
    same data already read (and its images detected), which saves reading and
    detecting again; the raw numbers still come from ``source``.

    A reading is reported when its residual is ``ratio`` times lower than the
    declared one's and the declared residual exceeds ``consistent``; a
    uniform unit mistake when every length is implausible.  ``warnings_only``: the
    alternative readings are fitted only where they could be reported (the declared
    reading's residual above ``consistent``, or not fitted); where it fits, the report
    holds the declared hypothesis alone (the same warnings and findings, fewer fits:
    ``rwhe calibrate`` needs nothing else).  Raises
    :class:`InputError` only for input the reader refuses; a dataset that
    cannot be fitted gives a report with notes and no warnings.
    """
    t0 = time.perf_counter()
    notes: list[str] = []
    doc, src = None, None
    if isinstance(source, Dataset):
        ds = source
        src = ds.source
    elif isinstance(source, dict):
        doc = source
        src = dataset.source if dataset is not None else "<document>"
    else:
        p = Path(source)
        if p.is_dir() and (p / "dataset.yaml").is_file():
            p = p / "dataset.yaml"
        src = str(p)
        if p.is_dir():
            from rwhe.datasets.format import read_dataset
            ds = dataset if dataset is not None else read_dataset(p)
        else:
            doc = _read_doc(p)
            base_dir = base_dir if base_dir is not None else p.resolve().parent
    if doc is not None:
        if dataset is not None:
            ds = dataset
        else:
            from rwhe.datasets.format import parse_dataset
            ds = parse_dataset(doc, source=src, base_dir=Path(base_dir or "."), detect=True)
        try:
            raw = raw_from_document(doc, ds)
        except (KeyError, TypeError, AttributeError):  # the dataset given is not this document's
            raw = raw_from_dataset(ds)
            caps = doc.get("captures") if isinstance(doc, dict) else None
            if isinstance(caps, list) and any(isinstance(c, dict) and c.get("joints") is not None for c in caps):
                notes.append("the captures give joints: their tool poses (the kinematics' forward kinematics) are "
                             "tested as written in the dataset's pose format")
            else:
                notes.append("the dataset's capture names are not the document's: the readings are tested on "
                             "the poses written back in its pose format")
    else:
        raw = raw_from_dataset(ds)
        notes.append("no file: the readings are tested on the poses written back in the dataset's "
                     f"pose format ({ds.pose_format})")
    setup = ds.setup
    obs, more = observations(ds)
    notes += more

    def report(hyps=(), warnings=(), findings=()) -> CheckReport:
        return CheckReport(src, setup, tuple(hyps), tuple(warnings), tuple(notes),
                           time.perf_counter() - t0, tuple(findings))

    if len(obs.keep) < 3:
        notes.append(f"{len(obs.keep)} usable captures: at least 3 are needed to test anything")
        return report()
    has_board_poses = len(obs.pose_rows) > 0
    readings = list(candidate_readings(raw, setup, has_board_poses, ds.board is not None and ds.has_corners))
    hyps = [evaluate(readings[0], raw, ds, obs)]        # the declared reading
    if not (warnings_only and math.isfinite(hyps[0].residual) and hyps[0].residual <= consistent):
        hyps += [evaluate(r, raw, ds, obs) for r in readings[1:]]
    if raw.pose_format == "halcon":
        notes.append("halcon poses carry their own units and order: only inversions and length scale tested")
    if has_board_poses:
        notes.append("tool and board poses both inverted fit exactly as well as the declared reading "
                     "(X and Z trade places): no fit can tell; a camera metres away from the flange "
                     "in the result would mean that")
    warnings, findings = [], []
    slips = unit_slips(ds)
    for i, fld, msg in slips:
        warnings.append(f"capture {ds.captures[i].name}: {fld}: {msg}")
        findings.append("unit_slip")
    declared = hyps[0]
    alts = [h for h in hyps[1:] if math.isfinite(h.residual)
            and not (slips and h.key.startswith("tool_length_"))]   # one capture's slip: not the whole file
    if not math.isfinite(declared.residual) and not alts:
        notes.append("no reading could be fitted (closed forms failed): nothing to compare")
    elif alts:
        best = min(alts, key=lambda h: h.residual)
        r = residual_ratio(declared.residual, best.residual)
        if r > ratio and declared.residual > consistent and best.rotation_rms_deg < EXPLAINED_ROTATION_DEG:
            by_key = {h.key: h for h in alts}
            close = [h for h in alts if h is not best and residual_ratio(h.residual, best.residual) < 2.0]
            evidence = (f"residual {short_number(best.residual)} against {short_number(declared.residual)} as "
                        f"declared: {short_number(r)}x lower")
            pair = {"tool_inverted", "board_inverted"}
            if best.key in pair and any(h.key in pair for h in close):
                text, order = _inversion_message(setup, by_key["tool_inverted"], by_key["board_inverted"])
                warnings.append(f"{text} ({evidence})")
                findings += order
            else:
                also = ("; nearly as good: " + ", ".join(h.description for h in close[:3])) if close else ""
                warnings.append(f"{best.fix} ({evidence}{also})")
                findings.append(best.key)
    B = np.stack([ds.captures[i].tool_pose for i in obs.keep])
    plaus = _plausibility(ds, obs, B, raw.length_unit)
    if plaus is not None:
        findings.append(plaus[0])
        warnings.append(plaus[1])
    return report(hyps, warnings, findings)


def calibrate_warnings(source: str | Path | dict | Dataset, dataset: Dataset | None = None) -> tuple[str, ...]:
    """The check as ``rwhe calibrate`` runs it: its warnings, each prefixed ``convention check:``.

    Never raises: a check that fails for any reason says so in one line and
    leaves the calibration to go on with the data as declared.
    """
    try:
        rep = check_conventions(source, dataset=dataset, warnings_only=True)
    except Exception as e:  # noqa: BLE001 - the check must not stop a calibration
        return (f"convention check: not run ({type(e).__name__}: {e})",)
    slips = rep.findings.count("unit_slip")           # listed first; the solve refuses them with the same text
    return tuple(f"convention check: {w}" for w in rep.warnings[slips:])


__all__ = ["Hypothesis", "CheckReport", "check_conventions", "calibrate_warnings", "refuse_unit_slips", "unit_slips",
           "ALARM_RATIO", "CONSISTENT", "EXPLAINED_ROTATION_DEG", "SLIP_RATIO", "REACH_M", "DISTANCE_M", "BOARD_M",
           "CHI2_6_MEDIAN", "ITERATIONS", "PLAUSIBLE_SIGMA_RAD"]
