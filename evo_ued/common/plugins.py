"""Name registries with a ``module:function`` plugin hook, shared by operators, fitness and generators."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import stat
import sys
from pathlib import Path
from types import ModuleType
from typing import Callable, TypeVar

F = TypeVar("F", bound=Callable)


class PluginPathError(ValueError):
    """A ``path/to/file.py:function`` plugin whose path is not a readable ``.py`` file; one line."""


def is_file_spec(module: str) -> bool:
    """``path/to/file.py`` (or any name with a path separator) rather than a dotted module name."""
    return module.endswith(".py") or "/" in module or os.sep in module


def load_module(name: str, kind: str = "plugin", spec: str | None = None) -> ModuleType:
    """The module ``name``: a dotted name, found on sys.path with the current folder last on it (the
    ``evo-ued`` script, unlike ``python -m``, does not put it there), or a ``.py`` file's path. Raises
    ImportError when it is not found, PluginPathError (one line, ``kind`` and ``spec`` naming it) for
    a path that is not a regular ``.py`` file, and whatever the module itself raises."""
    if not is_file_spec(name):
        if os.getcwd() not in sys.path and "" not in sys.path:
            sys.path.append(os.getcwd())  # last: an installed package of the same name still wins
        return importlib.import_module(name)
    path = Path(name).expanduser().resolve()
    what = f"{kind} {spec or name!r}"
    try:
        st = path.stat()
    except OSError as exc:
        raise PluginPathError(f"{what}: cannot read {path} ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode) or path.suffix != ".py":
        raise PluginPathError(f"{what}: {path} is not a .py file; give path/to/file.py:function or module:function")
    # One module per file, whatever relative path named it, so that two specs of one file share it.
    mod_name = f"_evo_ued_plugin_{path.stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    loader_spec = importlib.util.spec_from_file_location(mod_name, path)
    if loader_spec is None or loader_spec.loader is None:
        raise PluginPathError(f"{what}: {path} cannot be loaded as a Python module")
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[mod_name] = module  # before exec, as import does: the module may import itself
    try:
        loader_spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[mod_name]
        raise
    return module


def split_list(value: str) -> list[str]:
    """A comma-separated list of names (operators, mazes), blanks dropped."""
    return [v.strip() for v in value.split(",") if v.strip()]


class Registry:
    """Callables of one ``kind`` (e.g. ``"fitness"``) by name; :meth:`get` also loads ``module:function``."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._fns: dict[str, Callable] = {}

    def register(self, name: str) -> Callable[[F], F]:
        """Decorator: ``@REG.register("pvl")`` stores the function under ``name`` and returns it unchanged."""
        if not name or ":" in name:
            raise ValueError(f"{self.kind} name {name!r} must be non-empty and contain no ':'")

        def deco(fn: F) -> F:
            if name in self._fns and self._fns[name] is not fn:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self._fns[name] = fn
            return fn

        return deco

    def names(self) -> list[str]:
        return sorted(self._fns)

    def __contains__(self, name: object) -> bool:
        return name in self._fns

    def __getitem__(self, name: str) -> Callable:
        return self.get(name)

    def get(self, spec: str | Callable) -> Callable:
        """A registered name, ``package.module:function``, or a callable (returned as is)."""
        if callable(spec):
            return spec
        if not isinstance(spec, str):
            raise ValueError(f"{self.kind} must be a name or 'module:function', got {type(spec).__name__}")
        spec = spec.strip()
        if spec in self._fns:
            return self._fns[spec]
        if ":" not in spec:
            raise ValueError(f"unknown {self.kind} {spec!r}; known: {', '.join(self.names())}; or module:function")
        mod_name, _, attr = spec.rpartition(":")
        if not mod_name or not attr:
            raise ValueError(f"{self.kind} spec {spec!r} must look like 'package.module:function' or "
                             "'path/to/file.py:function'")
        try:
            module = load_module(mod_name, self.kind, spec)
        except PluginPathError:
            raise
        except ImportError as exc:
            raise ValueError(f"{self.kind} {spec!r}: cannot import module {mod_name!r} ({exc})") from None
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - a syntax error, or any error the module raises
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            raise ValueError(f"{self.kind} {spec!r}: importing module {mod_name!r} raised "
                             f"{type(exc).__name__}: {first}") from None
        obj = module
        for part in attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise ValueError(f"{self.kind} {spec!r}: module {mod_name!r} has no attribute {attr!r}") from None
        if not callable(obj):
            raise ValueError(f"{self.kind} {spec!r} is not callable")
        return obj
