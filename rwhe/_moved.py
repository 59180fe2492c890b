"""Old import paths, kept: the modules that moved into sub-packages (issue 13) still import
under their old names, as the same module objects (so ``from rwhe.solve import solve`` and a
monkeypatch of ``rwhe.markers`` both keep working).  New code uses the new paths."""

from __future__ import annotations

import importlib
import importlib.util
import sys

MOVED = {
    "rwhe.solve": "rwhe.estimation.batch",
    "rwhe.session": "rwhe.estimation.session",
    "rwhe.init": "rwhe.estimation.closed_form",
    "rwhe.motion": "rwhe.estimation.motion_pairs",
    "rwhe.scara": "rwhe.estimation.scara",
    "rwhe.diagnose": "rwhe.estimation.degeneracy",
    "rwhe.markers": "rwhe.estimation.robot_world",
    "rwhe.validation": "rwhe.estimation.validation",
    "rwhe.locate": "rwhe.estimation.locate",
    "rwhe.check": "rwhe.checks.conventions",
    "rwhe.consistency": "rwhe.checks.consistency",
    "rwhe.compare": "rwhe.checks.compare",
    "rwhe.study": "rwhe.checks.study",
    "rwhe.boards": "rwhe.vision.boards",
    "rwhe.render": "rwhe.vision.render",
    "rwhe.intrinsics": "rwhe.vision.intrinsics",
    "rwhe.exchange": "rwhe.io.exchange",
    "rwhe.journal": "rwhe.io.journal",
    "rwhe.kinematics": "rwhe.robot.kinematics",
    "rwhe.plan": "rwhe.robot.plan",
}


class _Alias:
    """A meta path finder and loader (the protocols: ``find_spec``; ``create_module`` and
    ``exec_module``).  Not derived from importlib.abc's classes: importing that module imports
    importlib.resources and tempfile, about 10 ms of every command's start."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):
        pass   # the new module ran on import


def install() -> None:
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.append(_Alias())
