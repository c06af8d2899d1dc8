"""User laws and curves inside the compiled kernels (private; imported on first use).

:func:`formation_lib.custom_law` and :func:`formation_lib.custom_curve` hand the engine plain
Python functions. This module compiles them with numba and builds a *copy* of each kernel in
which the law dispatch (``_eq_laws.law``) or the curve (``_eq_reference.curve`` in the scalar
kernel, the non-circle, non-line branch of ``_vkernel._curve`` in the vectorised one) is
replaced by a call of the user function, so that LLVM inlines it exactly as it inlines the
built-in laws: no call through a pointer, and in the vectorised kernel the user function is
part of the lane loop that LLVM widens.

How the copy is made (no second source of the kernels)
-------------------------------------------------------
numba resolves a function's globals when it compiles it. :func:`_relink` re-creates every
jitted function of a kernel module whose code names a replaced function (transitively:
``law`` -> ``stage`` -> ``rk4_step`` -> ``robot`` -> ``kernel``), from the *same* code object
with a globals dictionary in which the replaced names point at the copies. The equations
stay written once; a fix in ``_equations`` reaches the user kernels too.

Disk cache
----------
numba does not disk-cache a function that takes a jitted function as an argument (a cache miss
in every new process), which is why the user function is a global of the copy, not an argument.
numba keys a cache entry by the function's source *file*, so each copy's kernel gets its own
file: ``cache_dir()/<shared digest>/user-<digest>/`` holds a copy of the kernel module's source
(``scalar_kernel.py``, ``vector_kernel.py``; their line numbers are the originals') whose path
the copied kernel's code object names. ``<digest>`` hashes the user function's source (and of
the functions and constants it reads from its module), the shared equations' digest
(:func:`~formation_lib.sim.engine.shared_source_digest`), the kernels' and this module's source
and numba's version: an edit of any of them compiles afresh, nothing stale is loaded. Only the
two kernels are cached; the functions between them and the user function are compiled in the
process when the kernel is (a cached kernel needs none of them). A function whose source
:mod:`inspect` cannot read (typed at an interactive prompt, made by ``exec``) is compiled in the
process and not cached; one defined in a notebook cell or in ``__main__`` is (IPython keeps
cell sources). The first compile of a kernel copy costs about as much as the built-in kernel's
(tens of seconds) and prints one line (:mod:`formation_lib.sim._compile_notice`).

Trigonometry in a user function
-------------------------------
The scalar kernel runs the user function as written (libm's ``math.sin``/``math.cos``, as the
built-in laws on that kernel). In the vectorised kernel a libm call would keep LLVM from
widening the lane loop, so ``math.sin`` and ``math.cos`` (also imported by name, ``from math
import sin``) are mapped onto the kernel's own polynomial, :func:`~formation_lib.sim._eq_trig.
sincos` (fdlibm's, within 1 ulp, plain IEEE additions and multiplications without FMA
contraction: the same bits on every x86-64 machine), and ``math.atan2`` onto
``_eq_trig.atan2_poly`` (within 2 ulps). numba's SVML path (Intel's short-vector library)
was rejected: its results depend on the CPU and the library's version, and this project's
outputs must not. Beyond |x| = ``SINCOS_LIMIT`` (1e6 rad) the mapped sine and cosine return
NaN, so the run stops as non-finite instead of returning a wrong trajectory. ``numpy.sin`` and
other libm functions stay libm calls: they run, but the lane loop then is not widened.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import linecache
import math
import os
import re
import sys
import threading
import types as pytypes

import numpy as np

from formation_lib._compiled import CURVE_SLOTS, R_CURVE, R_CUSTOM_ID

__all__ = ["CustomCompileError", "check_law", "check_curve", "ensure_compiles", "kernels",
           "curve_of"]

_LOCK = threading.RLock()
_KERNELS: dict = {}


class CustomCompileError(TypeError):
    """numba cannot compile a user function (the message names it and the rejected line)."""


# --- the user functions: checked, compiled, described by a digest -----------------------------


def _source_digest(func, seen=None) -> str | None:
    """A digest of ``func``'s source and of what it reads from its module (functions, numbers),
    or None when the source cannot be read."""
    seen = set() if seen is None else seen
    func = getattr(func, "py_func", func)
    if id(func) in seen:
        return ""
    seen.add(id(func))
    try:
        text = inspect.getsource(func)
    except (OSError, TypeError):
        return None
    h = hashlib.sha256(text.encode())
    h.update(repr(func.__defaults__).encode())
    for cell in func.__closure__ or ():
        h.update(repr(cell.cell_contents).encode())
    g = func.__globals__
    for name in sorted(_names(func.__code__)):
        if name not in g:
            continue
        value = g[name]
        if isinstance(value, pytypes.ModuleType):
            h.update(f"{name}=module {value.__name__}".encode())
        elif inspect.isfunction(getattr(value, "py_func", value)):
            inner = _source_digest(value, seen)
            if inner is None:
                return None
            h.update(f"{name}={inner}".encode())
        elif isinstance(value, (int, float, complex, bool, str, tuple, np.ndarray)):
            h.update(f"{name}={value!r}".encode())
    return h.hexdigest()[:16]


def _names(code) -> set[str]:
    """The global names a code object (and the code objects nested in it) reads."""
    out = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, pytypes.CodeType):
            out |= _names(const)
    return out


def _rejected_line(func, text: str) -> str:
    """'line N: <source>' of the first line of ``func``'s file named in numba's message."""
    path = func.__code__.co_filename
    for m in re.finditer(r'File "([^"]+)", line (\d+)', text):
        if os.path.abspath(m.group(1)) == os.path.abspath(path) or m.group(1) == path:
            number = int(m.group(2))
            return f"line {number}: {linecache.getline(path, number).strip()}"
    first = text.strip().splitlines()[0] if text.strip() else "unknown"
    return f"(numba named no line of it: {first})"


def _reason(text: str) -> str:
    """numba's reason, without its "Failed in nopython mode pipeline" header."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    useful = [ln for ln in lines if not ln.startswith(("Failed in", "During:", "File "))]
    return (useful or lines or ["unknown"])[0]


def _compile_error(func, what: str, exc: Exception) -> CustomCompileError:
    text = str(exc)
    return CustomCompileError(
        f"{what} {func.__module__}.{func.__qualname__} cannot be compiled by numba, "
        f"{_rejected_line(func, text)}; numba says: {_reason(text)}. Keep to "
        "scalar float arithmetic and the math module (no numpy arrays, no Python objects). "
        "A plain Python callable still runs on the numpy loop: pass the function itself "
        "(for a law, one taking (t, error, ref)) or use engine='numpy'.")


def _tuple_type(k: int):
    from numba import types

    return types.UniTuple(types.float64, k) if k > 0 else types.Tuple(())


def _check_return(func, what: str, sig, width: int) -> None:
    from numba import types

    ret = sig.return_type
    ok = isinstance(ret, (types.UniTuple, types.Tuple)) and len(ret) == width and all(
        isinstance(x, (types.Float, types.Integer)) for x in ret)
    if not ok:
        raise CustomCompileError(
            f"{what} {func.__module__}.{func.__qualname__} must return a tuple of {width} "
            f"numbers; numba typed its return value as {ret}. A plain Python callable still "
            "runs on the numpy loop.")


def _check(func, what: str, sig: tuple, width: int) -> None:
    from numba import njit
    from numba.core.errors import NumbaError

    try:
        disp = njit(_user_copy(func, False))
        disp.compile(sig)
        cres = disp.overloads[sig]
    except NumbaError as exc:
        raise _compile_error(func, what, exc) from None
    _check_return(func, what, cres.signature, width)


def check_law(func, k: int) -> None:
    """Compile the user law alone (float64 arguments, ``params`` a k-tuple), or raise
    :class:`CustomCompileError` naming it and the line numba rejects."""
    from numba import types

    _check(func, "the law", (types.float64,) * 6 + (_tuple_type(k),), 2)


def check_curve(func, k: int) -> None:
    """As :func:`check_law` for a user curve: ``func(t, params)`` returning 8 numbers."""
    from numba import types

    _check(func, "the curve", (types.float64, _tuple_type(k)), 8)


def ensure_compiles(spec, what: str, root: str) -> None:
    """:func:`check_law` / :func:`check_curve` for a user law or curve, once: a marker file
    in ``root`` remembers a function (by its source digest) that compiled, so later processes
    skip the check (its first compile in a process costs seconds of numba's set-up, which a
    kernel loaded from the disk cache never pays)."""
    if spec.checked:
        return
    import numba

    digest = _source_digest(spec.func)
    marker = None if digest is None else os.path.join(
        root, "user-checks", f"{what}-{digest}-{spec.k}-{numba.__version__}")
    if marker is None or not os.path.exists(marker):
        (check_law if what == "law" else check_curve)(spec.func, spec.k)
        if marker is not None:
            try:
                os.makedirs(os.path.dirname(marker), exist_ok=True)
                open(marker, "w").close()
            except OSError:
                pass  # a read-only cache: check again next time
    spec.checked = True


def curve_of(rows: np.ndarray):
    """The user curve of the rows with kind CUSTOM_CURVE (one function for all of them), or
    raise ``Unsupported`` when they mix functions."""
    from formation_lib._compiled import USER_CURVES, Unsupported

    keys = np.unique(rows[:, R_CUSTOM_ID])
    curves = [USER_CURVES.get(int(k)) for k in keys]
    if any(c is None for c in curves):
        raise Unsupported("a reference row names an unknown user curve")
    funcs = {(c.func, c.k) for c in curves}
    if len(funcs) != 1:
        raise Unsupported("a batch of user curves of different functions (or parameter "
                          "counts) runs on the numpy loop; one compiled kernel inlines one")
    return curves[0]


# --- the polynomial trigonometry of the vectorised kernel's copy ------------------------------

_POLY: dict = {}


def _poly_math():
    """A stand-in for the math module in the vectorised kernel's copy of a user function."""
    if "math" in _POLY:
        return _POLY["math"]
    from numba import njit

    from formation_lib.sim._eq_trig import SINCOS_LIMIT, atan2_poly, sincos

    opts = dict(nogil=True, error_model="numpy")

    @njit(**opts)
    def sin(x):
        return sincos(x)[0] if abs(x) <= SINCOS_LIMIT else math.nan

    @njit(**opts)
    def cos(x):
        return sincos(x)[1] if abs(x) <= SINCOS_LIMIT else math.nan

    shim = pytypes.ModuleType("formation_lib_polynomial_math")
    shim.__dict__.update({k: v for k, v in math.__dict__.items() if not k.startswith("__")})
    shim.sin, shim.cos, shim.atan2 = sin, cos, atan2_poly
    _POLY.update(math=shim, swap={math.sin: sin, math.cos: cos, math.atan2: atan2_poly})
    return shim


def _user_copy(func, vector: bool, memo: dict | None = None, tag: str = "check"):
    """``func`` as the kernels compile it: the plain Python functions it calls jitted too
    (so a law may call the user's own helpers), and for the vectorised kernel ``math.sin``/
    ``cos``/``atan2`` read as the polynomial ones."""
    memo = {} if memo is None else memo
    func = getattr(func, "py_func", func)
    if id(func) in memo:
        return memo[id(func)]
    from numba import njit

    g = dict(func.__globals__)
    copy = pytypes.FunctionType(func.__code__, g, func.__name__, func.__defaults__,
                                func.__closure__)
    copy.__qualname__ = f"{func.__qualname__}__{tag}"  # see _relink: a symbol name of its own
    memo[id(func)] = copy
    shim = _poly_math() if vector else None
    for name in _names(func.__code__):
        value = g.get(name)
        if vector and value is math:
            g[name] = shim
        elif vector and isinstance(value, pytypes.BuiltinFunctionType) and \
                value in _POLY["swap"]:
            g[name] = _POLY["swap"][value]
        elif inspect.isfunction(getattr(value, "py_func", value)) and \
                not getattr(value, "__module__", "").startswith(("numba", "numpy")):
            g[name] = njit(nogil=True, error_model="numpy")(_user_copy(value, vector, memo, tag))
    return copy


# --- the glue: the functions that replace the dispatch in the kernels' copies -----------------

_GLUE = '''"""Generated by formation_lib.sim._custom: the user functions as the kernels call
them."""
import math
from formation_lib.sim._eq_memory import load_float
from formation_lib.sim._eq_trig import atan2_poly

_law = None
_curve = None


def law(kind, ex, ey, eth, ce, se, vr, wr, g, z, t=0.0):
    # e_theta from its cos/sin (the kernels compute it only where a built-in law needs it)
    e_theta = {atan2}(se, ce)
    return _law(t, ex, ey, e_theta, vr, wr, {law_params})


def curve(row, t, poly):
    return _curve(t, {row_params})


def lemniscate(p0, p1, p2, p3, t, poly):
    return _curve(t, {lane_params})
'''


def _params_expr(k: int, values: list[str], address: str) -> str:
    """A tuple expression of the k parameters: the values themselves when they fit, else
    loads from the address the first value carries."""
    if k <= len(values):
        return "(" + "".join(f"{v}, " for v in values[:k]) + ")"
    return "(" + "".join(f"load_float({address}, {i}), " for i in range(k)) + ")"


def _glue_source(law_k: int, curve_k: int, vector: bool) -> str:
    return _GLUE.format(
        atan2="atan2_poly" if vector else "math.atan2",
        law_params=_params_expr(law_k, ["g[0]", "g[1]", "g[2]"], "g[0]"),
        row_params=_params_expr(curve_k, [f"row[{R_CURVE + i}]" for i in range(CURVE_SLOTS)],
                                f"row[{R_CURVE}]"),
        lane_params=_params_expr(curve_k, ["p0", "p1", "p2", "p3"], "p0"))


# --- copies of the kernels --------------------------------------------------------------------


def _is_dispatcher(obj) -> bool:
    return hasattr(obj, "py_func") and hasattr(obj, "targetoptions")


def _relink(mod, subs: dict, tag: str, *, top: tuple = (), top_file: str | None = None,
            skip: tuple = ()) -> dict:
    """Copies of the functions of ``mod`` that (transitively) name a key of ``subs``, compiled
    against ``subs``: name -> copy. The copies of the entry points ``top`` name ``top_file``
    as their source file and are disk-cached there; the others compile in the process."""
    from numba import njit

    own = {}
    for name, obj in vars(mod).items():
        fn = obj.py_func if _is_dispatcher(obj) else obj
        if inspect.isfunction(fn) and fn.__module__ == mod.__name__ and name not in skip:
            own[name] = (obj, fn, _names(fn.__code__))
    hit = set(subs)
    changed = True
    while changed:
        changed = False
        for name, (_, _, names) in own.items():
            if name not in hit and names & hit:
                hit.add(name)
                changed = True
    g = dict(vars(mod))
    g.update(subs)
    out = {}
    for name in hit - set(subs):
        if name not in own:
            continue
        obj, fn, _ = own[name]
        code = fn.__code__
        cached = name in top and top_file is not None
        if cached:
            code = code.replace(co_filename=top_file)
        copy = pytypes.FunctionType(code, g, fn.__name__, fn.__defaults__, fn.__closure__)
        # a name of its own: numba's symbol names are module + qualified name + a per-process
        # counter, so a copy loaded from the disk cache could otherwise clash with the
        # built-in function (or another copy) of the same name loaded in this process
        copy.__qualname__, copy.__doc__ = f"{fn.__qualname__}__{tag}", fn.__doc__
        if _is_dispatcher(obj):
            opts = {k: v for k, v in obj.targetoptions.items() if k != "nopython"}
            out[name] = njit(cache=cached, **opts)(copy)
        else:
            out[name] = copy
    g.update(out)
    return out


def _digest(law, curve, root: str) -> str | None:
    parts = [os.path.basename(root), sys.modules["numba"].__version__]
    here = os.path.dirname(os.path.abspath(__file__))
    for name in ("_kernel.py", "_vkernel.py", "_vbuild.py", "_custom.py"):
        with open(os.path.join(here, name), "rb") as fh:
            parts.append(hashlib.sha256(fh.read()).hexdigest())
    for spec, what in ((law, "law"), (curve, "curve")):
        if spec is None:
            parts.append(f"{what}:builtin")
            continue
        d = _source_digest(spec.func)
        if d is None:
            return None
        parts.append(f"{what}:{d}:{spec.k}")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _folder(digest: str | None, root: str) -> str | None:
    """The cache folder of one (law, curve) pair, with the generated files; None: no cache."""
    if digest is None:
        return None
    folder = os.path.join(root, f"user-{digest}")
    try:
        os.makedirs(folder, exist_ok=True)
        here = os.path.dirname(os.path.abspath(__file__))
        for src, dst in (("_kernel.py", "scalar_kernel.py"), ("_vkernel.py", "vector_kernel.py")):
            path = os.path.join(folder, dst)
            if not os.path.exists(path):
                with open(os.path.join(here, src), "rb") as fh:
                    text = fh.read()
                tmp = f"{path}.{os.getpid()}.tmp"
                with open(tmp, "wb") as fh:
                    fh.write(text)
                os.replace(tmp, path)  # never a half-written file where numba stats it
    except OSError:
        return None
    return folder


def _glue_module(law, curve, vector: bool, tag: str):
    """The generated glue module (a real file in a temporary folder: numba compiles it, the
    kernel copy's cache holds its code)."""
    import tempfile

    from numba import njit

    law_k = law.k if law is not None else 0
    curve_k = curve.k if curve is not None else 0
    text = _glue_source(law_k, curve_k, vector)
    folder = tempfile.mkdtemp(prefix="formation_lib_user_")
    name = f"formation_lib_user_glue_{tag}_{'v' if vector else 's'}"
    path = os.path.join(folder, f"{name}.py")
    with open(path, "w") as fh:
        fh.write(text)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # numba rebuilds a function's environment by its module's name
    spec.loader.exec_module(mod)
    opts = dict(nogil=True, error_model="numpy")
    if law is not None:
        mod._law = njit(**opts)(_user_copy(law.func, vector, tag=name))
    if curve is not None:
        mod._curve = njit(**opts)(_user_copy(curve.func, vector, tag=name))
    return {key: njit(**opts)(getattr(mod, key)) for key in ("law", "curve", "lemniscate")}


def kernels(law, curve, vector: bool, root: str, load):
    """The kernel copy for a user law and/or curve: the scalar kernel's entry points (name ->
    function: ``kernel``, ``kernel_sampled``), or for ``vector`` the vectorised module's
    ``run`` (its own kernel compiled with the vectoriser's options); built once per process,
    loaded from the disk cache when it holds them.

    ``root``: the built-in kernels' cache folder (``engine.cache_dir()/<shared digest>``);
    ``load``: ``engine.compiled_module`` (passed in: the engine imports this module)."""
    key = (id(law.func) if law else None, law.k if law else None,
           id(curve.func) if curve else None, curve.k if curve else None, vector)
    with _LOCK:
        if key in _KERNELS:
            return _KERNELS[key]
        _KERNELS[key] = out = _build(law, curve, vector, root, load)
        return out


def _announce(kernel, law, curve, vector: bool, cached: bool) -> None:
    """One line when a kernel copy is compiled rather than loaded (as the built-in kernel's,
    :mod:`formation_lib.sim._compile_notice`; silenced by the same variable)."""
    from formation_lib.sim._compile_notice import kernel_cached

    if os.environ.get("FORMATION_LIB_COMPILE_NOTICE", "1") == "0":
        return
    if cached and kernel_cached(kernel):
        return
    names = " and ".join(f"{what} {spec.func.__qualname__}" for what, spec in
                         (("law", law), ("curve", curve)) if spec is not None)
    where = ("once per machine (cached on disk)" if cached else
             "once per process (its source cannot be read, so it is not cached)")
    print(f"formation_lib: compiling the {'vectorised' if vector else 'scalar'} kernel with "
          f"your {names}, {where}: tens of seconds ...", file=sys.stderr, flush=True)


def _build(law, curve, vector: bool, root: str, load):
    import numba.core.config as numba_config

    mod = load("_vkernel" if vector else "_kernel")  # with the built-in cache folder
    from formation_lib.sim._layout import EQUATION_MODULES

    digest = _digest(law, curve, root)
    folder = _folder(digest, root)
    tag = digest or f"nocache{len(_KERNELS)}"
    glue = _glue_module(law, curve, vector, tag)
    subs = {}
    if law is not None:
        subs["law"] = glue["law"]
    if curve is not None:
        subs["curve"] = glue["curve"]
    label = f"{tag}_{'v' if vector else 's'}"
    eq: dict = {}
    for name in EQUATION_MODULES:  # in import order: copies name the earlier modules' copies
        mod_eq = importlib.import_module(f"formation_lib.sim.{name}")
        eq.update(_relink(mod_eq, {**subs, **eq}, label))
    previous = numba_config.CACHE_DIR
    if folder is not None:
        numba_config.CACHE_DIR = os.path.join(folder, "numba")
    try:
        if not vector:
            top_file = None if folder is None else os.path.join(folder, "scalar_kernel.py")
            copies = _relink(mod, eq, label, top=("kernel", "kernel_sampled"),
                             top_file=top_file)
            _announce(copies["kernel"], law, curve, False, folder is not None)
            return copies
        vsubs = dict(eq)
        if curve is not None:
            vsubs["lemniscate"] = glue["lemniscate"]
        vsubs["fuzzy_step_block"] = _no_fuzzy()
        holder: dict = {}
        vsubs["compiled"] = lambda fuzzy=False: holder["kernel"]  # a user law: kind 0
        top_file = None if folder is None else os.path.join(folder, "vector_kernel.py")
        copies = _relink(mod, vsubs, label, top=("kernel",), top_file=top_file)
        _announce(copies["kernel"], law, curve, True, folder is not None)
        holder["kernel"] = _compile_vector(mod, copies["kernel"])
        return copies["run"]
    finally:
        numba_config.CACHE_DIR = previous


def _no_fuzzy():
    """Stands in for the fuzzy laws' block step in a user law's vector kernel (never called:
    a user law runs the Kanayama branch), so that the copy does not compile the fuzzy path."""
    if "nofuzzy" not in _POLY:
        from numba import njit

        @njit(nogil=True)
        def fuzzy_step_block(a, dt, moving, law, pl, md, pd, limit, dyn, z, t):
            return None

        _POLY["nofuzzy"] = fuzzy_step_block
    return _POLY["nofuzzy"]


_INLINE_THRESHOLD = "100000"


def _compile_vector(mod, kernel):
    """Compile the vector kernel copy with the vectoriser's LLVM options
    (:func:`formation_lib.sim._vbuild.compiled` does the same for the built-in one)."""
    from formation_lib.sim import _vbuild

    with _vbuild._LOCK:
        opts = dict(_vbuild._options())
        # the user's law adds e_theta (atan2) and its sine and cosine to every RK4 stage, which
        # puts rk4_step past the built-in kernel's threshold: LLVM then calls it from the lane
        # loop, which is not vectorised (measured: 6x the built-in's time per robot-step)
        opts["inline-threshold"] = (_INLINE_THRESHOLD, opts["inline-threshold"][1])
        with _vbuild.llvm_options(opts), _vbuild._QuietRemarks():
            kernel.compile(mod.signature())
    kernel.disable_compile()
    return kernel
