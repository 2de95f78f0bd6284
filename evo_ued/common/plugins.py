"""Name registries with a ``module:function`` plugin hook, shared by operators, fitness and generators."""

from __future__ import annotations

import importlib
from typing import Callable, TypeVar

F = TypeVar("F", bound=Callable)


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
        mod_name, _, attr = spec.partition(":")
        if not mod_name or not attr:
            raise ValueError(f"{self.kind} spec {spec!r} must look like 'package.module:function'")
        try:
            module = importlib.import_module(mod_name)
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
