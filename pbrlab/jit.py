"""numba, loaded when a compiled function is first needed: ``from pbrlab import jit as nb``.

A module of pbrlab writes ``@nb.njit(**JIT)``, ``@nb.guvectorize(...)`` and ``nb.prange`` as it would
with numba itself; the decorators here return *stand-ins* and import nothing heavy, so ``import pbrlab``
and ``pbrlab --help`` never load numba (about 0.5 s, and the compiled-function cache more).

On the first call of any stand-in (or the first use of a ufunc's attribute, or numba asking for its
type), :func:`load`:

1. sets the compile cache's folder (:func:`pbrlab.numba_cache.numba_cache_dir`), then imports numba and
   makes its cache saves safe for several processes (:func:`pbrlab.numba_cache.lock_cache_writes`; on a
   numba that mend was not checked on, a warning and a cache folder of the process,
   :func:`pbrlab.numba_cache.private_cache`);
2. builds the real dispatcher of every lazy ``njit`` stand-in registered so far (cheap: numba compiles,
   or loads from its cache, at the first call) and puts each one back in place of its stand-in in the
   globals of every loaded module of pbrlab (and in their module-level dicts), so that numba, which
   resolves a compiled caller's globals when it compiles it, finds real dispatchers: compiled code
   calling compiled code works as with eager numba, and ``cache=True`` still hits (the same Python
   function is decorated with the same options);
3. from then on, the decorators here are numba's own.

An *eager* stand-in (a ``guvectorize``/``vectorize`` or an ``njit`` given signatures, which numba
compiles when it decorates) is built on its own first use, after the lazy ones, and swapped in the
same way; a module that imports only the ``njit`` functions of another never pays for its ufuncs.
A stand-in that was not swapped (held by a caller outside pbrlab, or in a tuple) still works: it
forwards calls and attributes to its dispatcher, and numba types it as that dispatcher
(``_numba_type_``).

The module's other attributes (``nb.types``, ``nb.float64``, ``nb.set_num_threads``, ...) are numba's,
loaded on first access (PEP 562); ``nb.prange`` is ``range`` to Python and numba's ``prange`` to a
function numba compiles (which reads it after numba is loaded).
"""

from __future__ import annotations

import functools
import sys
import threading
from collections.abc import Callable
from types import ModuleType
from typing import Any

__all__ = ["guvectorize", "intrinsic", "is_loaded", "load", "njit", "prange", "vectorize"]

_LOCK = threading.RLock()
_PENDING: list[LazyDispatcher] = []  # lazy njit stand-ins not built yet, in definition order
_numba: ModuleType | None = None


class LazyDispatcher:
    """Stand-in of a numba dispatcher (or ufunc) until numba is loaded; forwards everything to it after.

    Parameters
    ----------
    py_func : callable
        The decorated Python function.
    decorator : str
        The name of numba's decorator (``"njit"``, ``"guvectorize"``, ``"vectorize"``).
    args : tuple
        Positional arguments of the decorator (signatures, layout).
    options : dict
        Keyword arguments of the decorator (``cache``, ``nogil``, ``parallel``, ...).
    """

    def __init__(self, py_func: Callable[..., Any], decorator: str, args: tuple, options: dict) -> None:
        self.py_func = py_func
        self._decorator = decorator
        self._args = args
        self._options = options
        self._real: Any = None
        functools.update_wrapper(self, py_func)  # __name__, __doc__, __module__, __qualname__, __wrapped__

    @property
    def eager(self) -> bool:
        """Whether numba compiles this one when it decorates it (signatures given, or a ufunc)."""
        return self._decorator in ("guvectorize", "vectorize") or (self._decorator == "njit" and bool(self._args))

    def build(self) -> Any:
        """The real dispatcher (numba loaded and, once built, swapped into pbrlab's modules)."""
        if self._real is None:
            load()
            with _LOCK:
                if self._real is None:
                    self._real = _decorate(self)
                    _swap({self: self._real})
        return self._real

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.build()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_real", "_decorator", "_args", "_options", "py_func"):
            raise AttributeError(name)  # probes (pickle, inspect, doctest) must not load numba
        return getattr(self.build(), name)

    def __reduce__(self) -> tuple:
        return _by_name, (self.__module__, self.__qualname__)

    def __repr__(self) -> str:
        state = "built" if self._real is not None else "numba not loaded"
        return f"<lazy numba.{self._decorator} {self.__module__}.{self.__qualname__} ({state})>"


def _by_name(module: str, qualname: str) -> Any:
    """The object at ``module.qualname`` (unpickling a stand-in gives what the module holds now)."""
    import importlib

    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _numba_decorator(name: str) -> Any:
    """numba's decorator called ``name`` (``intrinsic`` lives in ``numba.extending``)."""
    assert _numba is not None
    if name == "intrinsic":
        from numba.extending import intrinsic

        return intrinsic
    return getattr(_numba, name)


def _decorate(stub: LazyDispatcher) -> Any:
    decorator = _numba_decorator(stub._decorator)
    if stub._decorator == "intrinsic":
        return decorator(stub.py_func)
    return decorator(*stub._args, **stub._options)(stub.py_func)


def _swap(real: dict[LazyDispatcher, Any]) -> None:
    """Replace each stand-in by its dispatcher in the globals (and module-level dicts) of pbrlab's modules."""
    for name, mod in list(sys.modules.items()):
        if mod is None or not (name == "pbrlab" or name.startswith("pbrlab.")):
            continue
        space = getattr(mod, "__dict__", None)
        if space is None:
            continue
        for key, value in list(space.items()):
            if isinstance(value, LazyDispatcher) and value in real:
                space[key] = real[value]
            elif type(value) is dict:
                for k, v in list(value.items()):
                    if isinstance(v, LazyDispatcher) and v in real:
                        value[k] = real[v]


def is_loaded() -> bool:
    """Whether numba has been loaded for pbrlab (a compiled function was needed)."""
    return _numba is not None


def load() -> ModuleType:
    """Import numba (after the compile cache's folder is set) and build every lazy stand-in; numba itself.

    Idempotent and thread-safe; called by the first use of any stand-in.
    """
    global _numba
    if _numba is not None:
        return _numba
    with _LOCK:
        if _numba is None:
            from .numba_cache import lock_cache_writes, numba_cache_dir, private_cache

            numba_cache_dir()
            import numba

            if not lock_cache_writes():  # several processes may compile into one cache at once
                private_cache()  # a numba the lock was not checked on: warned, a folder of this process

            _numba = numba
            globals()["prange"] = numba.prange
            pending = [s for s in _PENDING if s._real is None]
            _PENDING.clear()
            built = {}
            for stub in pending:
                stub._real = _decorate(stub)
                built[stub] = stub._real
            _swap(built)
    return _numba


def _stand_in(decorator: str, args: tuple, options: dict) -> Callable[..., Any] | Any:
    """numba's ``decorator`` when loaded; else a decorator that returns a :class:`LazyDispatcher`."""

    def wrap(func: Callable[..., Any]) -> Any:
        with _LOCK:
            if _numba is not None:
                if decorator == "intrinsic":
                    return _numba_decorator(decorator)(func)
                return _numba_decorator(decorator)(*args, **options)(func)
            stub = LazyDispatcher(func, decorator, args, options)
            if not stub.eager:
                _PENDING.append(stub)
            return stub

    return wrap


def njit(*args: Any, **options: Any) -> Any:
    """``numba.njit``, lazily: ``@njit``, ``@njit(**options)`` or ``@njit(signatures, **options)``.

    Parameters
    ----------
    *args : callable or signatures
        The function (bare ``@njit``), or numba signatures (then compiled when numba is loaded).
    **options : Any
        numba's options (``cache``, ``nogil``, ``parallel``, ``fastmath``, ``error_model``, ...).
    """
    if len(args) == 1 and callable(args[0]) and not options and not isinstance(args[0], str):
        return _stand_in("njit", (), {})(args[0])
    return _stand_in("njit", args, options)


def guvectorize(*args: Any, **options: Any) -> Any:
    """``numba.guvectorize``, lazily (compiled, or loaded from the cache, at its first use).

    Parameters
    ----------
    *args : Any
        numba's signatures and layout, e.g. ``(["void(float64, float64[:])"], "(),(n)")``.
    **options : Any
        numba's options (``cache``, ``nopython``, ``target``, ...).
    """
    return _stand_in("guvectorize", args, options)


def vectorize(*args: Any, **options: Any) -> Any:
    """``numba.vectorize``, lazily (compiled, or loaded from the cache, at its first use).

    Parameters
    ----------
    *args : Any
        numba's signatures.
    **options : Any
        numba's options.
    """
    return _stand_in("vectorize", args, options)


def intrinsic(func: Callable[..., Any]) -> Any:
    """``numba.extending.intrinsic``, lazily (bare ``@intrinsic``): built with the other stand-ins.

    Parameters
    ----------
    func : callable
        The typing function ``func(typingctx, *args) -> (signature, codegen)``; it may import llvmlite and
        numba's types in its body (it runs when numba compiles a caller).
    """
    return _stand_in("intrinsic", (), {})(func)


prange = range
"""``range`` to Python; replaced by ``numba.prange`` when numba is loaded, before anything compiles."""


def __getattr__(name: str) -> Any:  # PEP 562: numba's other names, loading numba
    if name.startswith("__"):
        raise AttributeError(name)
    return getattr(load(), name)
