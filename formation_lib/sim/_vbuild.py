"""Compiling the vectorised kernel (:mod:`formation_lib.sim._vkernel`) with its LLVM options,
once per process, and reporting the packed instructions of its machine code (private).

Apart from the kernel so that the kernel module holds the kernel; every function takes the
kernel module ``mod`` (its ``kernel``, ``sincos_array``, ``signature`` and ``LANES``).
"""

import contextlib
import threading

# re-entrant: compiled() holds it around llvm_options()
_LOCK = threading.RLock()
_COMPILED: dict = {}


def _options(fuzzy: bool = False) -> dict[str, tuple[str, str]]:
    """The LLVM options of a vectorised kernel's compile, Kanayama's specialisation or the fuzzy
    laws' (``fuzzy``): name -> (value, value restored).

    * ``-inline-threshold``: the lane loop must be one straight body to be vectorised, so
      everything it calls (``_equations.rk4_step``, four ``stage`` calls, a fuzzy law's rule
      walk) must be inlined. Kanayama's: KANAYAMA_INLINE; the fuzzy laws': 100,000, as LLVM's
      -O3 inliner refuses functions that large (at 5,000 the fuzzy laws' ``rk4_step`` stayed a
      call). (numba's own ``inline="always"`` does it at its IR level, but made the compile 5x
      slower: 90 s of type inference.) The fuzzy laws' threshold made Kanayama 3-5 % slower
      than at 5,000 and its compile longer, hence a specialisation per law. Restored to 250,
      the threshold of LLVM's -O3 pipeline, which is numba's default (once given, LLVM uses
      this value at every level).
    * ``-force-vector-width``: 8 doubles per operation with AVX-512 (one zmm register); with
      AVX2, 8 (two ymm) for Kanayama's specialisation and 4 (one ymm) for the fuzzy laws'.
      Measured on an AVX2 Zen 3 (thread CPU time, same run, ``benchmarks/bench_versions.py``):
      at 8 the fuzzy laws spilled more and PDC ran 7 % slower; a user law re-implementing
      Kanayama ran 121 ns per robot-step at 8 against 145 at 4, Kanayama 82 against 84. Once
      the metrics were lane loops, PDC ran 4 % faster at 8 but paper-literal 17 % slower
      (``benchmarks/results.md``); the two share this specialisation, hence one width.
      Restored to 0 (LLVM's default: the cost model chooses).
    * ``-memory-check-merge-threshold=100000``: the loop-access analysis gives up on a loop
      whose loads it cannot group in that many comparisons (LLVM's default 100), and then the
      loop is not vectorised; the paper-literal law's 32-rule walk (288 table loads per stage)
      is past the default. Restored to 100.
    """
    import llvmlite.binding as llvm

    wide = bool(llvm.get_host_cpu_features().get("avx512f", False))
    return {"inline-threshold": ("100000" if fuzzy else KANAYAMA_INLINE, "250"),
            "force-vector-width": ("8" if wide or not fuzzy else "4", "0"),
            "memory-check-merge-threshold": ("100000", "100")}


KANAYAMA_INLINE = "5000"
"""The inlining threshold of the Kanayama (and user-law-free) specialisation (:func:`_options`)."""


SCALAR_OPTIONS = {"inline-threshold": ("20000", "250")}
"""The scalar kernel's LLVM options (``engine.run`` compiles it under them): an inlining
threshold high enough that the per-stage functions of :mod:`formation_lib.sim._equations` are
inlined into the robot loop, their ``poly`` flag folded and their tuples kept in registers. At
LLVM's default (250) ``stage``, ``rk4_step`` and the fuzzy law stay calls, and the refactored
kernel ran 1.3-2.6x slower than the hand-inlined one of commit a7ba215 (same run, same plans).
At 5,000, once the equations were split by concept, the paper-literal rule loop ran 6 % slower
than before the split (LLVM's inlining order); at 20,000, measured against 5,000 before the
split (thread CPU time, same run, 1,000 robots): Kanayama 231 against 302 ns per robot-step,
PDC 554 against 641, paper-literal 1,231 against 1,267; the same cold compile time."""


@contextlib.contextmanager
def llvm_options(opts: dict[str, tuple[str, str]]):
    """Set LLVM options (name -> (value, value restored)) for the compiles inside the block
    (process-wide: a lock keeps this module's other compiles out)."""
    import llvmlite.binding as llvm

    with _LOCK:
        try:
            for name, (value, _) in opts.items():
                llvm.set_option("formation_lib", f"-{name}={value}")
            yield
        finally:
            for name, (_, default) in opts.items():
                llvm.set_option("formation_lib", f"-{name}={default}")


class _QuietRemarks:
    """Send LLVM's "remark:" lines of a compile to nowhere, and anything else to stderr.

    With a forced vector width, LLVM reports every loop it could not vectorise (the kernel's
    scalar bookkeeping loops) on the C-level stderr; those lines are expected, not news.
    """

    def __enter__(self):
        import os
        import sys
        import tempfile

        sys.stderr.flush()
        self._file = tempfile.TemporaryFile(mode="w+b")
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def __exit__(self, *exc):
        import os
        import sys

        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        for text in self._file.read().decode(errors="replace").splitlines():
            if not text.startswith("remark: "):
                print(text, file=sys.stderr)
        self._file.close()
        return False


def compiled(mod, fuzzy: bool = False):
    """The vectorised kernel's specialisation for Kanayama (and user laws) or, ``fuzzy``, for
    the fuzzy laws, compiled (or loaded from numba's disk cache) once per process.

    The LLVM options of :func:`_options` are set for the duration of this compile only, then
    restored (a lock keeps other threads of this module out; another thread compiling an
    unrelated numba function at that instant would see them too, which is harmless: they
    change inlining and vector widths, never the result of an IEEE operation). Later compiles
    of the kernel, for other argument types, are disabled:
    :func:`~formation_lib.sim.engine.run` always passes the types compiled here. A load from
    the disk cache compiles nothing, so the options do not matter there (numba's cache is
    keyed by the CPU and its features, so a cache made on another CPU is not loaded).
    """
    key = "fuzzy" if fuzzy else "kanayama"
    if key in _COMPILED:
        return _COMPILED[key]
    from numba import types as t

    with _LOCK:
        if key not in _COMPILED:
            mod.kernel.disable_compile(False)  # the other specialisation may be compiled
            with llvm_options(_options(fuzzy)), _QuietRemarks():
                mod.kernel.compile(mod.signature(fuzzy))
                if "sincos" not in _COMPILED:
                    mod.sincos_array.compile((t.float64[::1],) * 3)
            mod.kernel.disable_compile()
            mod.sincos_array.disable_compile()
            _COMPILED[key] = _COMPILED["sincos"] = mod.kernel
            counts = _packed_counts(mod)
            if counts is not None:  # compiled here, not loaded: keep the counts by the cache
                _write_counts(mod, counts)
    return _COMPILED[key]


def _packed_counts(mod) -> dict | None:
    """Packed double instructions on zmm/ymm in the kernel and in sincos_array, or None when
    numba has no assembly for them (loaded from its disk cache)."""
    import re
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        asm = {name: "\n".join(fn.inspect_asm().values())
               for name, fn in (("kernel", mod.kernel), ("sincos", mod.sincos_array))}
    if any("cached code" in str(w.message) for w in caught):
        return None
    packed = re.compile(r"^\s*v\w*pd\s.*%(zmm|ymm)", re.MULTILINE)
    out = {}
    for name, text in asm.items():
        regs = [m.group(1) for m in packed.finditer(text)]
        out[f"{name}_packed_zmm"] = regs.count("zmm")
        out[f"{name}_packed_ymm"] = regs.count("ymm")
    return out


def _counts_file(mod):
    """Where the counts of the compile that made the disk cache are kept, and the stamp of
    the source they belong to (numba's own: a hash of this file); None if unknown."""
    import os

    import llvmlite.binding as llvm

    try:
        cache = mod.kernel._cache
        stamp = cache._impl.locator.get_source_stamp()
        # numba's cache also holds one entry per CPU: the counts are kept per CPU as well
        cpu = f"{llvm.get_host_cpu_name()} {llvm.get_host_cpu_features().flatten()}"
        return (os.path.join(cache._cache_path, "_vkernel.packed.json"),
                f"{stamp.hex() if isinstance(stamp, bytes) else stamp!r} {cpu}")
    except (AttributeError, TypeError):  # numba internals moved: fall back to a subprocess
        return None


def _write_counts(mod, counts: dict) -> None:
    import json
    import os

    where = _counts_file(mod)
    if where is None:
        return
    path, stamp = where
    try:
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            json.dump({"stamp": stamp, **counts}, fh)
        os.replace(tmp, path)  # never a half-written file where vector_info reads
    except OSError:
        pass


def _read_counts(mod) -> dict | None:
    import json

    where = _counts_file(mod)
    if where is None:
        return None
    path, stamp = where
    try:
        with open(path) as fh:
            saved = json.load(fh)
    except (OSError, ValueError):
        return None
    return saved if saved.pop("stamp", None) == stamp else None


def vector_info(mod) -> dict:
    """What the compiled kernel's machine code uses: counts of packed double-precision
    instructions on 512-bit (zmm) and 256-bit (ymm) registers in the kernel and in
    :func:`sincos_array`, the host CPU and its AVX2/AVX-512 support, the LLVM options.

    Counts near zero mean LLVM did not vectorise the loops (``tests/test_vkernel.py`` fails
    on that). numba keeps no assembly for a function loaded from its disk cache, so the
    counts of the compile that wrote the cache are kept beside it (with the hash of this
    source file, the cache's own key); without them the kernel is compiled afresh in a
    subprocess with an empty cache directory (~20 s). ``"source"`` says which.
    """
    import llvmlite.binding as llvm

    compiled(mod)
    out = {"cpu": llvm.get_host_cpu_name(), "lanes": mod.LANES,
           "options": {k: v[0] for k, v in _options().items()}}
    feats = llvm.get_host_cpu_features()
    out["avx2"] = bool(feats.get("avx2", False))
    out["avx512f"] = bool(feats.get("avx512f", False))
    counts = _packed_counts(mod)
    if counts is not None:
        return {**out, **counts, "source": "this process's compile"}
    counts = _read_counts(mod)
    if counts is not None:
        return {**out, **counts, "source": "the compile that wrote numba's disk cache"}
    return _vector_info_fresh()


def _vector_info_fresh() -> dict:
    import json
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = ("import json; from formation_lib.sim.engine import compiled_module; "
                "_vkernel = compiled_module('_vkernel'); "
                "print(json.dumps(_vkernel.vector_info()))")
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["source"] = "a fresh compile in a subprocess (this process loaded it from the cache)"
    return out
