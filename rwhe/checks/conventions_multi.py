"""The convention check per camera of a several-camera file (``rwhe check``, and ``rwhe calibrate``
before it solves; :mod:`rwhe.checks.conventions` for one camera).

A wrong convention (tool poses inverted, millimetres read as metres, an Euler order, a
quaternion order) is a property of the robot readings and of each camera's observations, so
each camera is tested on its own: every camera-board pair whose views go through the robot
(:meth:`rwhe.rig.MultiDataset.through_robot_pairs`) is a single-camera dataset
(:meth:`rwhe.rig.MultiDataset.pair_dataset`) that :func:`rwhe.checks.conventions.check_conventions`
tests as it tests one camera (the poses written back in the file's pose format and units).  A pair
whose camera and board ride on one frame never meets the robot readings and has nothing to test.
"""

from __future__ import annotations

from dataclasses import dataclass

from rwhe.checks.conventions import ALARM_RATIO, CheckReport, check_conventions
from rwhe.rig import MultiDataset

__all__ = ["MultiCheckReport", "check_multi_conventions", "multi_calibrate_warnings"]

#: The single-camera check's note about a dataset given without its file: said once here instead.
_WRITTEN_BACK = "no file: the readings are tested on the poses written back"


@dataclass(frozen=True)
class MultiCheckReport:
    """One :class:`rwhe.checks.conventions.CheckReport` per camera-board pair (``pairs``:
    ``((camera, board), report)``) and the pairs not tested (``untested``, why)."""

    source: str | None
    pairs: tuple
    untested: tuple = ()

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every pair's warnings, each prefixed ``camera C, board B:``."""
        return tuple(f"camera {c}, board {b}: {w}" for (c, b), rep in self.pairs for w in rep.warnings)

    @property
    def alarm(self) -> bool:
        return bool(self.warnings)

    @property
    def exit_code(self) -> int:
        """0: the declared conventions are the best for every camera; 1: not for some."""
        return 1 if self.alarm else 0

    def format(self) -> str:
        out = [f"convention check of {self.source or 'the dataset'}, per camera ({len(self.pairs)} camera-board "
               "pairs through the robot; each camera's poses written back in the file's pose format and units)"]
        for (c, b), rep in self.pairs:
            out.append(f"\n== camera {c}, board {b} ({rep.setup.value}, {len(rep.hypotheses)} hypotheses)")
            if rep.hypotheses:
                out.append(rep.table())
            if rep.warnings:
                out += [f"WARNING: {w}" for w in rep.warnings]
            elif rep.hypotheses:
                out.append("the declared conventions explain this camera's data best")
            out += [f"note: {n}" for n in rep.notes if not n.startswith(_WRITTEN_BACK)]
        out += [f"note: {u}" for u in self.untested]
        return "\n".join(out)


def check_multi_conventions(ds: MultiDataset, *, ratio: float = ALARM_RATIO) -> MultiCheckReport:
    """Test every camera-board pair through the robot (the module docstring)."""
    pairs = []
    for cam, board in ds.through_robot_pairs():
        rep: CheckReport = check_conventions(ds.pair_dataset(cam, board), ratio=ratio)
        pairs.append(((cam, board), rep))
    seen = {(c, b) for c, b in ds.through_robot_pairs()}
    untested = tuple(f"camera {c.name} and board {b.name} both ride on the {c.on}: their views never meet the "
                     "robot readings, nothing to test" for c in ds.cameras for b in ds.boards
                     if (c.name, b.name) not in seen and ds.observations(c.name, b.name))
    return MultiCheckReport(ds.source, tuple(pairs), untested)


def multi_calibrate_warnings(ds: MultiDataset) -> tuple[str, ...]:
    """The check as ``rwhe calibrate`` runs it on several cameras: its warnings, each prefixed
    ``convention check:``.  Never raises (a check that fails says so in one line)."""
    try:
        rep = check_multi_conventions(ds)
    except Exception as e:  # noqa: BLE001 - the check must not stop a calibration
        return (f"convention check: not run ({type(e).__name__}: {e})",)
    return tuple(f"convention check: {w}" for w in rep.warnings)
