"""The ``rwhe`` command line.

Exit status: 0 success; 2 bad input (one message naming file, capture and
field; nothing is written), including output paths that cannot be written
or are an input (checked before any work); 3 the data cannot determine the
unknowns (a diagnosis on stderr says which components and what motion is
missing; nothing is written unless ``--force``, which writes the result
marked ``"degenerate": true``); 1 anything unexpected (one line saying what
was being done; ``--debug`` prints the traceback); 130 interrupted (Ctrl-C);
141 the reader of stdout went away (``rwhe ... | head``).

Warnings print as one line each, ``rwhe: warning: ...``; long steps
(detection, noise estimation, split check, study) print progress on stderr
once they have run a second (``--quiet``: none).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from rwhe.cli.args import EXIT_DEGENERATE, EXIT_INPUT, Parser, input_paths, output_paths
from rwhe.errors import DegenerateError, InputError, RwheError

EXIT_INTERRUPTED = 130      # 128 + SIGINT, as a shell reports it
EXIT_PIPE = 141             # 128 + SIGPIPE: the reader of our output went away

#: One module per subcommand, in ``rwhe --help`` order; each has ``register(subparsers)`` (its options,
#: the files it reads and writes, its command function) and imports neither cv2 nor rerun nor gtsam.
COMMANDS = {
    "calibrate": "calibrate", "simulate": "simulate", "demo": "demo", "scara-z": "scara_z", "locate": "locate",
    "markers": "markers", "view": "view", "convert": "convert", "board": "board", "detect": "detect",
    "intrinsics": "intrinsics", "plan": "plan", "capture": "capture", "compare": "compare", "study": "study",
    "locate-object": "locate_object", "check": "check", "predict": "predict",
    "import-bag": "import_bag", "export": "export",                # issue 17: ROS in and out (docs/ros.md)
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``argv`` naming a subcommand, only that subcommand's (the other
    modules are not imported: about 80 ms of CPU of a one-second ``rwhe calibrate``, issue 16)."""
    p = Parser(prog="rwhe", description="Robot-world and hand-eye calibration")
    sub = p.add_subparsers(dest="command", required=True)
    word = None if argv is None else _subcommand(argv)
    for module in [COMMANDS[word]] if word in COMMANDS else dict.fromkeys(COMMANDS.values()):
        importlib.import_module(f"rwhe.cli.{module}").register(sub)
    _add_common_options(p, sub)
    return p


def _subcommand(argv: list[str]) -> str | None:
    """The first word of ``argv`` that is no option: the subcommand (rwhe's own options take no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def check_before_work(args) -> None:
    """Every refusal that needs no work, before any: the command's own (``before_work``), --spawn's
    display, output paths that cannot be written or are an input."""
    from rwhe.cli.console import has_display
    from rwhe.io.atomic import check_output_paths
    before = getattr(args, "before_work", None)
    if before is not None:
        before(args)
    if getattr(args, "spawn", False) is True and not has_display():
        raise InputError("no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset); write a "
                         "recording with --rrd FILE and serve it with: rwhe view FILE --web", field="--spawn")
    check_output_paths(output_paths(args), input_paths(args))


def _add_common_options(parser: argparse.ArgumentParser, sub) -> None:
    """--debug and --quiet before or after the subcommand, --version on rwhe itself."""
    from rwhe import __version__
    parser.add_argument("--version", action="version", version=f"rwhe {__version__}")
    parser.add_argument("--debug", action="store_true", help="print the traceback of an unexpected error")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    done = set()
    for sp in sub.choices.values():
        if id(sp) in done:
            continue
        done.add(id(sp))
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="print the traceback of an unexpected error")
        sp.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress lines")


def main(argv: list[str] | None = None) -> int:
    """Run the command line: the exit status (see the module docstring); never a bare traceback."""
    import warnings

    from rwhe import progress
    from rwhe.cli import console
    debug = argv is not None and "--debug" in argv or argv is None and "--debug" in sys.argv[1:]
    undo_stderr = console.stderr_copy()
    old_hook = progress.set_hook(None)
    old_format = warnings.formatwarning
    printer = None
    progress.stage(None)
    console.reset_warnings()
    try:
        words = sys.argv[1:] if argv is None else argv
        args = build_parser(words).parse_args(words)
        debug = getattr(args, "debug", False)
        if not debug:
            warnings.formatwarning = console.format_warning
        if not getattr(args, "quiet", False):
            printer = console.ProgressPrinter(sys.stderr)
            progress.set_hook(printer)
        check_before_work(args)
        progress.stage(f"running rwhe {args.command}")
        code = args.func(args)
        sys.stdout.flush()
        return code
    except InputError as e:
        _end(printer)
        print(f"rwhe: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except DegenerateError as e:
        _end(printer)
        print(f"rwhe: cannot calibrate: {e}", file=sys.stderr)
        return EXIT_DEGENERATE
    except RwheError as e:
        _end(printer)
        print(f"rwhe: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return _interrupted(printer)
    except BrokenPipeError:
        console.silence_stdout()
        return EXIT_PIPE
    except Exception as e:
        _end(printer)
        if _caused_by_interrupt(e):       # Ctrl-C inside an extension's import comes back as ImportError
            return _interrupted(printer)
        if debug:
            import traceback
            traceback.print_exc()
        doing = progress.current() or "starting"
        if isinstance(e, OSError) and e.strerror:
            what = f"{e.strerror}" + (f": {e.filename}" if e.filename else "")
            print(f"rwhe: error while {doing}: {what}", file=sys.stderr)
        else:
            print(f"rwhe: internal error while {doing}: {type(e).__name__}: {e}"
                  + ("" if debug else " (run again with --debug for the traceback)"), file=sys.stderr)
        return 1
    finally:
        _end(printer)
        progress.set_hook(old_hook)
        warnings.formatwarning = old_format
        undo_stderr()


def run() -> None:
    """The process's entry point (the ``rwhe`` script, ``python -m rwhe.cli``): :func:`main`'s status as the
    exit status.  After a Ctrl-C the process ends by ``os._exit(130)`` once the exit functions have run and the
    streams are flushed.  CPython keeps one process-wide flag of an unhandled KeyboardInterrupt, which the
    interrupt sets when it lands in code run by a string ``exec``/``eval`` (the standard library's too:
    dataclasses make their methods so) although :func:`main` handles it, and under ``python -m`` it then exits by
    re-raising SIGINT: a parent saw -2, not 130, in 3 of 30 interrupted studies under strace (SIGINT reset to its
    default, then ``kill(self, SIGINT)``).  The installed script's path does not read the flag; a shell reports
    both as 130.  With ``run`` both paths give 130 (40 of 40)."""
    code = main()
    if code == EXIT_INTERRUPTED:
        import atexit
        import os
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)
    else:
        sys.exit(code)


def _interrupted(printer) -> int:
    from rwhe import progress
    _end(printer)
    print("rwhe: interrupted" + (f" while {progress.current()}" if progress.current() else ""), file=sys.stderr)
    return EXIT_INTERRUPTED


def _caused_by_interrupt(e: BaseException) -> bool:
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _end(printer) -> None:
    if printer is not None:
        try:
            printer.end_line()
        except (OSError, ValueError):
            pass


if __name__ == "__main__":
    run()
