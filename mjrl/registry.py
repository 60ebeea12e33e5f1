"""Register, list and make tasks.

Tasks come from the entry-point group ``mjrl.tasks``. Each entry point names
either a `Task` subclass or a callable returning an iterable of them. The
built-in suite in ``tasks/`` is registered the same way, so a third-party
plugin is a first-class citizen::

    [project.entry-points."mjrl.tasks"]
    my_plugin = "my_package:MyTask"

A plugin that fails to load never breaks the listing or the other tasks: the
failure is remembered and reported, naming the plugin, when it matters.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from importlib.metadata import entry_points

from mjrl.errors import PluginError, UnknownTaskError
from mjrl.task import Task

GROUP = "mjrl.tasks"


@dataclass
class TaskEntry:
    name: str
    cls: type[Task]
    source: str  # "built-in" or "plugin <entry point name> (<value>)"


_registry: dict[str, TaskEntry] = {}
_broken: dict[str, str] = {}  # plugin name -> error message
_discovered = False


def register(cls: type[Task], source: str = "user") -> type[Task]:
    """Register a Task subclass under ``cls.name``. Usable as a decorator."""
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise PluginError(f"{source}: {cls!r} is not a subclass of mjrl.Task")
    if not cls.name:
        raise PluginError(f"{source}: task class {cls.__name__} has no `name`")
    existing = _registry.get(cls.name)
    if existing is not None and existing.cls is not cls:
        raise PluginError(
            f"{source}: task name {cls.name!r} is already provided by {existing.source}; "
            "rename the task"
        )
    _registry[cls.name] = TaskEntry(cls.name, cls, source)
    return cls


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    _discovered = True
    for ep in entry_points(group=GROUP):
        source = "built-in" if ep.name == "builtin" else f"plugin {ep.name} ({ep.value})"
        try:
            obj = ep.load()
            classes = [obj] if isinstance(obj, type) else list(obj())
            for cls in classes:
                register(cls, source)
        except Exception as exc:  # a broken plugin must not break the others
            _broken[ep.name] = f"plugin {ep.name} ({ep.value}) failed to load: " + " ".join(
                f"{type(exc).__name__}: {exc}".split()
            )


def names() -> list[str]:
    """Names of every registered task, sorted."""
    _discover()
    return sorted(_registry)


def entries() -> list[TaskEntry]:
    """Every registered task, sorted by name."""
    _discover()
    return [_registry[n] for n in sorted(_registry)]


def broken_plugins() -> dict[str, str]:
    """Plugins that failed to load, with their error messages."""
    _discover()
    return dict(_broken)


def make(name: str) -> Task:
    """Instantiate the task registered under ``name``.

    Names with a prefix are adapters: ``gym:<id>``, ``dmc:<domain>-<task>``.
    """
    if ":" in name:
        from mjrl import envs

        return envs.make_adapter(name)
    _discover()
    entry = _registry.get(name)
    if entry is None:
        known = names()
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
        hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
        broken = "".join(f" ({msg})" for msg in _broken.values())
        raise UnknownTaskError(
            f"unknown task {name!r}.{hint} Known tasks: {', '.join(known)}.{broken}"
        )
    try:
        return entry.cls()
    except Exception as exc:
        raise PluginError(f"{entry.source}: task {name!r} failed to construct: {exc}") from None
