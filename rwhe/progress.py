"""Progress of long steps, reported through one optional module-level hook.

Library code never prints.  It calls :func:`step` (or wraps a loop in
:func:`track`) with a short task name and a count; whatever hook is set gets
``hook(task, done, total)``.  With no hook (the default, and every library
use) the calls only remember the current task, so that an unexpected error
can say what was being done (:func:`current`).  The command line sets a hook
that prints to stderr (see ``rwhe.cli``).

    from rwhe import progress
    progress.set_hook(lambda task, done, total: print(task, done, total))
"""

from __future__ import annotations

from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")
Hook = Callable[[str, int, "int | None"], None]

_hook: Hook | None = None
_task: str | None = None


def set_hook(hook: Hook | None) -> Hook | None:
    """Set the progress hook (None: none); returns the previous one."""
    global _hook
    old, _hook = _hook, hook
    return old


def current() -> str | None:
    """The task last reported (None before any)."""
    return _task


def stage(task: str | None) -> None:
    """Name what is being done now, without a count (error messages use it)."""
    global _task
    _task = task


def step(task: str, done: int, total: int | None = None) -> None:
    """``done`` of ``total`` units of ``task`` are finished (0 at the start)."""
    global _task
    _task = task
    if _hook is not None:
        _hook(task, done, total)


def track(items: Iterable[T], total: int | None, task: str) -> Iterator[T]:
    """Yield ``items``, reporting ``task`` after each (and 0 before the first)."""
    step(task, 0, total)
    n = 0
    for item in items:
        yield item
        n += 1
        step(task, n, total)
