"""Test of the tests (issue 20): each mutation breaks what a test's name promises, and that test
must then fail.

Every mutation is applied to a temporary copy of the checkout (the tracked and new files, no
.venv), the named tests run there with this interpreter (``python -m pytest`` from the copy, so
the copy's formation_lib is imported, not the editable install's), and the mutation is reverted
before the next one. A mutation whose test still passes is a test that cannot fail: reported,
exit status 1.

    python scripts/mutations.py            # the quick ones (about 5 min on a loaded machine)
    python scripts/mutations.py --all      # also the notebook / install / batch ones (slow)
    python scripts/mutations.py --list
    python scripts/mutations.py --only cluster-in-process envelope-check-numpy
    python scripts/mutations.py --control ...  # each test first passes unmutated
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutation:
    name: str
    finding: str  # what the issue found (the test that could not fail)
    path: str  # file mutated, relative to the checkout
    old: str  # exact text replaced (must occur once)
    new: str
    tests: tuple[str, ...]  # node ids that must fail
    slow: bool = False
    env: dict = field(default_factory=dict)


# lmi.LmiProblem.solve stops after the first solver's answer; removed, it tries the fallback
# after any answer (two mutations: each test must catch it alone)
_FALLBACK_BREAK = ("            if status not in FALLBACK_STATUSES:\n"
                   "                break  # an answer, if not an accurate one: the fallback "
                   "never improved one\n")

MUTATIONS = [
    Mutation("summary-verdicts", "test_scenarios.py test_sweep_summary asserted nothing",
             "tests/test_scenarios.py",
             'verdict = "-" if alpha is None else ("certified" if next(lmi) else "not certified")',
             'verdict = "-" if alpha is None else "certified"',
             ("tests/test_scenarios.py::test_sweep_summary",)),
    Mutation("table-loses-an-entry-point", "test_table_is_large_enough checked its own table",
             "tests/test_bad_inputs.py",
             "lambda: fl.tracking_metrics(sim(t_final=0.002), steady_fraction=2.0)",
             "lambda: fl.simulate(circle(), t_final=0.002, steady_fraction=2.0)",
             ("tests/test_bad_inputs.py::test_table_reaches_every_public_entry_point",)),
    Mutation("erratum-names-a-file", "test_errata: 13 of 15 checked only that a file exists",
             "formation_lib/analysis/errata.py",
             '"tests/test_models.py::test_body_velocity_and_wheel_speeds_are_inverse"',
             '"tests/test_models.py"',
             ("tests/test_errata.py::test_erratum_names_an_existing_test",)),
    Mutation("erratum-names-a-missing-test", "test_errata: a renamed test went unnoticed",
             "tests/test_models.py",
             "def test_body_velocity_and_wheel_speeds_are_inverse(",
             "def test_body_velocity_and_wheel_speeds_are_inverse_renamed(",
             ("tests/test_errata.py::test_erratum_names_an_existing_test",)),
    Mutation("cluster-in-process", "test_sweep: an in-process loop passed both cluster tests",
             "formation_lib/studies/sweep/runners.py",
             "    own = None\n    if client is None:\n        own = client = Client(",
             "    for index in todo:  # MUTATION: the chunks run here, not on the workers\n"
             "        arrived(index, run_chunk(task(index)))\n"
             "    return\n"
             "    own = None\n    if client is None:\n        own = client = Client(",
             ("tests/test_sweep.py::test_the_sweep_on_a_local_cluster_equals_the_in_process_sweep",
              "tests/test_sweep.py::test_a_failing_chunk_on_the_cluster_is_reported_and_the_"
              "others_kept")),
    Mutation("cluster-lost-worker-not-retried",
             "test_sweep: nothing showed a killed worker is survived",
             "tests/test_sweep.py", "    victim = None\n",
             "    victim = None\n",
             ("tests/test_sweep.py::test_a_worker_killed_mid_sweep_is_survived",),
             env={"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}),
    Mutation("set-loses-to-params", "test_run_command: --set wins over --params never exercised",
             "formation_lib/runner.py",
             "            params[name] = value\n",
             "            params.setdefault(name, value)  # MUTATION: the file wins\n",
             ("tests/test_run_command.py::test_a_valid_params_file_reaches_the_notebook_and_set_"
              "wins",)),
    Mutation("scenario-always-judged", "paper_scenario had no test",
             "formation_lib/studies/paper_scenario.py",
             'row["judged"] = not diffs', 'row["judged"] = True',
             ("tests/test_paper_scenario.py::test_claims_report_judges_only_the_papers_scenario",)),
    Mutation("scenario-title-drops-as", "the scenario titles were unchecked",
             "formation_lib/studies/paper_scenario.py",
             'return f"as {number}: {caption}\\n{what}" if number',
             'return f"{number}: {caption}\\n{what}" if number',
             ("tests/test_paper_scenario.py::test_figure_titles_carry_the_paper_number_and_what_"
              "differs",)),
    Mutation("envelope-check-numpy", "test_bad_inputs restated envelope.py's formula",
             "formation_lib/sim/simulate.py",
             "if d2.max() > envelope.position_error**2:",
             "if d2.max() > (10.0 * envelope.position_error)**2:",
             ("tests/test_bad_inputs.py::test_envelope_stops_a_run_at_the_first_step_past_its_"
              "bound[numpy]",)),
    Mutation("envelope-check-numba", "test_bad_inputs restated envelope.py's formula",
             "formation_lib/sim/simulate.py",
             "compiled.error_bound = spec.envelope.position_error",
             "compiled.error_bound = 10.0 * spec.envelope.position_error",
             ("tests/test_bad_inputs.py::test_envelope_stops_a_run_at_the_first_step_past_its_"
              "bound[numba]",)),
    Mutation("engine-plant-coupling-sign", "test_engine's comparisons shortened to 0.5-0.6 s "
             "(issue 20 item 6): a wrong term of the numpy plant must still show",
             "formation_lib/robot/dynamics.py",
             "(m11 * rhs_r - m12 * rhs_l) / det", "(m11 * rhs_r + m12 * rhs_l) / det",
             ("tests/test_engine.py::test_dynamics_and_limit_match_numpy[15.0-True]",
              "tests/test_engine.py::test_references_match_numpy[circle]")),
    Mutation("decay-search-blames-stability", "max_alpha's diagnosis solves the first solver "
             "only now (issue 20 item 6): it must still name the bound",
             "formation_lib/control/lmi.py",
             'family=", ".join(culprits) or "stability (18)",', 'family="stability (18)",',
             ("tests/test_pdc.py::test_decay_rate_search_names_the_bound_that_makes_it_"
              "infeasible",)),
    Mutation("pdc-model-A12-scaled", "test_pdc.py:74 tested sympy only",
             "formation_lib/control/pdc.py",
             "A[..., 0, 1], A[..., 1, 0], A[..., 1, 2] = w, -w, s",
             "A[..., 0, 1], A[..., 1, 0], A[..., 1, 2] = w, -w, 1.01 * s",
             ("tests/test_pdc.py::test_pdc_model_is_eq11_under_feedforward_plus_feedback",
              "tests/test_pdc.py::test_literal_substitution_of_eq12_into_eq11")),
    Mutation("memory-ignores-rlimit", "a bare MemoryError under ulimit -v",
             "formation_lib/sim/memory.py",
             "(system_available(), cgroup_headroom(), address_space_headroom())",
             "(system_available(), cgroup_headroom())",
             ("tests/test_bad_inputs.py::test_memory_refusal_honours_rlimit_as",)),
    Mutation("memory-ignores-cgroup", "the estimate ignored the cgroup's memory.max",
             "formation_lib/sim/memory.py",
             "(system_available(), cgroup_headroom(), address_space_headroom())",
             "(system_available(), address_space_headroom())",
             ("tests/test_bad_inputs.py::test_memory_refusal_honours_the_cgroup_limit",)),
    Mutation("lowered-rate-silent", "alpha=100 came back at 0.217 without a warning",
             "formation_lib/control/adaptive.py",
             "    if status.lowered:\n", "    if False:  # MUTATION\n",
             ("tests/test_certification.py::test_a_lowered_decay_rate_warns_and_the_status_says_"
              "so",)),
    Mutation("design-long-repr", "print() wrote ~60 block margins on one line",
             "formation_lib/control/pdc.py",
             "@dataclass(frozen=True, eq=False, repr=False)  # repr: _LevelSet.summary",
             "@dataclass(frozen=True, eq=False)",
             ("tests/test_certification.py::test_designs_and_controllers_print_a_short_summary",)),
    Mutation("batch-kernels-unrecorded", "test_batch_faults checked 'no kernel' against []",
             "tests/test_batch_faults.py",
             "        while self.proc.poll() is None and time.monotonic() < deadline:\n"
             "            self.poll_children()\n",
             "        while self.proc.poll() is None and time.monotonic() < deadline:\n"
             "            pass  # MUTATION: the old finish(), kernels not recorded\n",
             ("tests/test_batch_faults.py::test_failure_during_publication_rolls_back",),
             slow=True),
    Mutation("install-as-root", "the read-only install test ran as root (chmod does not bind)",
             "tests/test_architecture.py",
             "    if os.getuid() != 0:\n        return argv\n",
             "    if True:  # MUTATION: no privilege drop\n        return argv\n",
             ("tests/test_architecture.py::test_installed_read_only_outside_the_repository",),
             slow=True),
    Mutation("run-command-pdc-mu", "run-command metrics compared 1-3 fields",
             "formation_lib/studies/experiments.py",
             "solver_version=d.solver_version, status=d.status,",
             "solver_version=d.solver_version, status='mutated',",
             ("tests/test_run_command.py::test_run_command_runs_a_scenario_into_its_folder_and_"
              "touches_nothing[pdc_design]",), slow=True),
    Mutation("robustness-peak-of-the-worst-error", "a noisy case's peak-wheel bound judged on the "
             "worst-error realisation's peak, not the highest",
             "formation_lib/studies/robustness.py",
             "add(kind, label, ctrl, factors, period, s, metrics, runs=runs)",
             "add(kind, label, ctrl, factors, period, s, runs[worst], runs=runs)",
             ("tests/test_robustness_seeds.py::"
              "test_a_noisy_case_s_peak_wheel_speed_is_the_highest_of_its_realisations",)),
    Mutation("metrics-leak-one-float-per-sample", "the metrics-memory test compared the numpy "
             "engine's first traced run, whose one-time ~90 kB hid a leak of 4 float64/sample",
             "formation_lib/sim/online_metrics.py",
             "        acc = self.acc\n        pos = np.hypot(error[:, 0], error[:, 1])\n",
             "        acc = self.acc\n        pos = np.hypot(error[:, 0], error[:, 1])\n"
             "        import array  # MUTATION\n"
             "        self.__dict__.setdefault('_leak', array.array('d')).append(float(pos[0]))\n",
             ("tests/test_bad_inputs.py::test_metrics_memory_does_not_grow_with_the_run"
              "[numpy-0.5-2.0]",)),
    Mutation("no-step-down-at-the-boundary", "test_make_controller_names reached the step down "
             "only through a ~15 s SCS fallback at mu = 0.05; it now runs at mu = 0.08",
             "formation_lib/control/adaptive.py",
             "dict.fromkeys((lo, max(lo - ALPHA_TOL, 0.0), 0.5 * lo, 0.0))",
             "dict.fromkeys((lo, 0.5 * lo, 0.0))",
             ("tests/test_pdc.py::test_largest_rate_steps_down_when_the_boundary_solve_fails",)),
    Mutation("scs-after-any-answer", "the SCS fallback ran after CLARABEL's optimal_inaccurate "
             "and infeasible answers (24-94 s, 5-6 s each) and never turned one into optimal",
             "formation_lib/control/lmi.py",
             _FALLBACK_BREAK, "",
             ("tests/test_lmi.py::test_no_fallback_after_an_inaccurate_answer",)),
    Mutation("scs-after-infeasible", "the SCS fallback ran after CLARABEL's infeasibility "
             "certificate (5-6 s on the literal reading's problem) and always agreed",
             "formation_lib/control/lmi.py",
             _FALLBACK_BREAK, "",
             ("tests/test_lmi.py::test_no_fallback_after_infeasible",)),
    Mutation("no-scs-when-clarabel-gives-no-answer", "the fallback is still tried when the "
             "first solver gives no answer", "formation_lib/control/lmi.py",
             'FALLBACK_STATUSES = ("solver_error", "user_limit")',
             'FALLBACK_STATUSES = ("solver_error",)',
             ("tests/test_lmi.py::test_a_first_solver_that_stops_short_falls_back_to_the_second",)),
]

def _copy_checkout(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                           check=True, capture_output=True, text=True).stdout.splitlines()
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    # a repository of its own: tests that snapshot git status (run command) need one, and a
    # mutation then shows as a change of a tracked file, as it would in the checkout
    env = {**os.environ, "GIT_AUTHOR_NAME": "mutations", "GIT_AUTHOR_EMAIL": "m@localhost",
           "GIT_COMMITTER_NAME": "mutations", "GIT_COMMITTER_EMAIL": "m@localhost"}
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "copy"]):
        subprocess.run(["git", *cmd], cwd=dest, check=True, env=env, capture_output=True)


def _pytest(copy: Path, m: Mutation, env: dict) -> subprocess.CompletedProcess:
    # subprocesses (notebook kernels, the CLI) must import the copy too, not the editable install
    env = {**env, "PYTHONPATH": os.pathsep.join(filter(None, [str(copy),
                                                               env.get("PYTHONPATH", "")]))}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x",
                           *m.tests], cwd=copy, env=env, capture_output=True, text=True,
                          timeout=1800)


def _reason(out: subprocess.CompletedProcess) -> str:
    """The first assertion or error line of a failed run (why the test failed)."""
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("E   ")]
    return lines[0][4:].strip()[:160] if lines else ""


def _mutation_second_row_too(m: Mutation, text: str) -> str:
    if m.name == "table-loses-an-entry-point":  # both tracking_metrics rows must go
        return text.replace("lambda: fl.tracking_metrics(sim(t_final=0.002), band_floor=-1.0)",
                            "lambda: fl.simulate(circle(), t_final=0.002, band_floor=-1.0)")
    return text


def run(mutations: list[Mutation], control: bool = False) -> int:
    bad = 0
    with tempfile.TemporaryDirectory(prefix="formation_lib-mutations-") as tmp:
        copy = Path(tmp)
        _copy_checkout(copy)
        for m in mutations:
            target = copy / m.path
            original = target.read_text()
            if original.count(m.old) != 1:
                print(f"[{m.name}] ERROR: the text to mutate occurs {original.count(m.old)} "
                      f"times in {m.path}")
                bad += 1
                continue
            if control:  # the tests must pass unmutated, else a failure proves nothing
                base = _pytest(copy, m, {**os.environ, "MPLBACKEND": "Agg"})
                if base.returncode != 0:
                    bad += 1
                    print(f"[{m.name}] CONTROL FAILED (unmutated): {_reason(base)}")
                    continue
            target.write_text(_mutation_second_row_too(m, original.replace(m.old, m.new)))
            env = {**os.environ, "MPLBACKEND": "Agg", **m.env}
            started = time.perf_counter()
            try:
                out = _pytest(copy, m, env)
            finally:
                target.write_text(original)
            took = time.perf_counter() - started
            last = (out.stdout.strip().splitlines() or [""])[-1]
            if out.returncode == 1:  # tests ran and failed
                print(f"[{m.name}] killed ({took:.0f} s): {last}\n  because: {_reason(out)}")
            else:
                bad += 1
                print(f"[{m.name}] SURVIVED (exit {out.returncode}, {took:.0f} s): {last}\n"
                      f"  finding: {m.finding}\n{out.stdout[-2000:]}")
    return 1 if bad else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--all", action="store_true", help="include the slow mutations")
    parser.add_argument("--only", nargs="+", metavar="NAME")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--control", action="store_true",
                        help="first run each mutation's tests unmutated (they must pass)")
    args = parser.parse_args(argv)
    if args.list:
        for m in MUTATIONS:
            print(f"{m.name:32s} {'slow ' if m.slow else ''}{m.finding}")
        return 0
    chosen = [m for m in MUTATIONS if (args.only is None and (args.all or not m.slow))
              or (args.only is not None and m.name in args.only)]
    if args.only and len(chosen) != len(args.only):
        parser.error(f"unknown mutation among {args.only}; see --list")
    return run(chosen, control=args.control)


if __name__ == "__main__":
    sys.exit(main())
