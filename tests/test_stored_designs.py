"""Designs are data (issue 17, items 1 and 3): the committed default design is verified on
loading, refused when tampered with, returned by every default path, and no default run of
``make figures`` calls the LMI solver (or imports cvxpy at all)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation_lib.control import adaptive
from formation_lib.control.factory import make_controller
from formation_lib.control.pdc import PdcSpec, design_pdc
from formation_lib.control.stored import (
    DESIGNS_DIR,
    SIGNIFICANT_DIGITS,
    StoredDesignError,
    agreement,
    load_design,
    round_significant,
    stored_design,
    stored_designs,
)
from formation_lib.reference.curves import circle
from formation_lib.studies import experiments

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = DESIGNS_DIR / "pdc_default.json"


def _tampered(tmp_path: Path, change) -> Path:
    data = json.loads(DEFAULT.read_text())
    change(data)
    path = tmp_path / "pdc_default.json"
    path.write_text(json.dumps(data))
    return path


def test_committed_design_is_the_default_spec_and_certified():
    design = load_design(DEFAULT)
    assert design.spec == PdcSpec()  # else the default path would solve: run make designs
    assert design.source == "stored: formation_lib/control/designs/pdc_default.json"
    assert min(m.margin for m in design.margins) > 0.5 * design.spec.margin  # make designs' floor
    # the file holds the rounded values themselves: rounding them again changes nothing
    assert np.array_equal(round_significant(design.P), design.P)
    assert np.array_equal(round_significant(design.F), design.F)
    assert design.P.shape == (3, 3) and design.F.shape == (8, 2, 3)
    assert not design.F.flags.writeable and not design.P.flags.writeable
    np.testing.assert_allclose(design.X @ design.P, np.eye(3), atol=1e-12)  # X = P^-1
    assert stored_designs() == {PdcSpec(): stored_design(PdcSpec())}


def test_tampered_initial_condition_is_refused_naming_the_block(tmp_path):
    # P * 5 puts the paper's start (0, -0.5, 0) at V = 5 > 1: only (19) can fail (X / 5 keeps
    # the homogeneous stability blocks and the Schur complements of (20), (21) positive)
    path = _tampered(tmp_path, lambda d: d.update(P=(5 * np.array(d["P"])).tolist()))
    with pytest.raises(StoredDesignError, match=r"initial condition \(19\).*pdc_default\.json"):
        load_design(path)


def test_tampered_gain_is_refused_naming_the_rule(tmp_path):
    def flip(d):
        d["F"][3] = (-np.array(d["F"][3])).tolist()  # rule 3's feedback turned into push-away

    path = _tampered(tmp_path, flip)
    with pytest.raises(StoredDesignError, match=r"stability \(18\), rule 3 has the wrong sign"):
        load_design(path)


def test_stale_or_malformed_files_are_refused(tmp_path):
    def more_blocks(d):
        d["lmi"]["blocks"]["input bound (20)"] = 8

    with pytest.raises(StoredDesignError, match="run `make designs`"):
        load_design(_tampered(tmp_path, more_blocks))
    with pytest.raises(StoredDesignError, match=r"'F' must be \(8, 2, 3\)"):
        load_design(_tampered(tmp_path, lambda d: d.update(F=d["F"][:7])))
    with pytest.raises(StoredDesignError, match="alpha must equal"):
        load_design(_tampered(tmp_path, lambda d: d.update(alpha=0.2)))
    with pytest.raises(StoredDesignError, match="not a PdcSpec"):
        load_design(_tampered(tmp_path, lambda d: d["spec"].update(alfa=0.15)))


def test_rounding_is_decimal_and_stated():
    assert round_significant(2.3617331234) == 2.361733 and SIGNIFICANT_DIGITS == 7
    data = json.loads(DEFAULT.read_text())
    r = data["rounding"]
    # the safety argument written into the file: rounding moved every block by less than the
    # margin the solve left (Weyl's inequality), so no sign could flip
    assert r["largest_block_change_2norm"] < r["smallest_margin_solved"]
    assert set(data["packages"]) >= {"cvxpy", "clarabel", "numpy"}


def test_stored_design_is_what_the_default_paths_return():
    stored = stored_design(PdcSpec())
    assert make_controller("pdc").design is stored
    assert adaptive.certified_design(PdcSpec())[0] is stored
    leader = circle(radius=2.0, speed=0.5, names=("leader",))
    for ref, e0 in ((leader, np.zeros((1, 3))), (leader, [[0.0, -0.5, 0.0]]),
                    (experiments.formation_reference(), [[0.0, -0.5, 0.0]] * 3),
                    (experiments.formation_reference(reading="rigid"), np.zeros((3, 3)))):
        law = experiments.resolve_controller("pdc", ref, initial_error=e0, t_final=60.0)
        assert law.design is stored
    # another scenario is still designed on the fly (here: a region the stored one is not)
    assert adaptive.candidate_regions(PdcSpec().region,
                                      adaptive.reference_velocities(circle(radius=2.0, speed=1.0),
                                                                   60.0)
                                      )[0] != PdcSpec().region


def test_fresh_solve_agrees_with_the_stored_design():
    stored = stored_design(PdcSpec())
    fresh = design_pdc(PdcSpec())
    assert fresh.source == "solved" and fresh is not stored
    result = agreement(stored, fresh)
    assert result.agree, str(result)
    assert "DIFFERS" not in str(result) and "verdict: agree" in str(result)


# --- no default run calls the solver -----------------------------------------------------------

_RUNNER = textwrap.dedent('''
    import json, sys
    sys.modules["cvxpy"] = None  # any import of cvxpy (hence any LMI solve) raises ImportError
    from formation_lib.control import lmi

    def _refuse(*args, **kwargs):
        raise AssertionError("a default run posed an LMI problem (the solver entry point)")

    lmi.LmiProblem.__init__ = _refuse
    sys.path.insert(0, "scripts")
    from figures_batch import BATCH

    out = sys.argv[1]
    done = []
    for run in BATCH:
        if run.notebook == "pdc_design.ipynb":
            continue  # shows a fresh solve beside the stored design, by design
        cells = [c for c in json.load(open("notebooks/" + run.notebook))["cells"]
                 if c["cell_type"] == "code"]
        params = dict(run.parameters, output_dir=out, figure_names={})
        namespace = {"__name__": "__main__"}
        exec("".join(cells[0]["source"]), namespace)  # the parameters cell, then papermill's
        namespace.update(params)
        for cell in cells[1:]:
            exec("".join(cell["source"]), namespace)
        done.append(run.name)
    assert "cvxpy" not in {m.split(".")[0] for m in sys.modules if sys.modules[m] is not None}
    print("ran", " ".join(done))
''')


@pytest.mark.slow
def test_no_default_run_of_make_figures_calls_the_solver(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "FORMATION_LIB_CACHE_DIR"}
    env.update(MPLBACKEND="Agg", FORMATION_LIB_COMPILE_NOTICE="0")
    proc = subprocess.run([sys.executable, "-c", _RUNNER, str(tmp_path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ran = proc.stdout.split()
    for name in ("single_no_initial_error", "single_no_initial_error_from_rest",
                 "single_initial_error", "formation_no_initial_error", "formation_initial_error",
                 "paper_like_formation_initial_error"):
        assert name in ran


_IMPORTS = textwrap.dedent('''
    import json, sys
    cells = [c for c in json.load(open("notebooks/single_robot.ipynb"))["cells"]
             if c["cell_type"] == "code"]
    namespace = {"__name__": "__main__"}
    exec("".join(cells[0]["source"]), namespace)
    namespace.update(t_final=1.0, output_dir=sys.argv[1], figure_names={})
    exec("".join(cells[1]["source"]), namespace)  # imports, design, simulation
    heavy = ("cvxpy", "papermill", "nbformat", "jsonschema", "scipy.integrate")
    print("imported:", *(m for m in heavy if m in sys.modules))
''')


def test_default_single_robot_run_imports_no_solver_nor_papermill(tmp_path):
    # issue 17 item 4: a quick default run; each of these cost the kernel seconds of import
    # (cvxpy ~2 s, papermill's nbformat/jsonschema grammars ~1.5 s, scipy.integrate ~0.5 s)
    env = {k: v for k, v in os.environ.items() if k != "FORMATION_LIB_CACHE_DIR"}
    env.update(MPLBACKEND="Agg", FORMATION_LIB_COMPILE_NOTICE="0")
    proc = subprocess.run([sys.executable, "-c", _IMPORTS, str(tmp_path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.splitlines()[-1] == "imported:"
