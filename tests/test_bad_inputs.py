"""Issue 10 (items 2-5): every bad input is refused by name, every run that leaves the physical
envelope raises, long runs can be interrupted, memory is estimated before it is allocated.

The table ``BAD`` feeds bad arguments through the public API (``formation_lib``'s exports)
and checks the exception type and that the message names the argument (a regular expression
on the message). The tests after it cover what a table row cannot: divergence in both engines
and the sampled loop, valid extremes that must still run, SIGINT in a subprocess, memory.
"""

# ruff: noqa: E501 - the table of bad inputs keeps one case per line, readable as a table
from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc

import numpy as np
import pytest

import formation_lib as fl
from formation_lib import (
    FormationChange,
    FormationReference,
    FormationSpec,
    Kanayama,
    KanayamaGains,
    PidGains,
    RobotParams,
    RunSpec,
    SimulationDiverged,
    StepTooLarge,
    circle,
    formation_run,
    lemniscate,
    line,
    make_controller,
    simulate,
)

SPEC = FormationSpec.from_degrees([(1.0954, 225), (1.0954, 135)])
SPEC3 = FormationSpec.from_degrees([(1.0, 225), (1.0, 135), (2.0, 180)])


def sim(**kw):
    """A short single-robot run (the refusals happen before any step is taken)."""
    kw.setdefault("t_final", 0.01)
    return simulate(kw.pop("reference", circle()), kw.pop("controller", None), **kw)


def spec(**kw):
    kw.setdefault("t_final", 0.01)
    return RunSpec(reference=kw.pop("reference", circle()), **kw)


# (id, call, exception type, regular expression the message must match: it names the argument)
BAD = [
    # --- simulate / RunSpec: objects of the wrong kind -------------------------------------
    ("controller-str", lambda: simulate(circle(), "pdc"), TypeError, r"controller.*make_controller\('pdc'\)"),
    ("controller-int", lambda: sim(controller=3), TypeError, r"controller must be a callable.*int 3"),
    ("controller-dict", lambda: sim(controller={"kx": 1}), TypeError, r"controller.*dict"),
    ("robot-dict", lambda: sim(robot={"R": 0.1}), TypeError, r"robot must be a RobotParams.*RobotParams\(R=0\.1\)"),
    ("robot-str", lambda: sim(robot="fukao"), TypeError, r"robot must be a RobotParams.*'fukao'"),
    ("model-dict", lambda: sim(model={"R": 0.1}), TypeError, r"model must be a RobotParams"),
    ("pid-dict", lambda: sim(pid={"kp": 1.0}), TypeError, r"pid must be a PidGains.*PidGains\(kp=1\.0\)"),
    ("pid-tuple", lambda: sim(pid=(42, 420)), TypeError, r"pid must be a PidGains.*tuple"),
    ("reference-str", lambda: simulate("circle"), TypeError, r"reference must be a reference.*'circle'"),
    ("reference-none", lambda: simulate(None), TypeError, r"reference must be a reference.*None"),
    ("reference-array", lambda: simulate(np.zeros(3)), TypeError, r"reference must be"),
    ("dynamics-str", lambda: sim(dynamics="yes"), TypeError, r"dynamics must be True or False.*'yes'"),
    ("dynamics-int", lambda: sim(dynamics=1), TypeError, r"dynamics must be True or False"),
    # --- times and steps --------------------------------------------------------------------
    ("t_final-str", lambda: sim(t_final="5"), ValueError, r"t_final must be a finite number.*'5'"),
    ("t_final-neg", lambda: sim(t_final=-1.0), ValueError, r"t_final must be.*-1"),
    ("t_final-nan", lambda: sim(t_final=math.nan), ValueError, r"t_final must be.*nan"),
    ("t_final-inf", lambda: sim(t_final=math.inf), ValueError, r"t_final must be.*inf"),
    ("t_final-none", lambda: sim(t_final=None), ValueError, r"t_final must be.*None"),
    ("t_final-not-whole", lambda: sim(t_final=1.0005), ValueError, r"t_final = 1\.0005.*whole number of steps"),
    ("dt-zero", lambda: sim(dt=0.0), ValueError, r"dt must be a finite number > 0"),
    ("dt-neg", lambda: sim(dt=-1e-3), ValueError, r"dt must be"),
    ("dt-str", lambda: sim(dt="1e-3"), ValueError, r"dt must be.*'1e-3'"),
    ("dt-1e-300", lambda: sim(dt=1e-300), ValueError, r"dt = 1e-300 s gives .* steps .*t_final.*2\^53"),
    ("dt-0.5-dynamics", lambda: sim(dt=0.5, t_final=60.0), StepTooLarge, r"dt = 0\.5 s is above the largest stable RK4 step 0\.02\d+ s.*PID wheel loop"),
    ("dt-0.5-kanayama-unlimited", lambda: sim(dt=0.5, t_final=60.0, dynamics=False, wheel_limit=None, controller=Kanayama(np.array([20.0, 1.0, 1.0]))), StepTooLarge, r"dt = 0\.5 s.*largest stable.*Kanayama loop"),
    ("pid-kp-1e9", lambda: sim(pid=PidGains(kp=1e9)), StepTooLarge, r"dt = 0\.001 s is above the largest stable RK4 step 2\.\d+e-09 s"),
    ("pid-heavy-model", lambda: sim(dt=0.02, t_final=1.0, model=RobotParams(m_c=90.0, I_c=47.0)), StepTooLarge, r"dt = 0\.02 s is above the largest stable"),
    # --- initial conditions ------------------------------------------------------------------
    ("initial_error-str", lambda: sim(initial_error="0, -0.5, 0"), TypeError, r"initial_error must be 3 numbers.*str"),
    ("initial_error-ragged", lambda: sim(initial_error=[0.0, [1.0, 2.0], 0.0]), ValueError, r"initial_error must be .*not ragged"),
    ("initial_error-short", lambda: sim(initial_error=[0.0, -0.5]), ValueError, r"initial_error must have shape \(3,\) or \(1, 3\), got \(2,\)"),
    ("initial_error-nan", lambda: sim(initial_error=[0.0, math.nan, 0.0]), ValueError, r"initial_error must be finite"),
    ("initial_error-two-rows", lambda: sim(initial_error=np.zeros((2, 3))), ValueError, r"initial_error must have shape"),
    ("initial_error-dict", lambda: sim(initial_error={"e_y": -0.5}), TypeError, r"initial_error must be.*dict"),
    ("initial_error-strings", lambda: sim(initial_error=["0", "a", "0"]), ValueError, r"initial_error must be"),
    ("initial_pose-str", lambda: sim(initial_pose="origin"), TypeError, r"initial_pose must be.*'origin'"),
    ("initial_pose-and-error", lambda: sim(initial_pose=(0, 0, 0), initial_error=(0, 0, 0)), ValueError, r"initial_error or initial_pose"),
    ("initial_wheel_speeds-str", lambda: sim(initial_wheel_speeds="moving"), ValueError, r"initial_wheel_speeds must be 'reference', 'rest'.*'moving'"),
    ("initial_wheel_speeds-shape", lambda: sim(initial_wheel_speeds=[1.0, 2.0, 3.0]), ValueError, r"initial_wheel_speeds must have shape \(2,\)"),
    ("initial_wheel_speeds-ragged", lambda: sim(initial_wheel_speeds=[[1.0], [1.0, 2.0]]), ValueError, r"initial_wheel_speeds must be"),
    # --- options -------------------------------------------------------------------------------
    ("wheel_limit-zero", lambda: sim(wheel_limit=0.0), ValueError, r"wheel_limit must be > 0"),
    ("wheel_limit-neg", lambda: sim(wheel_limit=-15.0), ValueError, r"wheel_limit must be > 0.*-15"),
    ("wheel_limit-str", lambda: sim(wheel_limit="15"), ValueError, r"wheel_limit must be.*'15'"),
    ("wheel_limit-nan", lambda: sim(wheel_limit=math.nan), ValueError, r"wheel_limit must be"),
    ("record_every-zero", lambda: sim(record_every=0), ValueError, r"record_every must be an integer >= 1"),
    ("record_every-float", lambda: sim(record_every=1.5), ValueError, r"record_every must be an integer.*1\.5"),
    ("record_every-str", lambda: sim(record_every="10"), ValueError, r"record_every must be.*'10'"),
    ("record_every-bool", lambda: sim(record_every=True), ValueError, r"record_every must be"),
    ("progress-str", lambda: sim(progress="yes"), ValueError, r"progress must be True, False or 'auto'.*'yes'"),
    ("engine-unknown", lambda: sim(engine="fast"), ValueError, r"engine must be one of.*'fast'"),
    ("engine-list", lambda: sim(engine=["numba"]), ValueError, r"engine must be one of"),
    ("engine-numba-sampled-custom", lambda: sim(engine="numba", control_period=0.01, controller=lambda t, e, r: (r.v, r.w)), ValueError, r"engine='numba' cannot run this case"),
    ("engine-numba-custom", lambda: sim(engine="numba", controller=lambda t, e, r: (r.v, r.w)), ValueError, r"engine='numba' cannot run this case"),
    ("record-unknown", lambda: sim(record="everything"), ValueError, r"record must be 'all', 'metrics'.*'everything'"),
    ("record-bad-field", lambda: sim(record=["pose", "velocity"]), ValueError, r"record must be.*velocity"),
    ("record-empty", lambda: sim(record=[]), ValueError, r"record must be"),
    ("record-int", lambda: sim(record=5), ValueError, r"record must be.*5"),
    ("control_period-zero", lambda: sim(control_period=0.0), ValueError, r"control_period must be None or a whole multiple"),
    ("control_period-not-multiple", lambda: sim(control_period=1.5e-3), ValueError, r"control_period must be .*multiple >= 1 of dt"),
    ("control_period-str", lambda: sim(control_period="0.01"), ValueError, r"control_period must be.*'0\.01'"),
    ("noise-neg", lambda: sim(wheel_speed_noise=-1.0, seed=1), ValueError, r"wheel_speed_noise must be a finite std >= 0"),
    ("noise-str", lambda: sim(wheel_speed_noise="low", seed=1), ValueError, r"wheel_speed_noise must be.*'low'"),
    ("noise-shape", lambda: sim(wheel_speed_noise=[0.1, 0.2], seed=1), ValueError, r"wheel_speed_noise must be.*one per robot \(1,\)"),
    ("noise-no-seed", lambda: sim(wheel_speed_noise=0.1), ValueError, r"wheel_speed_noise > 0 needs a seed"),
    ("noise-no-dynamics", lambda: sim(wheel_speed_noise=0.1, seed=1, dynamics=False), ValueError, r"wheel_speed_noise > 0 needs dynamics=True"),
    ("seed-str", lambda: sim(seed="abc"), ValueError, r"seed must be None, an integer >= 0 or a numpy Generator.*'abc'"),
    ("seed-neg", lambda: sim(seed=-1), ValueError, r"seed must be.*-1"),
    ("seed-float", lambda: sim(seed=1.5), ValueError, r"seed must be.*1\.5"),
    # --- the scenario as a whole --------------------------------------------------------------
    ("names-duplicate", lambda: sim(reference=circle(radius=[2.0, 3.0], names=["a", "a"])), ValueError, r"reference names must be distinct.*'a'"),
    ("names-duplicate-stack", lambda: sim(reference=fl.reference.curves.StackedReference(circle(names=["x"]), line(names=["y"]), names=["x", "x"])), ValueError, r"names must be 2 distinct strings"),
    ("circle-too-tight", lambda: sim(reference=circle(radius=0.1, speed=0.5)), ValueError, r"wheel speeds up to 28\.3\d* rad/s.*wheel_limit = 15.*radius >= 0\.2\d* m at speed = 0\.5"),
    ("circle-too-fast", lambda: sim(reference=circle(radius=2.0, speed=3.0)), ValueError, r"wheel_limit = 15.*speed <= 1\.63\d* m/s"),
    ("circle-no-radius-fits", lambda: sim(reference=circle(radius=2.0, speed=3.0), wheel_limit=10.0), ValueError, r"no radius fits speed = 3"),
    ("formation-follower-too-fast", lambda: sim(reference=FormationReference(circle(radius=2.0, speed=1.5), SPEC)), ValueError, r"robot 'F2' needs wheel speeds up to 18\.\d* rad/s.*above wheel_limit"),
    ("kanayama-rows-mismatch", lambda: sim(reference=circle(radius=[2.0, 3.0, 4.0]), controller=Kanayama(np.ones((2, 3)))), ValueError, r"Kanayama holds 2 rows of gains for 3 robots"),
    # --- memory (estimated before allocating) -------------------------------------------------
    ("memory-all-1e7s", lambda: sim(t_final=1e7, record="all"), ValueError, r"record='all' with t_final = 1e\+07 s.*record_every = 1.*about [\d.]+ TiB.*record_every >= \d+"),
    ("memory-pose-1e9s", lambda: sim(t_final=1e9, record=("pose",), record_every=10), ValueError, r"record=\('pose',\) with t_final = 1e\+09 s.*record_every = 10.*about"),
    ("memory-numpy-1e7s", lambda: sim(t_final=1e7, engine="numpy"), ValueError, r"t_final = 1e\+07 s.*record_every = 1.*available"),
    # --- controllers and gains ---------------------------------------------------------------
    ("make_controller-unknown", lambda: make_controller("pdcc"), ValueError, r"unknown controller 'pdcc'; accepted names"),
    ("make_controller-option", lambda: make_controller("kanayama", kz=1.0), ValueError, r"unknown option.*kz"),
    ("PidGains-kp-str", lambda: PidGains(kp="1"), ValueError, r"PidGains\.kp must be a finite number.*'1'"),
    ("PidGains-kp-neg", lambda: PidGains(kp=-1.0), ValueError, r"PidGains\.kp must be a finite number >= 0"),
    ("PidGains-filter-zero", lambda: PidGains(derivative_filter=0.0), ValueError, r"PidGains\.derivative_filter must be a finite number > 0"),
    ("RobotParams-R-zero", lambda: RobotParams(R=0.0), ValueError, r"RobotParams\.R must be a finite number > 0"),
    ("RobotParams-R-str", lambda: RobotParams(R="0.15"), ValueError, r"RobotParams\.R must be a finite number.*'0\.15'"),
    ("RobotParams-m_c-neg", lambda: RobotParams(m_c=-1.0), ValueError, r"RobotParams\.m_c must be a finite number >= 0"),
    ("RobotParams-L-nan", lambda: RobotParams(L=math.nan), ValueError, r"RobotParams\.L must be a finite"),
    ("KanayamaGains-kx-zero", lambda: KanayamaGains(kx=0.0), ValueError, r"KanayamaGains\.kx must be a finite number > 0"),
    ("KanayamaGains-kx-str", lambda: KanayamaGains(kx="1"), ValueError, r"KanayamaGains\.kx must be a finite number"),
    ("Kanayama-shape", lambda: Kanayama([1.0, 2.0]), ValueError, r"Kanayama gains must be .*shape \(3,\) or \(n, 3\).*\(2,\)"),
    ("Kanayama-ragged", lambda: Kanayama([[1.0, 2.0, 3.0], [1.0, 2.0]]), ValueError, r"Kanayama gains must be"),
    ("Kanayama-str", lambda: Kanayama("high"), TypeError, r"Kanayama gains must be.*'high'"),
    ("Kanayama-neg", lambda: Kanayama([1.0, -1.0, 1.0]), ValueError, r"Kanayama gains must be finite and > 0; row 0 has k_y"),
    # --- references ----------------------------------------------------------------------------
    ("circle-mismatched-arrays", lambda: circle(radius=[1.0, 2.0], speed=[1.0, 2.0, 3.0]), ValueError, r"per-robot parameters must have .*radius has 2 values, speed has 3 values"),
    ("circle-radius-zero", lambda: circle(radius=0.0), ValueError, r"radius must be finite and > 0"),
    ("circle-radius-str", lambda: circle(radius="2"), TypeError, r"radius must be.*'2'"),
    ("circle-radius-ragged", lambda: circle(radius=[1.0, [2.0]]), ValueError, r"radius must be"),
    ("circle-speed-neg", lambda: circle(speed=-1.0), ValueError, r"speed must be finite and > 0"),
    ("circle-centre-short", lambda: circle(centre=(0.0,)), ValueError, r"centre must end in shape \(2,\)"),
    ("circle-centre-str", lambda: circle(centre="origin"), TypeError, r"centre must be.*'origin'"),
    ("circle-phase-str", lambda: circle(phase="top"), TypeError, r"phase must be.*'top'"),
    ("circle-names-count", lambda: circle(radius=[1.0, 2.0], names=["a"]), ValueError, r"names has 1 entries for 2 robots"),
    ("line-speed-zero", lambda: line(speed=0.0), ValueError, r"speed must be finite and > 0"),
    ("line-start-3d", lambda: line(start=(0.0, 0.0, 0.0)), ValueError, r"start must end in shape \(2,\)"),
    ("line-heading-str", lambda: line(heading="north"), TypeError, r"heading must be.*'north'"),
    ("line-mismatched-arrays", lambda: line(speed=[0.5, 1.0], heading=[0.0, 1.0, 2.0]), ValueError, r"speed has 2 values, heading has 3 values"),
    ("lemniscate-size-zero", lambda: lemniscate(size=0.0), ValueError, r"size must be"),
    ("lemniscate-period-str", lambda: lemniscate(period="60"), TypeError, r"period must be.*'60'"),
    # --- formations ---------------------------------------------------------------------------
    ("FormationSpec-str", lambda: FormationSpec(slots="abc"), ValueError, r"FormationSpec"),
    ("FormationSpec-empty", lambda: FormationSpec(slots=()), ValueError, r"FormationSpec\.slots must hold at least one"),
    ("FormationSpec-short-slot", lambda: FormationSpec(slots=((1.0,),)), ValueError, r"a slot is \(l \[m\], phi \[rad\]\)"),
    ("FormationSpec-neg-l", lambda: FormationSpec(slots=((-1.0, 0.0),)), ValueError, r"separation l must be finite"),
    ("FormationSpec-str-l", lambda: FormationSpec(slots=(("a", 0.0),)), ValueError, r"l and phi must be numbers"),
    ("FormationSpec-degrees-str", lambda: FormationSpec.from_degrees([(1.0, "x")]), ValueError, r"from_degrees: slots must be"),
    ("FormationChange-t_start-str", lambda: FormationChange(SPEC, SPEC, t_start="5", duration=1.0), ValueError, r"FormationChange\.t_start must be a finite number >= 0 \[s\].*'5'"),
    ("FormationChange-t_start-neg", lambda: FormationChange(SPEC, SPEC, t_start=-1.0, duration=1.0), ValueError, r"FormationChange\.t_start"),
    ("FormationChange-duration-zero", lambda: FormationChange(SPEC, SPEC, t_start=1.0, duration=0.0), ValueError, r"FormationChange\.duration must be"),
    ("FormationChange-duration-str", lambda: FormationChange(SPEC, SPEC, t_start=1.0, duration="2"), ValueError, r"FormationChange\.duration must be.*'2'"),
    ("FormationChange-mismatch", lambda: FormationChange(SPEC, SPEC3, t_start=1.0, duration=1.0), ValueError, r"start has 2 followers"),
    ("FormationChange-not-spec", lambda: FormationChange("wedge", SPEC, t_start=1.0, duration=1.0), ValueError, r"start and end must be FormationSpec"),
    ("FormationReference-leader-batch", lambda: FormationReference(circle(radius=[2.0, 3.0]), SPEC), ValueError, r"leader_reference must be a single-robot"),
    ("FormationReference-spec-str", lambda: FormationReference(circle(), "wedge"), ValueError, r"spec must be a FormationSpec or FormationChange"),
    ("FormationReference-reading", lambda: FormationReference(circle(), SPEC, reading="exact"), ValueError, r"reading must be one of"),
    ("FormationReference-d-neg", lambda: FormationReference(circle(), SPEC, d=-1.0), ValueError, r"d must be a finite number >= 0"),
    ("FormationReference-heading", lambda: FormationReference(circle(), SPEC, initial_heading="north"), ValueError, r"initial_heading must be 'steady', 'leader'"),
    ("formation_run-unknown-robot", lambda: formation_run(leader=circle(), spec=SPEC, controller="kanayama", t_final=0.01, initial_error={"robot7": (0, 0, 0)}), ValueError, r"initial_error names robot 'robot7'"),
    ("formation_run-bad-error", lambda: formation_run(leader=circle(), spec=SPEC, controller="kanayama", t_final=0.01, initial_error=[0.0, 1.0]), ValueError, r"initial_error must be"),
    # --- user laws and curves (formation_lib.custom_law / custom_curve) -------------------------
    ("custom_law-not-a-function", lambda: fl.custom_law(3.0), TypeError, r"func of custom_law must be a Python function .*got 3.0"),
    ("custom_curve-params-3d", lambda: fl.custom_curve(lambda t, p: (0.0,) * 8, np.ones((1, 2, 3))), ValueError, r"params of custom_curve must be a 1-D float array .*got shape \(1, 2, 3\)"),
    # --- results ------------------------------------------------------------------------------
    ("result-unknown-robot", lambda: sim(t_final=0.002).robot("nobody"), KeyError, r"no robot named 'nobody'"),
    ("RunSpec-t_final-negative", lambda: spec(t_final=-1.0), ValueError, r"t_final must be a finite number > 0 s, got -1.0"),
    ("RunSpec-dt-zero", lambda: spec(t_final=1.0, dt=0.0), ValueError, r"dt must be a finite number > 0 s, got 0.0"),
    ("tracking_metrics-steady-fraction", lambda: fl.tracking_metrics(sim(t_final=0.002), steady_fraction=2.0), ValueError, r"steady_fraction must be in \(0, 1\], got 2.0"),
    ("tracking_metrics-band-floor", lambda: fl.tracking_metrics(sim(t_final=0.002), band_floor=-1.0), ValueError, r"band_floor must be >= 0 m, got -1.0"),
    ("formation_metrics-single-robot", lambda: fl.formation_metrics(sim(t_final=0.002)), ValueError, r"formation_metrics needs the result of a formation \(2 or more robots\), got 1 robot \('robot0',\); use tracking_metrics"),
    ("formation_metrics-not-a-result", lambda: fl.formation_metrics({"robot0": {}}), ValueError, r"formation_metrics needs .*got dict"),
    ("run-not-a-spec", lambda: fl.run({"reference": circle()}), TypeError, r"spec must be a RunSpec .*got dict \{'reference'"),
    ("run-a-result", lambda: fl.run(sim(t_final=0.002)), TypeError, r"spec must be a RunSpec .*got SimulationResult"),
    ("ParametricCurve-not-callable", lambda: fl.ParametricCurve(np.zeros((4, 2, 1))), TypeError, r"ParametricCurve: path must be a callable path\(t\).*got ndarray"),
    ("ParametricCurve-str", lambda: fl.ParametricCurve("circle"), TypeError, r"path must be a callable.*got str 'circle'"),
]


@pytest.mark.parametrize("call, kind, pattern", [row[1:] for row in BAD],
                         ids=[row[0] for row in BAD])
def test_bad_input_is_refused_by_name(call, kind, pattern):
    with pytest.raises(kind) as err:
        call()
    assert err.type is kind  # not a subclass picked up by accident (e.g. an internal error)
    assert re.search(pattern, str(err.value)), f"message does not name the argument: {err.value}"


def test_threads_environment_variable_is_named(monkeypatch):
    monkeypatch.setenv("FORMATION_LIB_THREADS", "abc")
    with pytest.raises(ValueError, match=r"FORMATION_LIB_THREADS must be a whole number.*'abc'"):
        simulate(circle(), t_final=0.01, engine="numba")


def _names_called(code) -> set[str]:
    """Global names a row's lambda (and any function nested in it) refers to."""
    out = set(code.co_names)
    for const in code.co_consts:
        if hasattr(const, "co_names"):
            out |= _names_called(const)
    return out


# exports that are not user input (exceptions, results, constants)
NOT_IN_THE_TABLE = {
    "SimulationDiverged": "an exception", "StepTooLarge": "an exception",
    "SimulationMetrics": "a result type", "SimulationResult": "a result type",
    "PAPER": "a constant (the paper's numbers), takes no input",
    "SCENARIO": "a constant (this project's scenario choices), takes no input",
}


def test_table_reaches_every_public_entry_point():
    # every export of formation_lib that takes user input is called with a bad input by some
    # row (through the helpers sim -> simulate and spec -> RunSpec): removing an entry point's
    # rows, or exporting a new one without any, fails here
    helpers = {"sim": "simulate", "spec": "RunSpec"}
    reached = set()
    for _, call, _, _ in BAD:
        names = _names_called(call.__code__)
        reached |= names | {helpers[n] for n in names & set(helpers)}
    missing = sorted(set(fl.__all__) - reached - set(NOT_IN_THE_TABLE))
    assert not missing, f"no bad-input row for {missing}"
    assert len({row[0] for row in BAD}) == len(BAD), "row ids repeat"


# --- item 2: the physical envelope --------------------------------------------------------


def _no_step_check(monkeypatch):
    """Bypass the largest-stable-step check, to see what the envelope does on its own."""
    monkeypatch.setattr("formation_lib.sim.spec.largest_stable_step",
                        lambda **kw: (math.inf, ""))


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_step_bound_is_where_rk4_turns_unstable(engine, monkeypatch):
    # the bound is the stability limit of the wheel loop's fastest mode (-107.7 1/s with the
    # default gains, 25.85 ms): 3 % below it the run is an ordinary one, 4 % above it (checked
    # bypassed) the wheel error grows by |R(-2.99)| = 1.16 a step and the envelope stops it
    step = RunSpec(reference=circle(), t_final=1.0).max_step
    assert 0.0258 < step < 0.0259
    res = simulate(circle(), t_final=25.0, dt=0.025, initial_error=(0.0, -0.5, 0.0),
                   engine=engine, record="metrics")
    assert res["max_wheel_speed_rad_s"][0] < 15.0 * 1.135  # the limit and the PID overshoot
    _no_step_check(monkeypatch)
    with pytest.raises(SimulationDiverged, match=r"physical envelope at t = .*robot 'robot0', "
                       r"quantity phi_dot_[RL] = .*past the bound 1500 rad/s"):
        simulate(circle(), t_final=26.9, dt=0.0269, initial_error=(0.0, -0.5, 0.0),
                 engine=engine, record="metrics")


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_divergence_stops_before_overflow_in_both_engines(engine, monkeypatch):
    # dt = 0.5 with dynamics returned 1e97 m errors; now: refused before running, and with
    # the refusal bypassed, stopped at the first step past 100 x the wheel limit
    with pytest.raises(ValueError, match=r"dt = 0\.5 s is above the largest stable RK4 step"):
        simulate(circle(), t_final=60.0, dt=0.5, engine=engine)
    _no_step_check(monkeypatch)
    with pytest.raises(SimulationDiverged) as err:
        simulate(circle(), t_final=60.0, dt=0.5, initial_error=(0.0, -0.5, 0.0), engine=engine)
    msg = str(err.value)
    assert re.search(r"t = [\d.]+ s: robot 'robot0', quantity phi_dot_[RL] = -?[\d.e+]+ rad/s",
                     msg), msg
    value = float(re.search(r"= (-?[\d.e+]+) rad/s", msg).group(1))
    assert 1500.0 < abs(value) < 1e30  # past the bound, nowhere near overflow


def test_engines_report_the_same_divergence(monkeypatch):
    _no_step_check(monkeypatch)
    msgs = []
    for engine in ("numpy", "numba"):
        with pytest.raises(SimulationDiverged) as err:
            simulate(circle(), t_final=60.0, dt=0.5, initial_error=(0.0, -0.5, 0.0),
                     engine=engine)
        msgs.append(str(err.value))
    # same time, robot, quantity; the value to the 4 digits printed (round-off apart)
    assert msgs[0] == msgs[1]


def test_noise_of_1e6_is_stopped_by_the_envelope():
    with pytest.raises(SimulationDiverged, match=r"t = 0\.001 s: robot 'robot0', quantity "
                       r"phi_dot_[RL] = .*past the bound 1500 rad/s"):
        simulate(circle(), t_final=5.0, wheel_speed_noise=1e6, seed=1)


def test_sampled_loop_divergence_is_stopped_by_the_envelope():
    # the robustness study's finding: the lightest (-30 %) plant under a nominal model is
    # unstable at a 50 ms zero-order hold; the sampled loop stops it with the envelope
    light = RobotParams(m_c=21.0, m_w=0.7, I_c=15.625 * 0.7, I_w=0.0035, I_m=0.00175)
    with pytest.raises(SimulationDiverged, match=r"physical envelope at t = .*robot 'robot0'"):
        simulate(circle(), t_final=30.0, robot=light, model=RobotParams(),
                 control_period=0.05, initial_error=(0.0, -0.5, 0.0), record="metrics")


def test_position_envelope_without_wheel_states():
    # dynamics off, no limit, a law that runs away: only the position error can stop it
    def runaway(t, e, ref):
        return ref.v + 1e3 * (1.0 + t) ** 4, ref.w

    with pytest.raises(SimulationDiverged, match=r"robot 'robot0', quantity position error = "
                       r".* past the bound"):
        # t_final = 10 s, not 60: the bound is 100 x the distance travelled in t_final, so the
        # runaway meets it at 4.7 s instead of 7.1 s of the numpy loop's steps (measured)
        simulate(circle(), runaway, t_final=10.0, dynamics=False, wheel_limit=None,
                 record="metrics")


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_valid_extremes_still_run(engine):
    e0 = (0.0, -0.5, 0.0)
    # huge Kanayama gains that saturate: the references chatter inside the limit, no blow-up
    # numpy: 1-s runs (2 s before, 10 s on numba): the python loop is slow, every property
    # below holds at every instant, and the three maxima checked (wheel speed 16.39 rad/s here,
    # position error 1e6 m, wheel speed 1.011e-6 rad/s) are the same over 1 s as over 2 s
    long = 10.0 if engine == "numba" else 1.0
    huge = simulate(circle(), Kanayama(np.array([1e6, 1e6, 1e6])), t_final=min(long, 2.0),
                    initial_error=e0, engine=engine, record="metrics")
    assert np.isfinite(huge["max_position_error_m"][0])
    assert huge["max_wheel_speed_rad_s"][0] < 15.0 * 1.135 + 1.0  # limit, overshoot, chatter
    # a 1e6 m initial error: the robot drives towards its reference at the wheel limit
    far = simulate(circle(), t_final=long, initial_error=(1e6, 0.0, 0.0), engine=engine,
                   record="metrics")
    assert far["initial_position_error_m"][0] == 1e6
    assert far["max_position_error_m"][0] <= 1e6 + 1.0  # never farther than it started
    # a wheel limit of 1e-6 rad/s on a circle slow enough for it (speed <= R W / (1 + L/rho))
    slow = circle(radius=2.0, speed=1e-7)
    tiny = simulate(slow, t_final=min(long, 5.0), wheel_limit=1e-6, initial_error=e0, engine=engine,
                    record="metrics")
    assert tiny["max_wheel_speed_rad_s"][0] <= 1e-6 * 1.135  # the limit and the overshoot
    # the largest speed the refusal names is accepted
    with pytest.raises(ValueError, match=r"speed <= ([\d.e-]+) m/s") as err:
        simulate(circle(radius=2.0, speed=3.0), t_final=0.01)
    fits = float(re.search(r"speed <= ([\d.e-]+) m/s", str(err.value)).group(1))
    simulate(circle(radius=2.0, speed=fits * (1 - 1e-3)), t_final=0.01, engine=engine)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_envelope_stops_a_run_at_the_first_step_past_its_bound(engine, monkeypatch):
    # the diverging loop of test_position_envelope_in_both_engines (k_x = 1e4 1/s at 1 ms, the
    # error x291 a step): its trace without any bound, then the same run with its bound; it
    # must stop at the first step whose error is past the bound, with that step's error
    from formation_lib.sim import envelope

    law = Kanayama(np.array([1e4, 1.0, 1.0]))
    kw = dict(dynamics=False, wheel_limit=None, initial_error=(0.1, 0.0, 0.0), engine=engine)
    _no_step_check(monkeypatch)
    bound = RunSpec(reference=circle(), controller=law, t_final=5.0, dynamics=False,
                    wheel_limit=None, initial_error=(0.1, 0.0, 0.0)).envelope.position_error
    with monkeypatch.context() as m:
        m.setattr("formation_lib.sim.spec.envelope_bounds",
                  lambda **kw: envelope.Envelope(math.inf, math.inf, 1.0))
        # 8 steps: past any bound of a 5 s run (0.1 x 291^8 = 5e18 m), short of overflowing
        free = simulate(circle(), law, t_final=0.008, **kw).position_error[:, 0]
    first = int(np.argmax(free > bound))
    assert free[first] > bound >= free[first - 1] and first >= 2  # crosses between samples
    with pytest.raises(SimulationDiverged) as err:
        simulate(circle(), law, t_final=5.0, **kw)
    got = re.search(r"at t = ([\d.e-]+) s: .*position error = ([\d.e+]+) m, past the bound "
                    r"([\d.e+]+) m", str(err.value))
    assert got, str(err.value)
    assert float(got.group(1)) == pytest.approx(first * 1e-3)  # that step, not a later one
    assert float(got.group(2)) == pytest.approx(free[first], rel=1e-3)  # 4 digits printed
    assert float(got.group(3)) == pytest.approx(bound, rel=1e-3)


def test_envelope_bound_grows_with_the_initial_wheel_speeds():
    started_fast = RunSpec(reference=circle(), t_final=1.0,
                           initial_wheel_speeds=np.array([[40.0, 30.0]]))
    calm = RunSpec(reference=circle(), t_final=1.0)
    # a run started at 40 rad/s may reach 40 rad/s: its bound is not the 15 rad/s limit's
    assert started_fast.envelope.wheel_speed == 40.0 / 15.0 * calm.envelope.wheel_speed


# --- item 3: interrupt and progress ---------------------------------------------------------

_LONG_RUN = textwrap.dedent("""
    import sys, time
    from formation_lib import circle, simulate
    from formation_lib.sim import engine, progress

    class FirstChunk(progress.Progress):
        # the engine reports here between chunks: "running" once the kernel's chunk loop is
        # entered, so the signal cannot land in a set-up phase (warm-up, plan, first call)
        said = False

        def update(self, i):
            if not FirstChunk.said:
                FirstChunk.said = True
                print("running", flush=True)
            super().update(i)

    progress.Progress = FirstChunk  # the engine imports it at each run
    engine.warm_up()
    try:
        simulate(circle(), t_final=1e6, record="metrics", engine="numba")  # ~1e9 steps, minutes
    except KeyboardInterrupt:
        print("interrupted", time.time(), flush=True)  # the instant control is back in Python
        raise
    print("finished", flush=True)
""")


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a child process and select()")
def test_sigint_stops_a_compiled_run_within_a_second_or_two():
    import select

    proc = subprocess.Popen([sys.executable, "-c", _LONG_RUN], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        # 120 s: import and warm-up take ~1.5 s idle; a child that never enters the chunk
        # loop fails here instead of running its 1e6 s
        assert select.select([proc.stdout], [], [], 120.0)[0], "no first chunk in 120 s"
        line = proc.stdout.readline()
        assert line.strip() == "running", proc.stderr.read()
        time.sleep(0.2)  # some chunks later: the signal lands inside the loop, not at its start
        assert proc.poll() is None
        sent = time.time()
        proc.send_signal(signal.SIGINT)
        # the process's exit is not what is timed: the interpreter's teardown after the
        # interrupt is ~0.3 s of one core idle (1.2 M objects, numba and scipy loaded; strace
        # shows no system calls in it) and 0.7-2.3 s with 3 busy loops added at load ~5, where
        # the interrupt itself reached Python 14-110 ms after the signal (measured); 60 s only
        # bounds a hung child
        out, err = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode != 0
    assert "KeyboardInterrupt" in err
    stamp = out.split()
    assert stamp[:1] == ["interrupted"], (out, err)
    # 2 s: one chunk is 25 ms of one core idle, 250 ms under heavy load (engine._CHUNK_WORK);
    # the rest is margin for the child's scheduling on a machine shared by many jobs
    assert float(stamp[1]) - sent < 2.0


def test_chunked_compiled_run_is_bit_identical(monkeypatch):
    from formation_lib.sim import engine

    ref = FormationReference(circle(), SPEC)
    one = simulate(ref, make_controller("kanayama"), t_final=3.0, initial_error=(0, -0.5, 0.2),
                   engine="numba", record_every=7)
    monkeypatch.setattr(engine, "_CHUNK_WORK", 97)  # odd chunks, not aligned with samples
    many = simulate(ref, make_controller("kanayama"), t_final=3.0,
                    initial_error=(0, -0.5, 0.2), engine="numba", record_every=7)
    for f in ("pose", "posture_error", "wheel_speed", "torque", "saturated"):
        np.testing.assert_array_equal(getattr(one, f), getattr(many, f))


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_progress_true_shows_a_tqdm_bar(engine, capsys):
    simulate(circle(), t_final=0.5, progress=True, engine=engine, record="metrics")
    err = capsys.readouterr().err
    assert "simulate (" in err and "100%" in err and "0.5/0.5 s simulated" in err


def test_progress_auto_is_quiet_in_tests(capsys):
    simulate(circle(), t_final=0.5, progress="auto", record="metrics")
    assert capsys.readouterr().err == ""


# --- item 4: memory -------------------------------------------------------------------------


def _peak_bytes(t_final: float, **kw) -> int:
    simulate(circle(), t_final=0.01, record="metrics", **kw)  # warm: imports, kernel, caches
    tracemalloc.start()
    try:
        simulate(circle(), t_final=t_final, record="metrics", **kw)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("engine, short, long", [("numba", 20.0, 200.0),
                                                 ("numpy", 0.5, 2.0)])
def test_metrics_memory_does_not_grow_with_the_run(engine, short, long):
    kw = dict(engine=engine, dynamics=engine == "numba", initial_error=(0.0, -0.5, 0.0))
    # the short run twice: the numpy engine's first traced run holds ~90 kB once (measured),
    # which hid a leak of up to 4 float64 per sample when the first was the one compared
    small = min(_peak_bytes(t_final=short, **kw) for _ in range(2))
    big = _peak_bytes(t_final=long, **kw)
    # the long run has 1500 (numpy) or 180,000 (numba) more samples: one float64 per sample
    # would add 12 kB or 1.4 MB; the peak may differ only by allocator noise (8 kB). (numpy at
    # 1.5/6 s cost 10 min under load with tracemalloc on; 0.5/2 s fails on a leak of one
    # float64 per sample, an array.array('d') appended in MetricStream.update, tried)
    assert big - small < 8192, (small, big)


def test_metrics_of_a_1e9_s_run_need_no_trace():
    from formation_lib.sim.memory import check_memory

    s = RunSpec(reference=circle(), t_final=1e9, record="metrics")
    assert s.n_steps == 10**12
    assert check_memory(t_final=s.t_final, dt=s.dt, n_steps=s.n_steps, record=s.record,
                        record_every=1, n_robots=1, wanted="metrics", available=1) == 0


def test_memory_estimate_counts_what_is_allocated():
    from formation_lib.sim.memory import record_bytes

    res = simulate(circle(radius=[2.0, 3.0]), t_final=0.5, record_every=10)
    held = res.time.nbytes + sum(getattr(res, f).nbytes for f in fl.sim.result.TRACE_FIELDS)
    assert record_bytes(res.time.size, 2, fl.sim.result.TRACE_FIELDS) == held


_UNDER_RLIMIT_AS = textwrap.dedent("""
    import resource
    from formation_lib import circle, simulate
    from formation_lib.sim.memory import _mapped_bytes
    simulate(circle(), t_final=0.01)  # imports and the kernel mapped before the limit is set
    limit = _mapped_bytes() + 2**30  # 1 GiB of address space left, as ulimit -v would leave
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.RLIM_INFINITY))
    try:
        simulate(circle(), t_final=1e4)  # 1e7 samples of every signal: about 1.8 GiB
    except ValueError as exc:
        print(exc)
    else:
        print("ran")
""")


def test_memory_refusal_honours_rlimit_as():
    # in a subprocess: the limit holds for the rest of a process's life; a machine that runs
    # this suite has more than 1.8 GiB free, so only RLIMIT_AS can refuse (before: numpy's bare
    # MemoryError, "Unable to allocate")
    out = subprocess.run([sys.executable, "-c", _UNDER_RLIMIT_AS], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert re.search(r"t_final = 10000 s.*about 1\.8\d* GiB, more than the .* available under "
                     r"the address-space limit RLIMIT_AS \(ulimit -v\)", out.stdout), out.stdout


def _fake_cgroups(tmp_path, monkeypatch, files: dict[str, str], membership: str) -> None:
    root = tmp_path / "cgroup"
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text + "\n")
    (tmp_path / "self-cgroup").write_text(membership)
    monkeypatch.setattr("formation_lib.sim.memory.CGROUP_ROOT", str(root))
    monkeypatch.setattr("formation_lib.sim.memory.PROC_SELF_CGROUP",
                        str(tmp_path / "self-cgroup"))


def _need(t_final: float) -> dict:
    return dict(t_final=t_final, dt=1e-3, n_steps=int(t_final * 1e3), record="all",
                record_every=1, n_robots=1, wanted=fl.sim.result.TRACE_FIELDS)


@pytest.mark.parametrize("layout", ["v2", "v1"])
def test_memory_refusal_honours_the_cgroup_limit(layout, tmp_path, monkeypatch):
    from formation_lib.sim.memory import check_memory, record_bytes

    gib = 2**30
    if layout == "v2":  # memory.max on the job's cgroup, a tighter one on its parent
        files = {"job/memory.max": "max", "job/memory.current": str(gib // 4),
                 "memory.max": str(gib), "memory.current": str(gib // 4)}
        membership, used = "0::/job\n", "memory.max = 1 GiB"
    else:
        files = {"memory/batch/memory.limit_in_bytes": str(gib),
                 "memory/batch/memory.usage_in_bytes": str(gib // 4),
                 "memory/memory.limit_in_bytes": "9223372036854771712"}  # v1's "no limit"
        membership, used = "4:memory:/batch\n1:cpu:/\n", "memory.limit_in_bytes = 1 GiB"
    _fake_cgroups(tmp_path, monkeypatch, files, membership)
    per_second = record_bytes(1001, 1, fl.sim.result.TRACE_FIELDS)  # 1 s at 1 ms
    fits = int(0.7 * gib / per_second)  # 0.7 GiB: within the 0.75 GiB the cgroup leaves
    assert check_memory(**_need(fits)) > 0
    with pytest.raises(ValueError, match=rf"more than the 768 MiB available under the cgroup "
                       rf"limit {re.escape(used)}"):
        check_memory(**_need(2 * fits))


def test_position_envelope_in_both_engines(monkeypatch):
    # no dynamics, no limit, k_x = 1e4 1/s at dt = 1 ms (|lambda dt| = 10, outside RK4's
    # region): refused; with the refusal bypassed, e_x grows ~|R(-10)| = 291 a step and only
    # the position bound can stop it (the wheel speeds are not states here)
    law = Kanayama(np.array([1e4, 1.0, 1.0]))
    kw = dict(t_final=5.0, dynamics=False, wheel_limit=None, initial_error=(0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"largest stable RK4 step 0\.000278\d* s.*unlimited "
                       r"Kanayama loop's eigenvalue -1e\+04"):
        simulate(circle(), law, **kw)
    _no_step_check(monkeypatch)
    msgs = []
    for engine in ("numpy", "numba"):
        with pytest.raises(SimulationDiverged) as err:
            simulate(circle(), law, engine=engine, **kw)
        msgs.append(str(err.value))
    assert re.search(r"robot 'robot0', quantity position error = [\d.e+]+ m, past the bound",
                     msgs[0]), msgs[0]
    assert msgs[0] == msgs[1]


# --- through a notebook (papermill): the refusal reaches the user with its name ------------

NOTEBOOK_BAD = [
    ("dt-0.5", dict(dt=0.5, t_final=60.0), "StepTooLarge",
     r"dt = 0\.5 s is above the largest stable RK4 step"),
    ("circle-too-tight", dict(radius=0.1, controller="kanayama", t_final=1.0), "ValueError",
     r"wheel_limit = 15 rad/s.*radius >= 0\.2\d* m"),
    ("memory", dict(t_final=1e7, controller="kanayama"), "ValueError",
     r"t_final = 1e\+07 s.*record_every = \d+.*available"),
]


@pytest.mark.notebook
@pytest.mark.parametrize("params, ename, pattern", [r[1:] for r in NOTEBOOK_BAD],
                         ids=[r[0] for r in NOTEBOOK_BAD])
def test_bad_input_through_a_notebook_is_named(params, ename, pattern, tmp_path):
    from pathlib import Path

    pm = pytest.importorskip("papermill")
    # papermill on this process's warm kernel, in a new session (tests/_warm_kernel.py): what
    # reaches the user is tested here, not a kernel's start (~1.5 CPU s each of the three)
    import _warm_kernel

    notebooks = Path(__file__).resolve().parent.parent / "notebooks"
    with pytest.raises(pm.PapermillExecutionError) as err:
        _warm_kernel.execute_notebook(str(notebooks / "single_robot.ipynb"),
                                      str(tmp_path / "executed.ipynb"),
                                      parameters=dict(params, output_dir=str(tmp_path)),
                                      cwd=str(notebooks), progress_bar=False,
                                      kernel_name="python3")
    assert err.value.ename == ename
    assert re.search(pattern, err.value.evalue), err.value.evalue
    assert not (tmp_path / "metrics").exists() or not any((tmp_path / "metrics").iterdir())
