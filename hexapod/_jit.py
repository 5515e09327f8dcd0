"""numba, imported only when something is compiled or run through numba's dispatchers.

Importing numba and readying its compiler costs about a second per process (its import,
scipy.linalg for its BLAS check, its type registries), more than the default walk's whole
simulation. The default run does not need it: it runs the kernel's native object
(:mod:`hexapod.plant.native`). So the kernel's modules declare their compiled functions
through this module, and numba is imported the first time one of them is *used* from
Python (called, or an attribute such as ``overloads`` read) or compiled.

- :func:`njit` stands for ``numba.njit``. Until numba is loaded it returns a
  :class:`Deferred` holding the Python function (``py_func``, usable without numba).
- :func:`later` defers any numba object that a module builds at import (an intrinsic),
  :func:`on_load` any registration (an ``@overload``).
- :func:`load` imports numba, builds every deferred object in the order the modules
  declared them, and rebinds each module attribute that held a placeholder to the real
  object, so that numba's typing, which reads module globals, never sees a placeholder.
  Once loaded, :func:`njit` is ``numba.njit`` itself.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any

_lock = threading.RLock()
_pending: list[Deferred] = []
_hooks: list[Callable[[], Any]] = []
_loaded = False


class Deferred:
    """A placeholder for a numba object built by :func:`load` (see the module docstring)."""

    def __init__(self, factory: Callable[[], Any], py_func=None, name: str = "deferred"):
        self._factory = factory
        self._real = None
        self.py_func = py_func
        self.__name__ = getattr(py_func, "__name__", name)
        self.__qualname__ = getattr(py_func, "__qualname__", name)
        self.__doc__ = getattr(py_func, "__doc__", None)

    def real(self):
        if self._real is None:
            load()
        return self._real

    def __call__(self, *args, **kwargs):
        return self.real()(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.real(), name)

    def __repr__(self):
        state = "built" if self._real is not None else "numba not loaded yet"
        return f"<deferred numba object {self.__qualname__} ({state})>"


def loaded() -> bool:
    """Whether numba has been imported and the deferred objects built."""
    return _loaded


def njit(*args, **options):
    """``numba.njit`` (same arguments), deferred until :func:`load`."""
    if args and callable(args[0]):
        return njit(**options)(args[0])
    if _loaded:
        import numba

        return numba.njit(*args, **options)

    def decorate(fn):
        def build():
            import numba

            return numba.njit(**options)(fn)

        return _register(Deferred(build, py_func=fn))

    return decorate


def later(factory: Callable[[], Any], name: str) -> Any:
    """The object ``factory()`` builds with numba, deferred until :func:`load`."""
    if _loaded:
        return factory()
    return _register(Deferred(factory, name=name))


def on_load(hook: Callable[[], Any]) -> None:
    """Run ``hook()`` (a numba registration) when numba is loaded (now, if it is)."""
    with _lock:
        if _loaded:
            hook()
        else:
            _hooks.append(hook)


def _register(d: Deferred) -> Deferred:
    with _lock:
        if _loaded:  # numba arrived meanwhile
            d._real = d._factory()
        else:
            _pending.append(d)
    return d


def load() -> None:
    """Import numba, build the deferred objects and rebind their names (idempotent)."""
    global _loaded
    with _lock:
        if _loaded:
            return
        import numba  # noqa: F401  (the cost this module defers)

        for d in _pending:
            d._real = d._factory()
        _loaded = True
        for hook in _hooks:
            hook()
        _hooks.clear()
        for module in list(sys.modules.values()):
            names = getattr(module, "__dict__", None)
            if not isinstance(names, dict):
                continue
            for key, value in list(names.items()):
                if type(value) is Deferred:
                    names[key] = value._real
        _pending.clear()


def real(obj):
    """The numba object behind ``obj`` (``obj`` itself if it is not a placeholder)."""
    return obj.real() if type(obj) is Deferred else obj
