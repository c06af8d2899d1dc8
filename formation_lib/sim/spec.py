"""One validated run: the scenario a simulation integrates, checked once, in one place.

:class:`RunSpec` holds everything :func:`formation_lib.sim.simulate.simulate` takes, validated
and normalised when it is built (defaults filled in, the initial poses and wheel speeds
computed), frozen afterwards. Both engines and the notebooks' entry points consume it, so a
parameter is checked in exactly one place; :meth:`RunSpec.replace` re-validates a changed copy.
Its fields are the one declaration of a run's parameters: ``simulate(...)``, the convenient
front door that builds one and runs it, takes its signature from them, and the sweeps' table
(:data:`formation_lib.studies.sweep.PARAMETERS`) its defaults and units.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from formation_lib._array import is_real
from formation_lib.control.kanayama import Kanayama
from formation_lib.control.pid import PidGains
from formation_lib.paper import PAPER, SCENARIO
from formation_lib.robot.kinematics import WHEEL_LIMIT_POLICIES, wheel_speeds
from formation_lib.robot.params import RobotParams
from formation_lib.robot.posture import pose_from_error, posture_error
from formation_lib.sim import arguments as _args
from formation_lib.sim.envelope import Envelope, envelope_bounds, largest_stable_step
from formation_lib.sim.result import TRACE_FIELDS, StepTooLarge

__all__ = ["RunSpec", "ENGINES", "TRACE_FIELDS", "run_spec_signature"]

ENGINES = ("auto", "numpy", "numba")


@dataclass(frozen=True, kw_only=True, eq=False)
class RunSpec:
    """A closed-loop run of ``reference.n_robots`` robots, validated at construction.

    The fields are the arguments of :func:`formation_lib.sim.simulate.simulate` (see there for
    their meaning and units); ``None`` defaults are replaced by the library's defaults
    (Kanayama, Fukao's robot, the exact model, :class:`PidGains`). A bad value raises
    ``ValueError`` naming the field, what was given and what is accepted.

    Derived (read-only) attributes: ``n_steps``, ``names``, ``n_robots``, ``pose0`` (n, 3),
    ``eta0`` (n, 2), ``record_fields`` (None for every signal, ``"metrics"``, or a frozenset of
    signal names), ``steps_per_sample`` (steps per control period, None when continuous),
    ``noise_std`` (n,) [rad/s].

    The numeric fields carry their unit as field metadata (``{"unit": ...}``), read by the
    sweep's parameter table (:data:`formation_lib.studies.sweep.PARAMETERS`).
    """

    reference: object
    controller: Callable | None = None
    robot: RobotParams | None = None
    model: RobotParams | None = None
    pid: PidGains | None = None
    t_final: float = field(default=PAPER.t_final, metadata={"unit": "s"})
    dt: float = field(default=SCENARIO.dt, metadata={"unit": "s"})
    initial_error: object = None
    initial_pose: object = None
    initial_wheel_speeds: str | np.ndarray = "reference"
    wheel_limit: float | None = field(default=PAPER.wheel_limit, metadata={"unit": "rad/s"})
    wheel_limit_policy: str = "scale"
    dynamics: bool = True
    record_every: int = field(default=1, metadata={"unit": "steps"})
    progress: bool | str = False
    engine: str = "auto"
    record: str | Sequence[str] = "all"
    control_period: float | None = field(default=None, metadata={"unit": "s"})
    wheel_speed_noise: float | np.ndarray = field(default=0.0, metadata={"unit": "rad/s"})
    seed: int | np.random.Generator | None = None

    n_steps: int = field(init=False)
    names: tuple[str, ...] = field(init=False)
    pose0: np.ndarray = field(init=False, repr=False)
    eta0: np.ndarray = field(init=False, repr=False)
    record_fields: str | frozenset | None = field(init=False, repr=False)
    steps_per_sample: int | None = field(init=False, repr=False)
    noise_std: np.ndarray = field(init=False, repr=False)
    max_step: float = field(init=False, repr=False)
    envelope: Envelope = field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name in ("t_final", "dt"):
            value = getattr(self, name)
            if not is_real(value) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a finite number > 0 s, got {value!r}")
        # more steps than float64 times can count are refused by name
        _args.check_step_count(self.t_final, self.dt, self.t_final / self.dt)
        n_steps = int(round(self.t_final / self.dt))
        if n_steps < 1 or abs(n_steps * self.dt - self.t_final) > 1e-9 * max(1.0, self.t_final):
            raise ValueError(f"t_final = {self.t_final} s must be a positive whole number of "
                             f"steps dt = {self.dt} s")
        put(self, "n_steps", n_steps)
        every = self.record_every
        if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
            raise ValueError(f"record_every must be an integer >= 1, got {every!r}")
        if self.wheel_limit is None:
            put(self, "wheel_limit", math.inf)
        elif not is_real(self.wheel_limit) or not self.wheel_limit > 0:
            raise ValueError(f"wheel_limit must be > 0 rad/s or None, got {self.wheel_limit!r}")
        if self.wheel_limit_policy not in WHEEL_LIMIT_POLICIES:
            raise ValueError(f"wheel_limit_policy must be one of {WHEEL_LIMIT_POLICIES}, got "
                             f"{self.wheel_limit_policy!r}")
        _args.check_flag("dynamics", self.dynamics)
        _args.check_progress(self.progress)
        if not isinstance(self.engine, str) or self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        put(self, "record_fields", _record_fields(self.record))
        put(self, "steps_per_sample", _check_control_period(self.control_period, self.dt))
        put(self, "robot", _args.default_or("robot", self.robot, RobotParams))
        put(self, "model", self.robot if self.model is None else self.model)
        _args.check_instance("model", self.model, RobotParams)
        put(self, "pid", _args.default_or("pid", self.pid, PidGains))
        put(self, "controller", Kanayama() if self.controller is None else self.controller)
        _args.check_controller(self.controller)

        reference = self.reference
        _args.check_reference(reference)
        n = reference.n_robots
        put(self, "names", tuple(reference.names))
        _args.check_unique_names(self.names)
        ref0 = reference(0.0)
        if self.initial_pose is not None and self.initial_error is not None:
            raise ValueError("give initial_error or initial_pose, not both")
        if self.initial_pose is not None:
            pose0 = _as_robot_array("initial_pose", self.initial_pose, n, 3)
        else:
            e0 = _as_robot_array("initial_error",
                                 0.0 if self.initial_error is None else self.initial_error, n, 3)
            pose0 = pose_from_error(reference_pose=ref0.pose, error=e0)
        start = self.initial_wheel_speeds
        if isinstance(start, str):
            if start == "reference":
                eta0 = wheel_speeds(ref0.v, ref0.w, self.robot)
            elif start == "rest":
                eta0 = np.zeros((n, 2))
            else:
                raise ValueError("initial_wheel_speeds must be 'reference', 'rest' or an (n, 2) "
                                 f"array, got {start!r}")
        else:
            eta0 = _as_robot_array("initial_wheel_speeds", start, n, 2)
        for a in (pose0, eta0):
            a.flags.writeable = False
        put(self, "pose0", pose0)
        put(self, "eta0", eta0)
        put(self, "noise_std", _noise_std(self.wheel_speed_noise, self.seed, n, self.dynamics))
        self._check_envelope(ref0)

    def _check_envelope(self, ref0) -> None:
        """A reference the wheels cannot follow, a step RK4 cannot take, and the
        bounds past which the run is stopped (:mod:`formation_lib.sim.envelope`)."""
        nominal = wheel_speeds(ref0.v, ref0.w, self.model)
        _args.check_nominal_fits(self.reference, self.names, nominal, self.wheel_limit,
                                 self.model)
        step, mode = largest_stable_step(
            pid=self.pid, robot=self.robot, model=self.model, dynamics=self.dynamics,
            sampled=self.steps_per_sample is not None, wheel_limit=self.wheel_limit,
            controller=self.controller, v_r=np.asarray(ref0.v), w_r=np.asarray(ref0.w))
        object.__setattr__(self, "max_step", step)
        if self.dt > step:
            raise StepTooLarge(
                f"dt = {self.dt!r} s is above the largest stable RK4 step {step:.4g} s of "
                f"this closed loop: its fastest mode is {mode}, and RK4 needs |lambda dt| "
                f"inside its stability region (<= 2.785 on the negative real axis); use "
                f"dt <= {step:.3g} s (a tenth of it for accuracy)")
        error0 = posture_error(pose=self.pose0, reference_pose=ref0.pose)
        command0 = nominal
        if math.isinf(self.wheel_limit):
            v_d, w_d = self.controller(0.0, error0, ref0)
            command0 = wheel_speeds(v_d, w_d, self.model)
        object.__setattr__(self, "envelope", envelope_bounds(
            wheel_limit=self.wheel_limit, eta0=self.eta0, nominal=nominal, command0=command0,
            position_error0=np.hypot(error0[:, 0], error0[:, 1]), v_r0=np.asarray(ref0.v),
            robot=self.robot, t_final=self.t_final))

    @property
    def n_robots(self) -> int:
        return len(self.names)

    def replace(self, **changes) -> RunSpec:
        """A copy with some fields changed, validated again."""
        keep = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        keep.update(changes)
        return RunSpec(**keep)


def _as_robot_array(name: str, value, n: int, width: int) -> np.ndarray:
    arr = _args.as_float_array(name, value, f"{width} numbers or an ({n}, {width}) array")
    try:
        arr = np.broadcast_to(arr, (n, width)).copy()
    except ValueError:
        raise ValueError(f"{name} must have shape ({width},) or ({n}, {width}), got {arr.shape}"
                         ) from None
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} must be finite; robot {bad} has {arr[bad].tolist()}")
    return arr


def _check_control_period(control_period, dt: float) -> int | None:
    """Steps per control period, or None for continuous control."""
    if control_period is None:
        return None
    ok = is_real(control_period) and math.isfinite(control_period) and control_period > 0
    per_sample = int(round(control_period / dt)) if ok else 0
    if per_sample < 1 or abs(per_sample * dt - control_period) > 1e-9 * max(1.0, control_period):
        raise ValueError(f"control_period must be None or a whole multiple >= 1 of dt = {dt} s, "
                         f"got {control_period!r}")
    return per_sample


def _noise_std(wheel_speed_noise, seed, n: int, dynamics: bool) -> np.ndarray:
    """Per-robot noise standard deviation (n,) [rad/s], after checking noise and seed."""
    try:
        sigma = None if isinstance(wheel_speed_noise, bool | str) else np.asarray(
            wheel_speed_noise, dtype=float)
    except (TypeError, ValueError):
        sigma = None
    if sigma is None or sigma.shape not in ((), (n,)) or not np.all(sigma >= 0) \
            or not np.all(np.isfinite(sigma)):
        raise ValueError(f"wheel_speed_noise must be a finite std >= 0 rad/s, one number or "
                         f"one per robot ({n},), got {wheel_speed_noise!r}")
    if seed is not None and not isinstance(seed, np.random.Generator) and (
            isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0):
        raise ValueError(f"seed must be None, an integer >= 0 or a numpy Generator, got {seed!r}")
    if np.any(sigma > 0):
        if not dynamics:
            raise ValueError("wheel_speed_noise > 0 needs dynamics=True: the noise is on the "
                             "wheel speeds the dynamic controller measures")
        if seed is None:
            raise ValueError("wheel_speed_noise > 0 needs a seed (an integer >= 0 or a numpy "
                             "Generator), so that the run is reproducible")
    out = np.array(np.broadcast_to(sigma, (n,)), dtype=float)
    out.flags.writeable = False
    return out


def _record_fields(record) -> str | frozenset | None:
    """None for everything, "metrics", or the set of requested trace fields."""
    if isinstance(record, str):
        if record == "all":
            return None
        if record == "metrics":
            return "metrics"
        record = (record,)
    try:
        chosen = frozenset(record)
    except TypeError:
        chosen = None
    if not chosen or not all(isinstance(f, str) and f in TRACE_FIELDS for f in chosen):
        raise ValueError(f"record must be 'all', 'metrics' or a non-empty sequence of "
                         f"{TRACE_FIELDS}, got {record!r}")
    return chosen


def run_spec_signature() -> inspect.Signature:
    """:func:`~formation_lib.sim.simulate.simulate`'s signature, built from the fields.

    ``reference`` and ``controller`` positional-or-keyword, every other field keyword-only,
    each with :class:`RunSpec`'s default and annotation, so the two cannot drift apart.
    """
    params = []
    for f in dataclasses.fields(RunSpec):
        if not f.init:
            continue
        kind = (inspect.Parameter.POSITIONAL_OR_KEYWORD if f.name in ("reference", "controller")
                else inspect.Parameter.KEYWORD_ONLY)
        default = inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default
        params.append(inspect.Parameter(f.name, kind, default=default, annotation=f.type))
    return inspect.Signature(params, return_annotation="SimulationResult | SimulationMetrics")
