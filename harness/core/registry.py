"""One typed registry for methods, tasks and suites.

Entries are lazy ("package.module:attr" strings resolved on first use), so listing what exists never
imports a simulator. Duplicate names are refused; an unknown name is answered with near matches.
Third-party packages add entries through the entry-point groups `harness.methods`, `harness.tasks`,
`harness.suites` (pyproject.toml), so a user's own method joins every suite with `pip install`.
"""

from __future__ import annotations

import difflib
import importlib
import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Callable, Generic, Iterator, TypeVar

from harness.core.errors import HarnessError

T = TypeVar("T")


class UnknownNameError(HarnessError, KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class DuplicateNameError(HarnessError):
    pass


class PluginWarning(UserWarning):
    """A plugin entry point that was not loaded (its name is taken); the other plugins still are."""


@dataclass
class _Entry:
    target: Any  # an object, or a "module:attr" string not yet imported
    origin: str  # "builtin" or the distribution that registered it
    metadata: dict[str, Any]


class Registry(Generic[T]):
    def __init__(self, kind: str, base: type | None = None, entry_point_group: str | None = None,
                 check: Callable[[Any], bool] | None = None) -> None:
        self.kind = kind
        self.base = base
        self.check = check
        self.entry_point_group = entry_point_group
        self._entries: dict[str, _Entry] = {}
        self._plugins_loaded = False
        self.plugin_problems: list[str] = []  # plugin entries refused (name taken, bad name)

    # -- registration ----------------------------------------------------------------------
    def register(self, name: str, target: Any, *, origin: str = "builtin", **metadata: Any) -> None:
        if not name or name != name.strip():
            raise ValueError(f"{self.kind} name must be a non-empty string without outer spaces: {name!r}")
        if name in self._entries:
            prev = self._entries[name].origin
            raise DuplicateNameError(
                f"{self.kind} {name!r} is already registered (by {prev}); "
                f"pick another name or unregister the first one")
        self._entries[name] = _Entry(target, origin, dict(metadata))

    def decorator(self, name: str, **metadata: Any) -> Callable[[T], T]:
        def wrap(obj: T) -> T:
            self.register(name, obj, **metadata)
            return obj
        return wrap

    def unregister(self, name: str) -> None:
        self._entries.pop(name, None)

    # -- lookup ----------------------------------------------------------------------------
    def _load_plugins(self) -> None:
        """Register the entry points of the group, once. A plugin entry whose name is taken is refused
        and reported (`plugin_problems`, and a warning); the other plugins still load."""
        if self._plugins_loaded or not self.entry_point_group:
            return
        self._plugins_loaded = True
        for ep in entry_points(group=self.entry_point_group):
            dist = getattr(ep, "dist", None)
            origin = f"plugin {dist.name}" if dist is not None else f"plugin {ep.value}"
            try:
                self.register(ep.name, ep.value, origin=origin)
            except (DuplicateNameError, ValueError) as e:
                problem = f"{origin}: entry point {ep.name!r} = {ep.value!r} in group {self.entry_point_group!r} " \
                          f"was not loaded: {e}"
                self.plugin_problems.append(problem)
                warnings.warn(problem, PluginWarning, stacklevel=2)

    def names(self) -> list[str]:
        self._load_plugins()
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        self._load_plugins()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def metadata(self, name: str) -> dict[str, Any]:
        return dict(self._entry(name).metadata)

    def suggest(self, name: str, n: int = 3) -> list[str]:
        names = self.names()
        close = difflib.get_close_matches(name, names, n=n, cutoff=0.5)
        # Also offer names that contain the query (e.g. "PickCube" -> "maniskill/PickCube").
        low = name.lower()
        close += [x for x in names if low and low in x.lower() and x not in close]
        return close[:n]

    def _entry(self, name: str) -> _Entry:
        self._load_plugins()
        try:
            return self._entries[name]
        except KeyError:
            hint = self.suggest(name)
            msg = f"unknown {self.kind} {name!r}"
            msg += f"; did you mean {', '.join(repr(h) for h in hint)}?" if hint else \
                f"; known: {', '.join(self.names()) or '(none)'}"
            raise UnknownNameError(msg) from None

    def get(self, name: str) -> T:
        entry = self._entry(name)
        if isinstance(entry.target, str):
            entry.target = import_target(entry.target, f"{self.kind} {name!r}")
        obj = entry.target
        if self.base is not None and not (isinstance(obj, type) and issubclass(obj, self.base)):
            raise TypeError(f"{self.kind} {name!r} ({entry.origin}) resolves to {obj!r}, "
                            f"which is not a subclass of {self.base.__name__}")
        if self.check is not None and not self.check(obj):
            raise TypeError(f"{self.kind} {name!r} ({entry.origin}) resolves to {obj!r}, "
                            f"which is not a valid {self.kind}")
        return obj


def import_target(spec: str, what: str) -> Any:
    mod_name, _, attr = spec.partition(":")
    if not attr:
        raise ValueError(f"{what}: entry {spec!r} must look like 'package.module:attr'")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise ImportError(f"{what}: cannot import {mod_name!r} ({e})") from e
    obj = mod
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ImportError(f"{what}: module {mod_name!r} has no attribute {attr!r}") from None
    return obj
