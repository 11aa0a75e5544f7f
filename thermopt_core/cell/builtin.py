"""The built-in tasks of report §6.1, shipped as JSON files in ``tasks/``."""

from __future__ import annotations

from pathlib import Path

from .task import Task, TaskError, load_task

__all__ = ["BUILTIN_TASKS", "builtin_task", "task_from_name_or_file"]

_DIR = Path(__file__).with_name("tasks")
BUILTIN_TASKS: tuple[str, ...] = (
    "simple",
    "pick_and_place",
    "pick_and_place_6kg",
    "pick_and_place_9",
    "load_unload",
)


def builtin_task(name: str) -> Task:
    """A built-in task by name (``simple``, ``pick_and_place``, …)."""
    if name not in BUILTIN_TASKS:
        raise TaskError(
            [("task", f"unknown built-in task {name!r}; choose one of {', '.join(BUILTIN_TASKS)}")]
        )
    path = _DIR / f"{name}.json"
    return load_task(path.read_text(encoding="utf-8"), source=str(path))


def task_from_name_or_file(ref: str) -> Task:
    """A built-in task name, or the path of a task JSON file."""
    if ref in BUILTIN_TASKS:
        return builtin_task(ref)
    path = Path(ref)
    if not path.is_file():
        raise TaskError(
            [("task", f"{ref!r} is neither a built-in task ({', '.join(BUILTIN_TASKS)}) nor a readable file")]
        )
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise TaskError(
            [("task", f"{ref!r} is not UTF-8 text (byte {exc.start}): save the task as UTF-8 JSON")]
        ) from None
    return load_task(text, source=str(path))
