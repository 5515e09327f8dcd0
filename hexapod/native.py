"""The compiled kernel as one native object, loaded without numba.

The step loop and the planner are numba code (:mod:`hexapod.plant.loop`,
:mod:`hexapod.planner.trajectory`). Loading them through numba's own cache costs about a
second per process (numba's import, scipy.linalg, its type registries), more than the
default walk's simulation. So the first run compiles them once into a native object file
beside numba's cache (``$NUMBA_CACHE_DIR/native-<key>.o``, keyed by the kernel's sources,
the versions of Python, numba, llvmlite, numpy and MuJoCo, and this CPU), and every later
process loads that file with llvmlite's JIT linker alone (about 0.1 s) and calls it through
ctypes, which releases the GIL for the call. The same machine code runs either way: the
results are bit for bit those of the numba dispatchers (tests/test_native.py).

What the object holds: one C function ``entry(which, ptrs, shapes, ints, floats)`` that
rebuilds the arguments of the entry point ``ENTRIES[which]`` (arrays from their addresses
and shapes, the kernel's named blocks, scalars) and calls it. It is built for the built-in
laws; a scenario with a user law runs the numba dispatchers (numba compiles the law anyway).
``HEXAPOD_NATIVE=0`` turns the native object off (the numba dispatchers run everything).

Inputs and outputs are those of the entry points: :func:`hexapod.plant.loop.run_steps`,
:func:`hexapod.planner.trajectory.plan_legs`, :func:`~hexapod.planner.trajectory.plan_into`.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import hashlib
import importlib.util
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

#: The entry points, in the order of ``entry``'s ``which``.
ENTRIES = ("run_steps", "plan_legs", "plan_into")

# numba binds these libm names to its own helpers (its INTR_MATH list): the
# object was compiled against them, so they are bound the same way here (same results).
_MATH = (
    "acos acosf acosh acoshf asin asinf asinh asinhf atan atan2 atan2f atanf atanh atanhf "
    "ceil ceilf cos cosf cosh coshf exp expf expm1 expm1f fabs fabsf floor floorf fmod fmodf "
    "log log10 log10f log1p log1pf logf pow powf round roundf sin sinf sinh sinhf sqrt "
    "sqrtf tan tanf tanh tanhf trunc truncf"
).split()
_DTYPES = {"<f8": "float64", "<i8": "int64", "<i4": "int32"}
#: The compile's usual length on the reference machine [s] (said before it starts).
COMPILE_S = 70

_lock = threading.RLock()
_state: dict = {"native": None, "tried": False, "building": False}


def build(say=None) -> Path:
    """Compile the entry points into the native object and write it (numba; about a minute
    on a first install). Returns its path. See :mod:`hexapod.native_build`."""
    from hexapod import native_build

    with _lock:
        _state["building"] = True
        try:
            return native_build.build(say)
        finally:
            _state["building"] = False
            _stop_ticker()


class NativeError(RuntimeError):
    """The native object could not be built or loaded (the message says why)."""


def enabled() -> bool:
    """Whether runs use the native object (``HEXAPOD_NATIVE`` is not ``0``)."""
    return os.environ.get("HEXAPOD_NATIVE", "1") != "0" and not _state["building"]


# --- the arguments' structure ----------------------------------------------------------


def _spec(x):
    """The structure of an argument: what the entry's wrapper is generated from."""
    if x is None:
        return ["none"]
    if isinstance(x, tuple) and hasattr(x, "_fields"):
        return ["tuple", type(x).__module__, type(x).__name__, [_spec(v) for v in x]]
    if isinstance(x, np.ndarray):
        dtype = _DTYPES.get(x.dtype.str)
        if dtype is None:
            raise NativeError(f"no native type for dtype {x.dtype}")
        if x.flags.c_contiguous:
            step = 0
        elif x.ndim == 1 and x.strides[0] % x.itemsize == 0:
            step = x.strides[0] // x.itemsize
        else:
            raise NativeError(f"a non-contiguous {x.ndim}-d argument {x.strides}")
        return ["array", dtype, x.ndim, step]
    if isinstance(x, (bool, np.bool_)):
        raise NativeError("boolean arguments are not supported")
    if isinstance(x, (int, np.integer)):
        return ["int"]
    if isinstance(x, (float, np.floating)):
        return ["float"]
    raise NativeError(f"no native form for an argument of type {type(x).__name__}")


def _flatten(x, spec, arrays, ints, floats):
    kind = spec[0]
    if kind == "array":
        if not isinstance(x, np.ndarray) or _DTYPES.get(x.dtype.str) != spec[1]:
            raise NativeError(f"expected a {spec[1]} array, got {type(x).__name__}")
        if x.ndim != spec[2] or (spec[3] == 0 and not x.flags.c_contiguous):
            raise NativeError(f"expected a {spec[2]}-d C-contiguous array, got {x.shape}")
        if spec[3] and x.strides[0] != spec[3] * x.itemsize:
            raise NativeError(f"expected an array of stride {spec[3]}, got {x.strides}")
        arrays.append(x)
    elif kind == "tuple":
        if type(x).__name__ != spec[2] or len(x) != len(spec[3]):
            raise NativeError(f"expected a {spec[2]}, got {type(x).__name__}")
        for v, s in zip(x, spec[3], strict=True):
            _flatten(v, s, arrays, ints, floats)
    elif kind == "none":
        if x is not None:
            raise NativeError("a user law: the native object holds the built-in laws only")
    elif kind == "int":
        ints.append(int(x))
    else:
        floats.append(float(x))


# --- the cache -----------------------------------------------------------------------


def _versions() -> str:
    """The versions the object depends on (read without importing numba: its dist-info
    folder's name; importlib.metadata scans every installed package, ~0.2 s)."""
    import llvmlite
    import mujoco

    base = Path(importlib.util.find_spec("numba").origin).parent.parent
    numba = sorted(p.name for p in base.glob("numba-*.dist-info")) or ["numba-unknown"]
    return "|".join([sys.version, numba[-1], llvmlite.__version__, np.__version__,
                     mujoco.__version__])  # fmt: skip


def cache_paths() -> tuple[Path, Path]:
    """The native object's file and its description (JSON) for this process."""
    import llvmlite.binding as llvm

    from hexapod import _kernel_digest

    folder = Path(os.environ.get("NUMBA_CACHE_DIR") or Path(__file__).parent / "__pycache__")
    key = "|".join([_kernel_digest(), _versions(), llvm.get_process_triple(),
                    llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()])  # fmt: skip
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    return folder / f"native-{digest}.o", folder / f"native-{digest}.json"


# --- loading (llvmlite only) -----------------------------------------------------------


class Native:
    """The loaded object: :meth:`call` an entry point with its usual arguments."""

    def __init__(self, obj_path: Path, meta: dict):
        import llvmlite.binding as llvm

        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        _bind_symbols(llvm, meta["undefined"])
        target = llvm.Target.from_triple(llvm.get_process_triple())
        tm = target.create_target_machine(
            cpu=llvm.get_host_cpu_name(), features=llvm.get_host_cpu_features().flatten(),
            reloc="static", codemodel="jitdefault",
        )  # fmt: skip
        self._engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), tm)
        self._engine.add_object_file(llvm.ObjectFileRef.from_data(obj_path.read_bytes()))
        self._engine.finalize_object()
        address = self._engine.get_function_address(meta["entry"])
        if not address:
            raise NativeError(f"{obj_path} defines no {meta['entry']}")
        p = ctypes.c_void_p
        self._fn = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_int64, p, p, p, p)(address)
        self._specs = meta["specs"]
        self._last = None  # (key, args, ptrs, shapes) of the last call
        self.path = obj_path

    def call(self, name: str, *args) -> None:
        """Run entry point ``name`` on ``args`` (their structure as when it was built).

        The step loop is called with the same arrays again and again (only its scalars
        change): their addresses and shapes are kept from the last call with the same
        objects (held here, so that their ids cannot be reused meanwhile)."""
        specs = self._specs[name]
        if len(args) != len(specs):
            raise NativeError(f"{name} takes {len(specs)} arguments, got {len(args)}")
        key = (name, *(id(a) for a in args if not isinstance(a, (int, float, np.number))))
        last = self._last
        if last is not None and last[0] == key:
            ptrs, shapes = last[2], last[3]
            ints: list[int] = []
            floats: list[float] = []
            for a, s in zip(args, specs, strict=True):
                if s[0] == "int":
                    ints.append(int(a))
                elif s[0] == "float":
                    floats.append(float(a))
                elif s[0] == "tuple":  # (scalars inside a block: none in the entries today)
                    _flatten(a, s, [], ints, floats)
        else:
            arrays: list[np.ndarray] = []
            ints, floats = [], []
            for a, s in zip(args, specs, strict=True):
                _flatten(a, s, arrays, ints, floats)
            ptrs = np.array([a.ctypes.data for a in arrays] or [0], dtype=np.int64)
            shapes = np.zeros(3 * max(1, len(arrays)), dtype=np.int64)
            for k, a in enumerate(arrays):
                shapes[3 * k : 3 * k + a.ndim] = a.shape
            self._last = (key, args, ptrs, shapes)
        iv = np.array(ints or [0], dtype=np.int64)
        fv = np.array(floats or [0.0])
        status = self._fn(ENTRIES.index(name), ptrs.ctypes.data, shapes.ctypes.data,
                          iv.ctypes.data, fv.ctypes.data)  # fmt: skip
        if status:
            raise NativeError(
                f"the compiled {name} raised an exception (numba reports none through a C "
                "entry); run with HEXAPOD_NATIVE=0 to see it"
            )

    def run_steps(self, *args) -> None:
        """:func:`hexapod.plant.loop.run_steps` (same arguments, same effect)."""
        self.call("run_steps", *args)


_bound: set[str] = set()


def _bind_symbols(llvm, undefined: list[str]) -> None:
    """Make every symbol the object needs resolvable, as numba binds them (once)."""
    from hexapod.plant.mjc import library

    if not _bound:
        llvm.load_library_permanently(library())
        base = Path(importlib.util.find_spec("numba").origin).parent  # located, not imported
        for prefix, rel in (("numba_", "_helperlib"), ("NRT_", "core/runtime/_nrt_python")):
            found = glob.glob(str(base / f"{rel}.cpython*"))
            if not found:
                raise NativeError(f"numba's {rel} extension not found under {base}")
            spec = importlib.util.spec_from_file_location(Path(rel).name, found[0])
            helpers = importlib.util.module_from_spec(spec).c_helpers
            for name, address in helpers.items():
                llvm.add_symbol(name if name.startswith("_") else prefix + name, address)
                if prefix == "numba_" and name in _MATH:
                    llvm.add_symbol(name, address)
        llvm.add_symbol("_Py_NoneStruct", id(None))
        import builtins

        for obj in vars(builtins).values():
            if isinstance(obj, type) and issubclass(obj, BaseException):
                llvm.add_symbol(f"PyExc_{obj.__name__}", id(obj))
        _bound.add("")
    process = ctypes.CDLL(None)  # the interpreter, libc, libm
    for name in undefined:
        if name in _bound or llvm.address_of_symbol(name):
            continue
        try:
            address = ctypes.cast(getattr(process, name), ctypes.c_void_p).value
        except AttributeError:
            address = None
        if not address:
            raise NativeError(f"the native object needs the symbol {name}, which is not found")
        llvm.add_symbol(name, address)
        _bound.add(name)


def get(build_if_missing: bool = True, say=None) -> Native | None:
    """The process's native object (loaded once), building it first if it is missing;
    None when it is turned off or while it is being built."""
    if not enabled():
        return None
    with _lock:
        if _state["native"] is not None or (_state["tried"] and not build_if_missing):
            return _state["native"]
        obj_path, meta_path = cache_paths()
        if not (obj_path.is_file() and meta_path.is_file()):
            if not build_if_missing:
                return None
            with _build_lock(obj_path.parent):  # one compile at a time per folder
                if not (obj_path.is_file() and meta_path.is_file()):  # or another's
                    build(say if say is not None else announce)
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("entries") != list(ENTRIES):
                raise NativeError(f"{meta_path} holds other entry points")
            _state["native"] = Native(obj_path, meta)
        finally:
            _state["tried"] = True
        return _state["native"]


@contextlib.contextmanager
def _build_lock(folder: Path):
    """Hold ``folder``'s build lock: processes started together on a fresh install (a
    sweep's workers, parallel tests) compile once, the others wait for that object."""
    try:
        import fcntl
    except ImportError:  # not POSIX: each process may compile (the writes are atomic)
        yield
        return
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "build.lock", "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"hexapod: waiting for another process compiling the step loop in {folder}/",
                  file=sys.stderr, flush=True)  # fmt: skip
            fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def announce(folder: Path) -> None:
    """Say, before it starts, that the kernel compiles now and where it is cached."""
    print(
        f"hexapod: compiling the step loop once (about {COMPILE_S} s; cached in {folder}/, "
        "later runs start at once; `hexapod compile` does this ahead)",
        file=sys.stderr,
        flush=True,
    )
    if sys.stderr.isatty():
        t0 = time.perf_counter()
        stop = threading.Event()

        def tick():
            while not stop.wait(1.0):
                print(f"\r  compiling ... {time.perf_counter() - t0:.0f} s", end="",
                      file=sys.stderr, flush=True)  # fmt: skip
            print(file=sys.stderr, flush=True)

        threading.Thread(target=tick, daemon=True).start()
        _state["stop_ticker"] = stop


def _stop_ticker() -> None:
    stop = _state.pop("stop_ticker", None)
    if stop is not None:
        stop.set()
