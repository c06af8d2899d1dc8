"""Compiled fixed-step RK4 engine (numba) for :func:`formation_lib.sim.simulate.simulate`.

The numpy simulator (:mod:`formation_lib.sim.simulate`) stays the reference implementation: this
module integrates *the same* closed loop with *the same* classical RK4 step, robot by robot, in
one compiled loop, and ``tests/test_engine.py`` checks every supported case against the numpy
path on the same inputs. :func:`~formation_lib.sim.simulate.simulate` picks it with
``engine="auto"`` whenever the reference and the controller are of a kind it knows, and falls
back to numpy otherwise (a Python callable ``controller(t, error, ref)`` or path the kernel
cannot call). A user's law or curve given through :func:`formation_lib.custom_law` /
:func:`formation_lib.custom_curve` runs compiled: :mod:`formation_lib.sim._custom` builds a copy
of each kernel with the user function inlined (:func:`scalar_kernel`, :func:`vector_run`).

Why this design
---------------
* **Robot-outer loop, state in registers.** Robots never interact in the closed loop (the
  followers' references are built from the leader's *reference*, not its pose), so each robot
  is integrated over all its steps before the next one, with its 11 states as local scalars.
  Nothing is allocated per step; the per-step cost is a handful of ``sin``/``cos`` and about a
  hundred flops per stage. Batched numpy cannot reach this: each of its ~40 array operations per
  stage makes a pass over memory and pays ~1 us of call overhead, which dominates at 1-3 robots.
* **No reference counting in the loop.** numba gives each array argument of a called (or
  inlined) function an atomic increment and decrement, and does not prune them in this loop's
  branchy code: they were ~60 % of the time (perf). The kernel therefore hands the per-step
  functions the arrays' data *addresses* (two tiny LLVM intrinsics load and store through them);
  :func:`run` checks the layouts they assume.
* **Each reference evaluated at the distinct stage times only.** A reference's time-dependent
  part (the curve, and for a formation the leader quantities and the SBC point) is evaluated at
  ``t + dt/2`` once for stages 2 and 3 and at ``t + dt``, which is kept as the next step's stage
  1: two evaluations per step instead of four. Only the follower-heading part (one ``sin``/``cos``)
  is per stage. Angles enter through cos/sin pairs and the addition formulas (leader heading =
  unit tangent, bearings' cos/sin computed once), so a follower stage has no ``atan2``; the
  recorded reference heading and ``e_theta`` are computed only on recorded steps.
* **References in closed form inside the kernel**, not as precomputed tables. The built-in
  curves (:func:`~formation_lib.reference.curves.circle`, ``line``, ``lemniscate``) carry their
  parameters (``ParametricCurve.closed_form``), and a
  :class:`~formation_lib.reference.formation.FormationReference` (every reading, constant or
  changing
  slots) is eqs. (2)-(4) written out for scalars. Each robot carries one row of 14 numbers, so
  10,000 robots with 10,000 different circles cost 1 MB, where tables at the 2 N + 1 RK4 stage
  times would cost 5 MB *per robot* for 60 s at 1 kHz. The ``"offset"``/``"direct"`` follower
  heading ``theta_fr' = w_fr(t, theta_fr)``, which the numpy reference integrates with DOP853
  at 1e-12, is here a twelfth RK4 state: the same ODE, discretised with the robot's own step
  (the difference is RK4's ``O(dt^4)`` global error on a mode of about 2 rad/s, ~1e-12 rad at
  1 ms).
* **Kinematic laws**: :class:`~formation_lib.control.kanayama.Kanayama` (one row of gains, or one
  per robot), :class:`~formation_lib.control.pdc.PdcController` and
  :class:`~formation_lib.control.literal.LiteralPdcController` (their rule boxes and gains are
  copied into arrays; memberships are the same clipped products as
  :class:`~formation_lib.control.fuzzy.SectorRules`).
* **The equations once.** Curves, formation slots, the separation-bearing readings, posture
  error, the laws, limiter, computed torque, plant and the RK4 step are scalar numba functions
  in :mod:`formation_lib.sim._equations`; both kernels are drivers of a memory layout around
  them (registers here, structure-of-arrays blocks in the vectorised one), and every index
  layout (reference row, states, stage outputs, metric accumulators, status codes, the kernels'
  grouped arguments) is named in :mod:`formation_lib.sim._layout`. numba keys its disk cache by
  a function's own file only, so the kernels are cached in a folder named by a digest of the
  shared modules (:func:`shared_source_digest`): an edit of the equations recompiles them.
* **Sampled-data control and wheel-speed noise** (issue 18 item 4) run on the scalar kernel's
  second entry, ``kernel_sampled``, compiled on first use so that the plain kernel carries
  none of it: the controller every ``control_period`` with its torque held while RK4
  integrates the plant (``simulate._integrate_sampled`` step for step; chunks start at
  sampling instants, so no held output crosses a call), the noise from the counter-based
  stream of :mod:`formation_lib.sim.noise` (draw ``k`` of robot ``r`` a function of
  ``(seed, r, k)``), which the numpy loop draws too. The vectorised kernel leaves both to it.
* **What is stored is what is asked**: recorded channels are separate arrays, allocated only when
  requested, every ``record_every``-th step; ``record="metrics"`` keeps 12 numbers per robot,
  updated at each recorded sample with the definitions of :mod:`formation_lib.analysis.metrics`. A
  sample
  costs a few compares: each running maximum also keeps a cheap bound (squared norm, |sin
  e_theta|) with 1e-12 of slack, and ``hypot``/``atan2`` run only for samples that pass it, so
  the maxima are exactly those of the full computation.
* **First-call cost**: numba is imported on the first compiled run (~0.15 s) and the kernel
  (:mod:`formation_lib.sim._kernel`, top-level functions so that numba can cache them) is compiled
  once, 5-15 s, and cached on disk (``cache=True``, in :func:`cache_dir`: a user cache folder, or
  ``NUMBA_CACHE_DIR``); later processes load it in ~0.2 s. ``benchmarks/bench_first_call.py``
  measures both.
* **A vectorised path for batches** (:mod:`formation_lib.sim._vkernel`, the default from
  :data:`VECTOR_MIN_ROBOTS` robots; :data:`KERNEL` or ``FORMATION_LIB_KERNEL`` force either).
  The robot-outer loop above is scalar code: one robot per instruction, ~12 libm ``sin``/``cos``
  calls per step. The same step written structure-of-arrays, robots innermost, with a
  polynomial sincos (fdlibm's, <= 1 ulp) and the limiter and metric maxima as selects, is
  compiled by LLVM's loop vectoriser to packed AVX2/AVX-512 code, 8 robots per instruction;
  ``benchmarks/bench_vector.py`` measures both kernels in one run (5-6x fewer ns per
  robot-step with AVX-512, 3.2-3.4x with AVX2; ``benchmarks/results.md``). Its design, the LLVM
  options it sets for its own compile only, and what it leaves to the scalar kernel are in that
  module's docstring. No other engine in the lock does better here: without
  JAX/XLA the candidates are numba's ``parallel=True``/``prange`` (threads, not vectors) and
  numpy (memory-bound, see above); numba with llvmlite is what reaches the vector units.
* **Threads for batches.** The kernel releases the GIL and advances a range of robots, so
  :func:`run` splits a batch (over ~20 ms of work) into blocks that a thread pool takes in turn
  (:data:`MAX_THREADS`, default: the usable cores). No ``prange``: it would triple the compile
  time, and plain threads give the same speed-up. Each robot's arithmetic is identical whatever
  thread or block runs it, so results are bit-identical to one thread.

Floating point: operations are those of the numpy code up to re-association (e.g. ``cos e_theta``
as ``cos theta_r cos theta + sin theta_r sin theta`` rather than the cosine of a wrapped
difference), so trajectories agree to round-off amplified by the closed loop, not bit for bit.
"""

from __future__ import annotations

import os
import time as _time

import numpy as np

from formation_lib._compiled import (
    CONTROLLER_KIND,
    CUSTOM_CURVE,
    CUSTOM_LAW,
    R_KIND,
    ROW,
    CompiledController,
    CompiledReference,
    Unsupported,
)
from formation_lib.sim import _layout as L
from formation_lib.sim.result import METRIC_KEYS

__all__ = ["CompiledPlan", "Unsupported", "plan", "run", "warm_up", "KERNEL_CHANNELS",
           "METRIC_KEYS"]

KERNEL_CHANNELS = (("pose", 3), ("reference_pose", 3), ("reference_velocity", 2),
                   ("posture_error", 3), ("command", 2), ("wheel_reference", 2),
                   ("wheel_speed", 2), ("torque", 2), ("saturated", 1))
"""Signals the kernel can record, with their widths (the derived ones are differences)."""



def _reference_form(reference) -> tuple[CompiledReference, object]:
    """The reference's rows, and its user curve (:func:`formation_lib.custom_curve`) or None."""
    form = getattr(reference, "compiled_form", None)
    form = form() if form is not None else None
    if form is None:
        raise Unsupported(f"reference of type {type(reference).__name__} has no compiled form "
                          "(only circle, line, lemniscate, custom_curve, their stacks and "
                          "formations on them are compiled)")
    user = form.rows[:, R_KIND] == CUSTOM_CURVE
    if not user.any():
        return form, None
    from formation_lib.sim import _custom

    if not user.all():
        raise Unsupported("a batch mixing a custom_curve with built-in curves runs on the "
                          "numpy loop (one compiled kernel inlines one curve function)")
    curve = _custom.curve_of(form.rows)
    _custom.ensure_compiles(curve, "curve", _user_root())  # a named error, before a kernel
    return form, curve


def _controller_form(controller, n: int) -> CompiledController:
    form = getattr(controller, "compiled_form", None)
    form = form(n) if form is not None else None
    if form is None:
        raise Unsupported(f"controller of type {type(controller).__name__} has no compiled form")
    if form.kind == CUSTOM_LAW:
        from formation_lib.sim import _custom

        _custom.ensure_compiles(form.custom[0], "law", _user_root())  # a named error first
        return form
    p = 4 if form.kind == CONTROLLER_KIND["pdc"] else 5
    if form.kind != CONTROLLER_KIND["kanayama"] and (
            form.lo.shape != (p,) or form.F.shape[1:] != (
                (2, 3) if form.kind == CONTROLLER_KIND["pdc"] else (3, 3))
            or form.F.shape[0] != form.bits.shape[0]):
        raise Unsupported(f"{type(controller).__name__} with an unexpected rule layout")
    return form


# --- the plan: everything the kernel needs, built once per simulate call ---------------------


class CompiledPlan:
    """Arrays describing one :func:`simulate` case for the compiled kernel.

    Built by :func:`plan`; not meant to be constructed directly.
    """

    def __init__(self, rows, heading0, ctrl, plant, model, pid, limit, dynamics, clip=False):
        self.rows, self.heading0 = rows, heading0
        (self.kind, self.gains, self.lo, self.hi, self.var, self.bits, self.F) = ctrl
        self.plant, self.model, self.pid = plant, model, pid
        self.limit, self.dynamics = float(limit), bool(dynamics)
        self.clip = bool(clip)  # wheel_limit_policy "clip" (each wheel) instead of "scale"
        # issue 10: the physical envelope (formation_lib.sim.envelope), set by simulate; the
        # kernel stops a robot past it with status 3 (wheel speed) or 4 (position error)
        self.wheel_bound = self.error_bound = np.inf
        # a user law / curve (formation_lib.sim._custom): the kernels' copies that inline them
        self.custom_law = self.custom_curve = None
        self.keep: tuple = ()  # arrays whose addresses the rows or gains hold
        # issue 18 item 4, set by simulate: sampled-data control (steps per control period,
        # None: continuous; and the filters' T_e + Ts, T_r + Ts [s]) and wheel-speed noise
        # (per-robot std [rad/s], None: none; the stream key of sim.noise.noise_key)
        self.steps_per_sample: int | None = None
        self.sample_filters = (0.0, 0.0)
        self.noise_std: np.ndarray | None = None
        self.noise_key = 0

    @property
    def sampled_or_noisy(self) -> bool:
        """Whether the run needs the scalar kernel's sampled/noisy entry."""
        return self.steps_per_sample is not None or self.noise_std is not None

    @property
    def custom(self) -> bool:
        """Whether a user law or curve runs (on the kernels' copies)."""
        return self.custom_law is not None or self.custom_curve is not None


def _robot_array(p) -> np.ndarray:
    from formation_lib.robot.dynamics import mass_matrix_entries

    m11, m12 = mass_matrix_entries(p.R, p.L, p.d, p.m_c, p.m_w, p.I_c, p.I_w, p.I_m)
    # c = coef theta_dot, the same association as models.coriolis_entry
    return np.array([1.0 / p.R, p.L, m11, m12, p.R**2 / (2 * p.L) * p.m_c * p.d, 1.0 / p.L,
                     1.0 / (m11 * m11 - m12 * m12), p.R])


def plan(reference, controller, robot, model, pid, wheel_limit: float,
         dynamics: bool, wheel_limit_policy: str = "scale") -> CompiledPlan:
    """Translate a simulate case into kernel arrays.

    Parameters
    ----------
    reference, controller, robot, model, pid, wheel_limit, dynamics, wheel_limit_policy
        As :func:`formation_lib.sim.simulate.simulate` (``wheel_limit`` already ``inf`` for none).

    Returns
    -------
    CompiledPlan

    Raises
    ------
    Unsupported
        When the reference or the controller is of a kind the kernel does not evaluate.
    """
    import importlib.util

    if importlib.util.find_spec("numba") is None:
        raise Unsupported("numba is not installed")
    n = reference.n_robots
    ref, user_curve = _reference_form(reference)
    rows = np.ascontiguousarray(ref.rows, dtype=float)
    if rows.shape != (n, ROW):
        raise Unsupported("reference rows do not match n_robots")
    c = _controller_form(controller, n)
    # a user law runs where Kanayama's branch is (kind 0) in the kernels' copies
    kind = 0 if c.kind == CUSTOM_LAW else c.kind
    ctrl = (kind, c.gains, c.lo, c.hi, c.varies, c.bits, c.F)
    pid_arr = np.array([pid.kr, pid.kp, pid.ki, pid.kd, 1.0 / pid.derivative_filter,
                        1.0 / pid.reference_filter])
    out = CompiledPlan(rows, np.asarray(ref.heading0, dtype=float).copy(), ctrl,
                       _robot_array(robot),
                       _robot_array(model), pid_arr, wheel_limit, dynamics,
                       clip=wheel_limit_policy == "clip")
    if c.kind == CUSTOM_LAW:
        out.custom_law = c.custom[0]
        out.keep += (c.custom[1],)
    if user_curve is not None:
        out.custom_curve = user_curve
        out.keep += (user_curve.rows,)
    return out


# --- the kernel ---------------------------------------------------------------------------------

_KERNELS: dict = {}


def cache_dir() -> str:
    """Where the compiled kernel is cached on disk.

    ``NUMBA_CACHE_DIR`` when set, else ``$XDG_CACHE_HOME/formation_lib/numba`` (default
    ``~/.cache/formation_lib/numba``): outside the package, so that a read-only install works
    and a checkout stays clean.
    """
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return env
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "formation_lib", "numba")


def shared_source_digest() -> str:
    """A digest of the modules every kernel compiles in (equations, ``L.EQUATION_MODULES``, and
    layouts).

    numba keys a cached function by its own file only: a kernel cached before an edit of
    :mod:`formation_lib.sim._equations` would load with the old equations inlined. The kernels
    are therefore cached in a folder named by this digest, so such an edit starts afresh.
    """
    import hashlib

    from formation_lib import _compiled
    from formation_lib.sim import _layout

    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    # sim/noise.py: the noise stream's constants, which _equations compiles in; _vbuild.py:
    # the LLVM options (inlining, vector width) the code was compiled with
    for path in ([os.path.join(here, f"{name}.py") for name in L.EQUATION_MODULES]
                 + [_layout.__file__, _compiled.__file__, os.path.join(here, "noise.py"),
                    os.path.join(here, "_vbuild.py")]):
        with open(path, "rb") as fh:
            h.update(fh.read())
    return f"eq-{h.hexdigest()[:16]}"


def compiled_module(name: str):
    """Import ``formation_lib.sim.<name>``, a module of numba-cached kernels, caching in
    :func:`cache_dir`.

    numba picks a function's cache folder when the function is decorated: the setting points
    at ours while the module is imported, then is given back to the process.
    """
    import importlib
    import sys

    full = f"formation_lib.sim.{name}"
    if full in sys.modules:
        return sys.modules[full]
    import numba.core.config as numba_config

    previous = numba_config.CACHE_DIR
    numba_config.CACHE_DIR = _user_root()
    try:
        return importlib.import_module(full)
    finally:
        numba_config.CACHE_DIR = previous


def _user_root() -> str:
    """The cache folder of today's kernels: :func:`cache_dir` / :func:`shared_source_digest`."""
    return os.path.join(cache_dir(), shared_source_digest())


def scalar_kernel(p: CompiledPlan, sampled: bool = False):
    """The scalar kernel for the plan (``sampled``: its sampled/noisy entry): the built-in one,
    or for a user law or curve its copy (:mod:`formation_lib.sim._custom`)."""
    if not p.custom:
        return _builtin_kernel("kernel_sampled" if sampled else "kernel")
    from formation_lib.sim import _custom

    copies = _custom.kernels(p.custom_law, p.custom_curve, False, _user_root(),
                             compiled_module)
    return copies["kernel_sampled" if sampled else "kernel"]


def vector_run(p: CompiledPlan):
    """The vectorised kernel's ``run`` for the plan (built-in, or a user law's copy)."""
    if p.custom:
        from formation_lib.sim import _custom

        return _custom.kernels(p.custom_law, p.custom_curve, True, _user_root(),
                               compiled_module)
    return compiled_module("_vkernel").run


def _builtin_kernel(name: str = "kernel"):
    """A built-in scalar kernel entry of :mod:`formation_lib.sim._kernel` (``"kernel"``, or
    ``"kernel_sampled"`` for the sampled/noisy loop): numba imported, loaded from its disk cache
    or compiled on its first use only."""
    if name not in _KERNELS:
        _kernel = compiled_module("_kernel")
        from formation_lib.sim._compile_notice import announce_compile

        announce_compile(getattr(_kernel, name))  # one line when the disk cache is cold
        _KERNELS[name] = getattr(_kernel, name)
    return _KERNELS[name]


def _compile_scalar(k, args: tuple) -> None:
    """Compile (or load from the disk cache) the scalar kernel ``k`` for these arguments'
    types under its LLVM options (``_vbuild.SCALAR_OPTIONS``: the per-stage equations inlined),
    before a call would compile it under numba's defaults."""
    from numba import typeof

    sig = tuple(typeof(a) for a in args)
    if sig not in k.overloads:
        from formation_lib.sim import _vbuild

        with _vbuild.llvm_options(_vbuild.SCALAR_OPTIONS):
            k.compile(sig)


def warm_up() -> dict[str, float]:
    """Import numba and load (or compile) the kernel; returns the seconds each part took.

    Returns
    -------
    dict
        ``import_s`` (numba import), ``compile_s`` (loading from the disk cache, or compiling
        when the cache is cold or stale) for a tiny run.
    """
    t0 = _time.perf_counter()
    import numba  # noqa: F401

    t1 = _time.perf_counter()
    from formation_lib.control.kanayama import Kanayama
    from formation_lib.control.pid import PidGains
    from formation_lib.reference.curves import circle
    from formation_lib.robot.params import RobotParams

    p = plan(circle(), Kanayama(), RobotParams(), RobotParams(), PidGains(), 15.0, True)
    run(p, np.zeros((1, 11)), 1, 1e-3, 1, {}, None)
    return {"import_s": t1 - t0, "compile_s": _time.perf_counter() - t1}


MAX_THREADS: int | None = None
"""Threads for a batch (None: the ``FORMATION_LIB_THREADS`` environment variable, else the
cores this process may run on). Results do not depend on it: each robot's arithmetic is the same
in any thread."""

# below this many robot-steps (~20 ms) a batch runs in the calling thread (a pool costs ~0.1 ms)
_MIN_THREADED_WORK = 100_000


def _threads() -> int:
    if MAX_THREADS is not None:
        return max(1, int(MAX_THREADS))
    env = os.environ.get("FORMATION_LIB_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise ValueError(f"the environment variable FORMATION_LIB_THREADS must be a whole "
                             f"number of threads >= 1 (or unset for the usable cores); got "
                             f"{env!r}") from None
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _robot_blocks(n: int, n_steps: int) -> list[tuple[int, int]]:
    """Ranges of robots handed to the threads: one block when threading does not pay."""
    workers = _threads()
    if workers == 1 or n == 1 or n * n_steps < _MIN_THREADED_WORK:
        return [(0, n)]
    # several blocks per thread, so that a thread slowed by a busy core takes fewer of them
    size = max(1, -(-n // (8 * workers)))
    return [(r, min(r + size, n)) for r in range(0, n, size)]


KERNEL: str | None = None
"""Which kernel runs a batch: ``"auto"``, ``"scalar"`` or ``"vector"`` (None: the
``FORMATION_LIB_KERNEL`` environment variable, else ``"auto"``). ``"auto"`` takes the
vectorised kernel (:mod:`formation_lib.sim._vkernel`) for batches of at least
:data:`VECTOR_MIN_ROBOTS` robots it supports, the scalar one otherwise."""

VECTOR_MIN_ROBOTS = 8
"""Smallest batch that ``"auto"`` runs on the vectorised kernel: below it the padding of a
block to :data:`formation_lib.sim._vkernel.LANES` robots costs more than the vectors save
(``benchmarks/bench_vector.py``'s small-batch table)."""

_KERNEL_CHOICES = ("auto", "scalar", "vector")


def kernel_choice(p: CompiledPlan, n_steps: int, dt: float, kernel: str | None = None) -> str:
    """``"scalar"`` or ``"vector"``: the kernel :func:`run` uses for this plan.

    Raises
    ------
    ValueError
        On an unknown choice (naming where it came from), or ``"vector"`` forced for a case
        the vectorised kernel does not run (saying why).
    """
    import os

    where = "kernel"
    if kernel is None:
        kernel, where = KERNEL, "engine.KERNEL"
    if kernel is None:
        kernel, where = os.environ.get("FORMATION_LIB_KERNEL") or "auto", \
            "FORMATION_LIB_KERNEL"
    if kernel not in _KERNEL_CHOICES:
        raise ValueError(f"{where} must be one of {_KERNEL_CHOICES}, got {kernel!r}")
    if kernel == "scalar":
        return "scalar"
    _vkernel = compiled_module("_vkernel")
    why = _vkernel.unsupported(p, n_steps, dt)
    if kernel == "vector":
        if why is not None:
            raise ValueError(f"{where}='vector' cannot run this case: {why}; use 'auto' or "
                             "'scalar'")
        return "vector"
    return "vector" if why is None and p.rows.shape[0] >= VECTOR_MIN_ROBOTS else "scalar"


# issue 10: robot-steps per kernel call of one block. The run advances in chunks of steps so that
# Python regains control (a KeyboardInterrupt is raised, the progress bar moves) every 25 ms
# (0.5 us a robot-step, metrics run, benchmarks/bench_envelope.py) to 250 ms (5 us, the same
# machine under heavy load); chunked and one-call runs take the same time (ratio 0.997).
# Chunk boundaries depend on the run alone, never on wall time, and a chunked run is
# bit-identical to one call (the kernel resumes from the stored state at i0 with the same
# step-time expressions).
_CHUNK_WORK = 50_000


def _chunk_size(block: int) -> int:
    """Steps per chunk for a block of ``block`` robots (a lazy range: nothing of the run's
    length is allocated, so a 1e12-step metrics run streams)."""
    return max(1, _CHUNK_WORK // max(1, block))


def kernel_channels(channels: dict[str, np.ndarray], n: int) -> list[np.ndarray]:
    """The recorded channels in :data:`KERNEL_CHANNELS` order, empty arrays for the absent.

    Both kernels write through raw addresses with this layout, so it is checked here.
    """
    e3, e2 = np.zeros((0, 0, 0)), np.zeros((0, 0), dtype=np.bool_)
    ch = [channels.get(name, e2 if name == "saturated" else e3) for name, _ in KERNEL_CHANNELS]
    for (name, width), arr in zip(KERNEL_CHANNELS, ch, strict=True):
        shape = (arr.shape[0], n) if name == "saturated" else (arr.shape[0], n, width)
        if arr.size and (not arr.flags.c_contiguous or arr.shape != shape
                         or arr.dtype != (np.bool_ if name == "saturated" else np.float64)):
            raise ValueError(f"channel {name!r} must be a C-contiguous {shape} array")
    return ch


def kernel_floats(p: CompiledPlan, dt: float, frac: float, floor: float) -> np.ndarray:
    """The floats of a run in the kernels' layout (:mod:`formation_lib.sim._layout`, ``FL_*``)."""
    out = np.empty(L.N_FLOATS)
    out[L.FL_PLANT:L.FL_PLANT + 8], out[L.FL_MODEL:L.FL_MODEL + 8] = p.plant, p.model
    out[L.FL_PID:L.FL_PID + 6] = p.pid
    out[L.FL_DT], out[L.FL_LIMIT], out[L.FL_FRAC], out[L.FL_FLOOR] = dt, p.limit, frac, floor
    out[L.FL_WHEEL_BOUND] = float(p.wheel_bound)
    out[L.FL_ERROR_BOUND2] = float(p.error_bound) ** 2
    # simulate._integrate_sampled's period = per_sample * dt, the same product
    out[L.FL_PERIOD] = (p.steps_per_sample or 0) * dt
    out[L.FL_TE_TS], out[L.FL_TR_TS] = p.sample_filters
    return out


def kernel_ints(p: CompiledPlan, block: tuple[int, int], i0: int, i1: int, n_steps: int,
                every: int, j_steady: int) -> np.ndarray:
    """The integers of one kernel call in the kernels' layout (``_layout.I_*``)."""
    out = np.zeros(L.N_INTS, dtype=np.int64)
    out[L.I_R0], out[L.I_R1], out[L.I_STEP0], out[L.I_STEP1] = block[0], block[1], i0, i1
    out[L.I_N_STEPS], out[L.I_EVERY], out[L.I_J_STEADY] = n_steps, every, j_steady
    out[L.I_LAW], out[L.I_CLIP], out[L.I_DYN] = p.kind, p.clip, p.dynamics
    out[L.I_PER_SAMPLE] = p.steps_per_sample or 0
    # the 64-bit key as the int64 with the same bits (the kernel reads it back as uint64)
    out[L.I_NOISE_KEY] = np.array(p.noise_key, dtype=np.uint64).view(np.int64)
    return out


def run(p: CompiledPlan, state0: np.ndarray, n_steps: int, dt: float, record_every: int,
        channels: dict[str, np.ndarray], metrics: dict | None, *, progress: bool | str = False,
        t_final: float | None = None, kernel: str | None = None
        ) -> tuple[np.ndarray, np.ndarray]:
    """Integrate ``n_steps`` RK4 steps of every robot in ``p``.

    Parameters
    ----------
    p : CompiledPlan
    state0 : ndarray, shape (n, 3) or (n, 11)
        Initial state (:meth:`ClosedLoop.initial_state`).
    n_steps : int
    dt : float
        [s].
    record_every : int
        Record samples at steps ``0, k, 2k, ...`` (and the final time when ``k`` divides
        ``n_steps``), as the numpy simulator does.
    channels : dict
        Name (of :data:`KERNEL_CHANNELS`) -> preallocated array (n_rec, n, width), or
        (n_rec, n) of bool for ``saturated``, filled in place; absent names are not recorded.
    metrics : dict or None
        ``{"acc": (n, 12) array, "j_steady": int, "band_fraction": float, "band_floor": float}``
        to accumulate per-robot metrics at every recorded sample.
    progress : bool or "auto"
        A ``tqdm.auto`` bar (:mod:`formation_lib.sim.progress`).
    kernel : {"auto", "scalar", "vector"} or None
        Force a kernel (None: :data:`KERNEL`); see :func:`kernel_choice`.

    Returns
    -------
    state : ndarray, shape (n, 11)
        Final state (first 3 columns only meaningful without dynamics).
    status : ndarray of int64, shape (n, 3)
        ``(code, step, component)``: code 0 ok, 1 non-finite state after ``step``, 2 the
        ``"rigid"`` reference point stopped at ``step``, 3 a wheel speed (component 3 or 4)
        past ``p.wheel_bound`` at ``step``, 4 the position error past ``p.error_bound``.
    """
    if kernel_choice(p, n_steps, dt, kernel) == "vector":
        return vector_run(p)(p, state0, n_steps, dt, record_every, channels, metrics,
                             progress=progress, t_final=t_final)
    n = p.rows.shape[0]
    if p.sampled_or_noisy:
        k = scalar_kernel(p, sampled=True)
        std = np.zeros(n) if p.noise_std is None else np.ascontiguousarray(p.noise_std, float)
        if std.shape != (n,):
            raise ValueError(f"noise_std must have one std per robot ({n},), got {std.shape}")
        kernel_args: tuple = (std,)
    else:
        k, kernel_args = scalar_kernel(p), ()
    state = np.zeros((n, L.N_STATE))
    state[:, :state0.shape[1]] = state0
    heading = p.heading0.copy()
    status = np.zeros((n, 3), dtype=np.int64)
    ch = tuple(kernel_channels(channels, n))
    if metrics is None:
        acc, j_steady, frac, floor = np.zeros((0, L.N_WORK)), 0, 0.0, 0.0
    else:
        acc, j_steady = np.zeros((n, L.N_WORK)), int(metrics["j_steady"])
        frac, floor = float(metrics["band_fraction"]), float(metrics["band_floor"])
    from formation_lib.sim.progress import Progress

    blocks = _robot_blocks(n, n_steps)
    size = _chunk_size(max(b[1] - b[0] for b in blocks))
    if p.steps_per_sample is not None:
        # chunks start at sampling instants, so that no held output crosses a kernel call
        size = -(-size // p.steps_per_sample) * p.steps_per_sample
    floats = kernel_floats(p, dt, frac, floor)
    tables = (p.lo, p.hi, p.var, p.bits, p.F)
    pool = None
    _compile_scalar(k, (kernel_ints(p, blocks[0], 0, 1, n_steps, record_every, j_steady),
                        floats, state, heading, p.rows, p.gains, tables, ch, acc, status,
                        *kernel_args))
    if len(blocks) > 1:
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=min(_threads(), len(blocks)))
    bar = Progress(progress, n_steps, dt, "numba")
    try:
        for i0 in range(0, n_steps, size):
            i1 = min(i0 + size, n_steps)

            def advance(block, i0=i0, i1=i1):
                ints = kernel_ints(p, block, i0, i1, n_steps, record_every, j_steady)
                k(ints, floats, state, heading, p.rows, p.gains, tables, ch, acc, status,
                  *kernel_args)

            if pool is None:
                for block in blocks:
                    advance(block)
            else:
                # blocks are handed out as threads free up, so a core shared with another
                # job slows only its own share; list() re-raises a worker's exception
                list(pool.map(advance, blocks))
            if status[:, 0].any():
                break
            # back in Python between chunks: a pending SIGINT raises KeyboardInterrupt here
            bar.update(i1)
    finally:
        bar.close()
        if pool is not None:
            # on an interrupt, queued blocks are dropped and running ones end their chunk
            pool.shutdown(wait=True, cancel_futures=True)
    if metrics is not None:
        metrics["acc"][:, :L.N_METRICS] = acc[:, :L.N_METRICS]
    return state, status
