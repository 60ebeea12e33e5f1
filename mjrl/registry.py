"""Register, list and make tasks.

Tasks come from the entry-point group ``mjrl.tasks``. Each entry point names
either a `Task` subclass or a callable returning an iterable of them. The
built-in suite in ``tasks/`` is registered the same way (entry point
``builtin``), so a third-party plugin is a first-class citizen::

    [project.entry-points."mjrl.tasks"]
    my_plugin = "my_package:MyTask"

A single Python file can also provide tasks (``--task-file my_task.py``):
every `Task` subclass defined in it is registered.

A plugin that fails never breaks the listing or the other tasks: an import
failure or a duplicate name is remembered and reported, naming the plugin, in
``mjrl tasks`` and when the task is asked for; a task that violates the Task
contract (missing or invalid MJCF, an action size that does not match the
model's actuators, a cost of the wrong shape or non-finite) is caught by
`Task.validate` when it is made. Every such fault is a `PluginError` whose
message names the plugin and the fault.
"""

from __future__ import annotations

import difflib
import importlib.util
import inspect
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path

from mjrl.errors import PluginError, UnknownTaskError
from mjrl.task import Task

GROUP = "mjrl.tasks"
BUILTIN = "built-in"


@dataclass
class TaskEntry:
    name: str
    cls: type[Task]
    source: str  # "built-in", "plugin <entry point> (<value>)" or "file <path>"


_registry: dict[str, TaskEntry] = {}
_broken: dict[str, str] = {}  # plugin (or plugin:task) -> error message
_contested: dict[str, list[str]] = {}  # task name -> every source providing it
_files: dict[Path, list[str]] = {}  # task file -> the task names it registered
_prefixes: dict[str, Callable[[str], Task]] = {}
_callbacks: list[Callable[[], object]] = []  # run once discovery completes
_discovered = False


def register(cls: type[Task], source: str = "user") -> type[Task]:
    """Register a Task subclass under ``cls.name``. Usable as a decorator.

    Raises `PluginError` if ``cls`` is not a named Task subclass or its name
    is taken by another class.
    """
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
    for fn in _register_hooks:
        fn(cls)
    return cls


_register_hooks: list[Callable[[type[Task]], object]] = []


def on_register(fn: Callable[[type[Task]], object]) -> None:
    """Call ``fn(cls)`` for every task class registered from now on (e.g. gymnasium ids)."""
    _register_hooks.append(fn)


def register_prefix(prefix: str, factory: Callable[[str], Task]) -> None:
    """Make ``make("<prefix>:<rest>")`` return ``factory("<rest>")`` (adapters)."""
    _prefixes[prefix] = factory


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def on_discovered(fn: Callable[[], object]) -> None:
    """Call ``fn()`` once the plugins are discovered: now if they can be, else later.

    Discovery waits while an entry point's module is itself being imported
    (``import my_plugin`` before ``import mjrl``), so a
    plugin is never recorded as broken just because of the import order.
    """
    _discover()
    if _discovered:
        fn()
    else:
        _callbacks.append(fn)


def _initializing(ep) -> bool:
    spec = getattr(sys.modules.get(ep.module), "__spec__", None)
    return bool(getattr(spec, "_initializing", False))


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    # The built-in suite first, so no plugin can shadow a built-in name.
    eps = sorted(entry_points(group=GROUP), key=lambda ep: (ep.name != "builtin", ep.name))
    if any(_initializing(ep) for ep in eps):
        return  # retried on the next use
    _discovered = True
    for ep in eps:
        source = BUILTIN if ep.name == "builtin" else f"plugin {ep.name} ({ep.value})"
        try:
            obj = ep.load()
            classes = [obj] if isinstance(obj, type) else list(obj())
        except (Exception, SystemExit) as exc:  # a broken plugin must not break the others
            _broken[ep.name] = f"{source} failed to load: {_one_line(exc)}"
            continue
        for cls in classes:
            _register_plugin_class(cls, source, ep.name)
    while _callbacks:
        _callbacks.pop(0)()


def _register_plugin_class(cls, source: str, plugin: str) -> None:
    name = getattr(cls, "name", "") or getattr(cls, "__name__", repr(cls))
    existing = _registry.get(getattr(cls, "name", None) or "")
    if existing is not None and existing.cls is not cls:
        if existing.source != BUILTIN:  # two plugins: neither wins; a built-in always does
            _contested.setdefault(cls.name, [existing.source]).append(source)
        _broken[f"{plugin}:{name}"] = (
            f"{source}: task name {cls.name!r} is already provided by {existing.source}; "
            "rename the task")
        return
    try:
        register(cls, source)
    except PluginError as exc:
        _broken[f"{plugin}:{name}"] = str(exc)


def load_task_file(path: str | Path) -> list[str]:
    """Import a Python file and register every Task subclass defined in it.

    Returns the names registered. Loading the same file again is a no-op.
    Raises `PluginError` naming the file if it is missing, fails to import,
    defines no task, or reuses a name already taken.
    """
    _discover()
    if "\x00" in str(path):
        raise PluginError(f"task file {str(path)!r} is not a file name: it contains a NUL "
                          "character")
    path = Path(path).expanduser().resolve()
    if path in _files:
        return list(_files[path])
    source = f"file {path}"
    if not path.is_file():
        raise PluginError(f"task file {path} does not exist; pass the path of a .py file "
                          "that defines mjrl.Task subclasses")
    module_name = f"mjrl_task_file_{abs(hash(str(path))):x}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"task file {path} cannot be imported (is it a .py file?)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # sys.exit() in the file is its failure too
        sys.modules.pop(module_name, None)
        raise PluginError(f"task file {path} failed to import: {_one_line(exc)}") from None
    classes = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
               if issubclass(obj, Task) and obj.__module__ == module_name and obj.name]
    if not classes:
        raise PluginError(f"task file {path} defines no mjrl.Task subclass with a `name`")
    for cls in classes:
        existing = _registry.get(cls.name)
        if existing is not None and existing.cls is not cls:
            raise PluginError(f"{source}: task name {cls.name!r} is already provided by "
                              f"{existing.source}; rename the task")
    for cls in classes:
        register(cls, source)
    _files[path] = [cls.name for cls in classes]
    return list(_files[path])


def names() -> list[str]:
    """Names of every registered task, sorted."""
    _discover()
    return sorted(_registry)


def entries() -> list[TaskEntry]:
    """Every registered task, sorted by name."""
    _discover()
    return [_registry[n] for n in sorted(_registry)]


def broken_plugins() -> dict[str, str]:
    """Plugins (or plugin tasks) that failed to load, with their error messages."""
    _discover()
    return dict(_broken)


def source_of(name: str) -> str:
    """Where the task ``name`` comes from: built-in, a plugin or a task file."""
    _discover()
    entry = _registry.get(name)
    return entry.source if entry else "unknown"


def task_class(name: str, task_file: str | Path | None = None) -> type[Task] | None:
    """The class registered under ``name`` (after loading ``task_file``, if given),
    without making the task; None for an adapter name (``gym:...``), a name no task
    has, or one that two plugins claim (`make` explains those)."""
    _discover()
    if task_file:
        load_task_file(task_file)
    entry = _registry.get(name)
    return None if entry is None or name in _contested else entry.cls


def make(name: str, *, task_file: str | Path | None = None, options=None,
         validate: bool = True) -> Task:
    """Instantiate and validate the task registered under ``name``.

    Args:
        name: a registered task name, or ``<prefix>:<rest>`` for an adapter.
        task_file: a Python file to load tasks from first (see `load_task_file`).
        options: task options (``TaskOptions``, ``key=value`` strings or a dict;
            see :mod:`mjrl.task_options`) applied to the task.
        validate: run `Task.validate` (on by default).

    Raises:
        UnknownTaskError: no task has that name.
        PluginError: the task's plugin is broken; the message names it and the fault.
        ConfigError: an invalid task option.
    """
    _discover()
    if task_file:
        load_task_file(task_file)
    prefix, sep, rest = name.partition(":")
    if sep and prefix in _prefixes:
        task = _prefixes[prefix](rest)
        source = f"adapter {prefix}"
    else:
        entry = _entry(name)
        source = entry.source
        try:
            task = entry.cls()
        except PluginError as exc:
            raise PluginError(f"{source}: {exc}") from None
        except Exception as exc:
            raise PluginError(f"{source}: task {name!r} failed to construct: "
                              f"{_one_line(exc)}") from None
    task.source = source
    if validate:
        _validated(task, source)
    if options is not None:
        from mjrl.task_options import with_options

        wrapped = with_options(task, options)
        if wrapped is not task:
            wrapped.source = source
            task = _validated(wrapped, source) if validate else wrapped
    return task


def _entry(name: str) -> TaskEntry:
    if name in _contested:
        raise PluginError(f"task name {name!r} is provided by " + " and by ".join(
            _contested[name]) + "; uninstall one of them or rename its task")
    entry = _registry.get(name)
    if entry is not None:
        return entry
    known = sorted(_registry)
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
    hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
    broken = "".join(f" ({msg})" for msg in _broken.values())
    raise UnknownTaskError(
        f"unknown task {name!r}.{hint} Known tasks: {', '.join(known)}.{broken}"
    )


def _validated(task: Task, source: str) -> Task:
    try:
        return task.validate()
    except PluginError as exc:
        raise PluginError(f"{source}: {exc}") from None


def reset() -> None:
    """Forget every registered task; the next use rediscovers the plugins (for tests)."""
    global _discovered
    _registry.clear()
    _broken.clear()
    _contested.clear()
    _files.clear()
    _discovered = False
