"""Readable text tables of a result, for the console."""

from __future__ import annotations

import math

import numpy as np

from rwhe.poses import matrix_to_rotvec
from rwhe.result import Result


def _fmt_pose(T: np.ndarray) -> str:
    t = T[:3, 3] * 1000.0
    rv = np.degrees(matrix_to_rotvec(T[:3, :3]))
    return (f"t = [{t[0]:9.3f} {t[1]:9.3f} {t[2]:9.3f}] mm   "
            f"rotvec = [{rv[0]:8.4f} {rv[1]:8.4f} {rv[2]:8.4f}] deg")


def _sigma_lines(result: Result) -> list[str]:
    """One sigma line per unknown; a held component shows "held" in place of its sigma.

    Translation sigmas are along the pose's own axes (the covariance's tangent), except for a pose
    with a held translation: those are held along the parent axes (the printed ``t``), so its line
    gives all three in the parent frame.
    """
    own, parent = result.sigmas("own"), result.sigmas("parent")
    held = set(result.fixed)
    out = {}
    for name in result.poses:
        if name not in own:
            continue
        t_held = any(f"{name}.{c}" in held for c in ("tx", "ty", "tz"))
        s = parent[name] if t_held else own[name]
        cell = lambda c, text: f"{'held':>{len(text)}s}" if f"{name}.{c}" in held else text
        t = " ".join(cell(c, f"{s[3 + i] * 1e3:9.3f}") for i, c in enumerate(("tx", "ty", "tz")))
        r = " ".join(cell(c, f"{math.degrees(s[i]):8.4f}") for i, c in enumerate(("rx", "ry", "rz")))
        frame = "(t along the parent frame's axes, r own frame)" if t_held else "(own frame)"
        out[name] = f"{'  sigma':14s} t = [{t}] mm   r      = [{r}] deg  {frame}"
    return out


def _held_lines(result: Result) -> list[str]:
    gauge = f"{result.setup.board_name}.tz" if result.setup.scara else None
    lines = []
    if gauge in result.fixed:
        lines.append(f"held: {gauge} at 0 (SCARA: the data cannot determine it; rwhe scara-z recovers it from a "
                     "touch measurement)")
    mine = [f for f in result.fixed if f != gauge]
    if mine:
        lines.append(f"held: {', '.join(mine)} (fixed: no sigma)")
    return lines


def _noise_line(est: dict, field_sigmas=None) -> str:
    """``field_sigmas``: the robot-error field's (6,) prior sigmas (rad, m), where the solve took the field: the
    robot's noise is then its independent part, and the field's is said beside it."""
    parts = []
    if est.get("robot_rotation_deg") is not None:
        robot = f"robot {est['robot_rotation_deg']:.4g} deg, {est['robot_translation_m'] * 1e3:.4g} mm"
        if field_sigmas is not None:
            fs = np.asarray(field_sigmas, float)
            robot += (f" independent, plus a field of prior sigma {math.degrees(float(np.mean(fs[:3]))):.4g} deg, "
                      f"{float(np.mean(fs[3:])) * 1e3:.4g} mm")
        parts.append(robot)
    if est.get("joints_deg") is not None:
        parts.append(f"joints {est['joints_deg']:.4g} deg ({est['joints_m'] * 1e3:.4g} mm prismatic)")
    if est.get("pixel_px") is not None:
        parts.append(f"pixel {est['pixel_px']:.4g} px")
    if est.get("board_rotation_deg") is not None:
        parts.append(f"board pose {est['board_rotation_deg']:.4g} deg, {est['board_translation_m'] * 1e3:.4g} mm")
    rounds = est.get("rounds")
    return (f"noise estimated from the residuals (sigma per axis{f', {rounds} rounds' if rounds else ''}): "
            + "; ".join(parts))


#: below this ratio of the next branch's misfit to the best's, the report says the branches are hardly told apart
NEAR_BRANCH = 1.05


def _robot_errors_line(rec: dict) -> str:
    """Which robot-error model the solve used and why (``Result.extra["robot_errors"]``)."""
    from rwhe.estimation.robot_field import AUTO_LOG_BF
    line = f"robot errors: {rec['model']}"
    if rec["model"] == "correlated":
        over = "tool position and orientation" if rec.get("lever") else "tool position"
        line += (f" (a field over {over}, amplitude x{rec.get('amplitude', float('nan')):.3g}, length "
                 f"{rec.get('length_radius', float('nan')):.3g} workspace radii, plus independent noise "
                 f"x{rec.get('scale', float('nan')):.3g}; of the given robot sigmas)")
    li, lf = rec.get("log_evidence_independent"), rec.get("log_evidence_field")
    if li is not None and lf is not None:
        bar = rec.get("field_bar", AUTO_LOG_BF)
        line += (f"; log evidence field - independent {lf - li:+.1f} (auto takes the field above +{bar:g}"
                 + (" here: --estimate-noise, and independent noise would have to grow" if bar != AUTO_LOG_BF
                    else "") + ")")
    chk = rec.get("predictive_check") or rec.get("predictive_check_positive")
    if chk is not None:
        from rwhe.estimation.field_check import REFUSE_T
        line += (f"; blocked check on the training captures: field / independent held-out RMS {chk['ratio']:.2f}, "
                 f"t {chk['t']:+.1f} (auto refuses the field from t {REFUSE_T:+g})")
    if rec.get("pixel_px_pnp") is not None:
        line += f"; pixel sigma from the captures' own PnP {rec['pixel_px_pnp']:.3f} px"
    bk = rec.get("log_bayes_factor_kinematics")
    if bk is not None:
        line += (f"; log Bayes factor of the calibrated kinematics against the nominal chain {bk:+.1f} ("
                 + ("above" if rec["model"] == "kinematics" else "not above") + f" +{AUTO_LOG_BF:g}: "
                 + ("calibrated" if rec["model"] == "kinematics" else "the nominal chain kept") + ")")
    ik = rec.get("joints_from_tool_poses")
    if ik and ik.get("branch"):
        line += (f"; joint readings recovered from the tool poses by the model's inverse kinematics, branch "
                 f"{ik['branch']} (the data's best of {ik['branches']} reaching every capture")
        ratio = ik.get("next_misfit_ratio")
        if ratio is not None and ratio < NEAR_BRANCH:
            line += (f"; the next, {ik['next_branch']}, fits within {100 * (ratio - 1):.1f} %: the data hardly tell "
                     "them apart (more captures, or the joints, decide)")
        line += ")"
    if rec.get("joint_noise_scale", 1.0) != 1.0:
        line += f"; joint noise raised {rec['joint_noise_scale']:.3g}x to the kinematic fit's"
    if rec.get("kinematics_refused"):
        line += f"; {rec['kinematics_refused']}"
    return line


def held_by_reason(held) -> list[str]:
    """The held parameters ``(name, reason)`` one line per reason, in the order met, each joint's named once:
    ``absorbed by T_base_board: joint 1 origin rotation x, y, z, origin translation x, y, offset; joint 2 ...``."""
    import re

    groups: dict[str, dict[str, list[str]]] = {}
    for name, reason in held:
        m = re.fullmatch(r"(joint \d+) (.+)", name)
        joint, what = (m.group(1), m.group(2)) if m else (name, "")
        groups.setdefault(reason, {}).setdefault(joint, []).append(what)
    lines = []
    for reason, joints in groups.items():
        parts = []
        for joint, whats in joints.items():
            words, last = [], None
            for w in whats:                   # "origin rotation x, y, z": the shared words once
                head, _, axis = w.rpartition(" ")
                if head and head == last and len(axis) == 1:
                    words.append(axis)
                else:
                    words.append(w)
                    last = head if len(axis) == 1 else None
            named = ", ".join(w for w in words if w)
            parts.append(f"{joint} {named}" if named else joint)
        lines.append(f"{reason}: " + "; ".join(parts))
    return lines


def kinematics_lines(kin) -> list[str]:
    """The calibrated kinematics (``Result.kinematics``) in a few lines: how many parameters were
    calibrated, the largest changes with their sigmas, the held ones with why, the weak ones."""
    names = kin.nominal.param_names()
    sig = kin.sigmas
    free = np.flatnonzero(kin.free)

    def fmt(i):
        mm = (i % 7) in (3, 4, 5) or (i % 7 == 6 and kin.nominal.joints[i // 7].type == "prismatic")
        f, unit = (1e3, "mm") if mm else (180 / np.pi, "deg")
        return f"{names[i]} {kin.params[i] * f:+.3g} ± {sig[i] * f:.2g} {unit}"

    big = sorted(free, key=lambda i: -abs(kin.params[i]) / (sig[i] if np.isfinite(sig[i]) and sig[i] > 0 else 1))
    lines = [f"kinematics ({kin.mode}): {len(free)} parameter(s) calibrated, {len(kin.held)} held at nominal"
             + ("; largest changes: " + ", ".join(fmt(i) for i in big[:3]) if len(free) else "")]
    if kin.held:
        lines += ["  held, " + line for line in held_by_reason(kin.held)]
    if kin.weak:
        lines.append("  weak (the data alone determine them worse than their prior tolerance): " + ", ".join(kin.weak))
    return lines


def format_result(result: Result) -> str:
    """The result as a few lines of text: poses, sigmas, errors, worst captures."""
    lines = [f"setup {result.setup.value}, method {result.method} (initialised by {result.init_method}), "
             f"{len(result.captures)} captures, {len(result.iterations) - 1} iterations"]
    sig = _sigma_lines(result)
    for name, T in result.poses.items():
        lines.append(f"{name:14s} {_fmt_pose(T)}")
        if name in sig:
            lines.append(sig[name])
    lines += _held_lines(result)
    est = getattr(result, "noise_estimated", None)            # a motion-pair result has none
    rec = (getattr(result, "extra", None) or {}).get("robot_errors")
    if est is not None:
        lines.append(_noise_line(est, rec.get("field_sigmas") if rec and rec.get("model") == "correlated" else None))
    if rec:
        lines.append(_robot_errors_line(rec))
    if getattr(result, "kinematics", None) is not None:
        lines += kinematics_lines(result.kinematics)
    e = result.errors
    lines.append(f"pose-chain error (reported tool poses): translation rms {e.translation_rms * 1e3:.3f} mm, "
                 f"max {e.translation_max * 1e3:.3f} mm; rotation rms {e.rotation_rms_deg:.4f} deg, "
                 f"max {e.rotation_max_deg:.4f} deg")
    if result.errors_corrected is not None:
        c = result.errors_corrected
        lines.append(f"pose-chain error (corrected tool poses): translation rms {c.translation_rms * 1e3:.3f} mm, "
                     f"rotation rms {c.rotation_rms_deg:.4f} deg")
    if e.reprojection_rms_px is not None:
        per = [(c.reprojection_rms_px, c.name) for c in result.captures if c.reprojection_rms_px is not None]
        worst = sorted(per, reverse=True)[:3]
        lines.append(f"reprojection rms {e.reprojection_rms_px:.3f} px; worst captures: "
                     + ", ".join(f"{n} {v:.3f} px" for v, n in worst))
    if result.camera_refined is not None:
        k = result.camera_refined.intrinsics_vector()
        s = result.intrinsics_sigma if result.intrinsics_sigma is not None else np.full(9, np.nan)
        names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
        lines.append("intrinsics: " + ", ".join(f"{n} {v:.5g} ± {sv:.2g}" for n, v, sv in zip(names, k, s)))
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def write_result(args, result) -> None:
    """``rwhe calibrate``'s output: ``result`` to ``args.out`` unless it is degenerate and not ``--force``d
    (then a line says why not)."""
    from rwhe import progress

    if args.out and (not result.degenerate or args.force):
        progress.stage(f"writing {args.out}")
        result.write(args.out)
        print(f"wrote {args.out}" + (" (marked degenerate)" if result.degenerate else ""))
    elif args.out:
        print(f"not written: {args.out} (the data leaves components undetermined; --force writes it, "
              "marked degenerate)")
