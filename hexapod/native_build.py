"""Building the native object of :mod:`hexapod.native` (numba; once per install).

The entry points' arguments are taken from the default run as it passes them
(:func:`_samples`): their structure (arrays with dtype, dimensions and stride; the
kernel's named blocks; scalars) generates a wrapper, one C function ``entry(which, ptrs,
shapes, ints, floats)`` that rebuilds them from addresses and shapes and calls the entry
point; numba compiles it as a cfunc, and the machine code of the whole (every function it
calls inlined or linked in) is written as one object file with the list of symbols it
needs from the process (MuJoCo's, libm's, numba's helpers'). A numba exception inside
becomes the status 1.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from hexapod.native import _DTYPES, ENTRIES, _spec, cache_paths


def _source(specs: dict[str, list]) -> tuple[str, dict[str, str]]:
    """The wrapper's Python source (compiled by numba as a cfunc) and the namedtuple
    classes it builds (name -> module)."""
    classes: dict[str, str] = {}
    lines: list[str] = []
    for name in ENTRIES:
        counts = {"array": 0, "int": 0, "float": 0}
        body: list[str] = []

        def emit(spec, var, counts=counts, body=body):
            kind = spec[0]
            if kind == "none":
                return "None"
            if kind == "int":
                counts["int"] += 1
                return f"ints[{counts['int'] - 1}]"
            if kind == "float":
                counts["float"] += 1
                return f"floats[{counts['float'] - 1}]"
            if kind == "tuple":
                classes[spec[2]] = spec[1]
                parts = [emit(s, f"{var}_{k}") for k, s in enumerate(spec[3])]
                body.append(f"{var} = {spec[2]}({', '.join(parts)})")
                return var
            k = counts["array"]
            counts["array"] += 1
            dtype, ndim, step = spec[1], spec[2], spec[3]
            if step:
                body.append(f"{var} = carray(_p_{dtype}(ptrs[{k}]), (shapes[{3 * k}] * {step},))")
                body.append(f"{var} = {var}[::{step}]")
            else:
                dims = "".join(f"shapes[{3 * k + j}], " for j in range(ndim))
                body.append(f"{var} = carray(_p_{dtype}(ptrs[{k}]), ({dims}))")
            return var

        args = [emit(s, f"a{k}") for k, s in enumerate(specs[name])]
        lines += ["@njit", f"def _{name}(ptrs, shapes, ints, floats):"]
        lines += [f"    {b}" for b in body]
        lines += [f"    {name}({', '.join(args)})", "", ""]
    # the dispatch: one C function; a numba exception becomes the status 1
    lines += ["def entry(which, ptrs, shapes, ints, floats):", "    try:"]
    for w, name in enumerate(ENTRIES):
        lines += [f"        {'if' if w == 0 else 'elif'} which == {w}:",
                  f"            _{name}(ptrs, shapes, ints, floats)"]  # fmt: skip
    lines += ["    except Exception:", "        return 1", "    return 0", ""]
    return "\n".join(lines), classes


def _samples() -> dict[str, tuple]:
    """Arguments of each entry point as the default run passes them (their structure
    generates the wrapper; their values are not compiled in)."""
    from hexapod.scenario import Scenario
    from hexapod.sim import Simulation

    class Captured(Exception):
        pass

    got: dict[str, tuple] = {}

    def capture(*args):
        got["run_steps"] = args
        raise Captured

    sim = Simulation(Scenario())
    par = sim._params_and_loop()[0]
    sim._params_and_loop = lambda: (par, capture)
    try:
        sim.run()
    except Captured:
        pass
    from hexapod.planner.trajectory import NPLAN

    plan = sim.plan
    n = plan.phases.size
    args = (plan.phases, plan.hip_x0, plan.gait_params)
    got["plan_legs"] = (0.0, *args, np.zeros((n, NPLAN)))
    got["plan_into"] = (np.zeros(3), *args, np.zeros((3, n, NPLAN)))
    return got


def build(say=None) -> Path:
    """Compile the entry points into the native object and write it beside numba's cache
    (:func:`hexapod.native.cache_paths`); ``say(folder)`` is called before the compile
    starts. Returns the object's path. Call it through :func:`hexapod.native.build`."""
    from hexapod import _jit

    _jit.load()
    import importlib

    from numba import carray, cfunc, njit, types
    from numba.extending import intrinsic

    from hexapod.planner import trajectory
    from hexapod.plant import loop

    obj_path, meta_path = cache_paths()
    if say is not None:
        say(obj_path.parent)
    t0 = time.perf_counter()
    samples = _samples()
    specs = {name: [_spec(a) for a in samples[name]] for name in ENTRIES}
    source, classes = _source(specs)
    g: dict = {"carray": carray, "njit": njit, "run_steps": loop.run_steps,
               "plan_legs": trajectory.plan_legs, "plan_into": trajectory.plan_into}  # fmt: skip
    for cls, module in classes.items():
        g[cls] = getattr(importlib.import_module(module), cls)
    for dtype in set(_DTYPES.values()):
        g[f"_p_{dtype}"] = _pointer_intrinsic(intrinsic, types, getattr(types, dtype))
    exec(compile(source, "<hexapod.native entry>", "exec"), g)
    p64, pf = types.CPointer(types.int64), types.CPointer(types.float64)
    compiled = cfunc(types.int64(types.int64, p64, p64, p64, pf))(g["entry"])
    lib = compiled._library
    module = lib._final_module
    undefined = sorted(
        {v.name for v in module.functions if v.is_declaration and not v.name.startswith("llvm.")}
        | {v.name for v in module.global_variables if v.is_declaration}
    )
    obj = lib._codegen._tm.emit_object(module)
    meta = {"entry": compiled.native_name, "entries": list(ENTRIES), "specs": specs,
            "undefined": undefined, "compile_s": round(time.perf_counter() - t0, 1)}  # fmt: skip
    obj_path.parent.mkdir(parents=True, exist_ok=True)
    for path, data in ((obj_path, obj), (meta_path, json.dumps(meta, indent=1).encode())):
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    _prune(obj_path.parent)
    return obj_path


#: Compiled-code folders of other kernel sources kept beside the current one (a checkout
#: that moves between versions recompiles less); older ones are removed when one is built.
KEEP_FOLDERS = 3


def _prune(folder: Path) -> None:
    import shutil

    if not folder.name.startswith("numba-"):
        return  # a NUMBA_CACHE_DIR of the user's: not ours to tidy
    others = sorted((p for p in folder.parent.glob("numba-*") if p.is_dir() and p != folder),
                    key=lambda p: p.stat().st_mtime, reverse=True)  # fmt: skip
    for old in others[KEEP_FOLDERS - 1 :]:
        shutil.rmtree(old, ignore_errors=True)


def _pointer_intrinsic(intrinsic, types, dtype):
    @intrinsic
    def pointer(typingctx, address):
        sig = types.CPointer(dtype)(address)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return pointer
