"""``python -m formation_lib run``: every notebook with a non-default scenario into a temporary
folder, its metrics equal to a direct library call of the same scenario, the repository's tracked
files and ``figures/`` unchanged; and the parameter contract refusing what a notebook does not
declare, before any cell runs."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from formation_lib import notebook_contract as contract
from formation_lib import runner

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted(p.stem for p in (ROOT / "notebooks").glob("*.ipynb"))




def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    # the entry point itself, in its own process, run from an unrelated folder: nothing may
    # depend on the working directory
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "formation_lib", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def _command(*args: str, cwd: Path, capfd, monkeypatch) -> subprocess.CompletedProcess:
    """``runner.main(args)`` in this process, from ``cwd``: what ``_cli`` runs, without a new
    interpreter and its imports (papermill and its schemas: ~5 s of CPU per run). The notebook
    runs on this process's warm kernel (tests/_warm_kernel.py: a new session in the command's
    staging folder, ~3.5 s of CPU less than a new kernel); the command's own kernel start is
    ``_cli``'s (the failing-run test). The environment the command sets is undone."""
    import _warm_kernel

    _warm_kernel.patch(monkeypatch)
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("FORMATION_LIB_COMPILE_NOTICE", os.environ.get(
        "FORMATION_LIB_COMPILE_NOTICE", "1"))
    capfd.readouterr()
    status = runner.main(list(args))
    out, err = capfd.readouterr()
    return subprocess.CompletedProcess(["formation_lib", *args], status, out, err)


def _num(x):
    if isinstance(x, str):  # write_metrics stores inf/nan as strings; other strings are text
        try:
            return float(x)
        except ValueError:
            return x
    return x


def _same_metrics(stored: dict, direct: dict, keys=None) -> None:
    keys = keys or direct.keys()
    for k in keys:
        a, b = _num(stored[k]), direct[k]
        if isinstance(b, float) and math.isnan(b):
            assert math.isnan(a), k
        else:
            # exact: the command and the direct call run the same code on the same inputs, and
            # JSON keeps a float's repr (the compiled kernel is bit-reproducible, test_engine)
            assert a == b, f"{k}: run command {a!r}, direct call {b!r}"


# --- every notebook, one non-default scenario each --------------------------------------------

SCENARIOS = {
    "single_robot": dict(radius=3.0, speed=0.4, initial_error=[0.1, -0.3, 0.2],
                         controller="kanayama", t_final=4.0),
    "formation": dict(radius=3.0, initial_error=[0.0, -0.3, 0.0], controller="kanayama",
                      t_final=3.0),
    "pdc_design": dict(radius=3.0, alpha=0.1, n_trajectories=2, t_final=3.0),
    "explore": dict(e_y=-1.0, e_theta=0.3, controller="kanayama", kx=3.0, t_final=3.0),
    "basins": dict(controllers=["kanayama"], n=3, t_final=2.0, compare_unlimited=False,
                   planes={"ey_etheta": [[-1.0, 1.0], [-1.0, 1.0]]}),
    "larger_formations": dict(runs=["wedge5_circle"], t_final=3.0, gif_run=None),
    "robustness": dict(controllers=["kanayama"], n_sample=2, sweep_points=2,
                       noise_levels=[0.0], control_periods=[0.05], t_final=3.0),
    "paper_calibration": dict(seed=3, n=3, refine=0, t_final=2.0, sweep_radii=[5.0]),
    "paper_like": dict(claims_key="single_initial_error", run_name="paper_like_check",
                       t_final=2.0),
}


def _direct(notebook: str, p: dict):
    """The same scenario through the library, as the notebook calls it."""
    from formation_lib.analysis.metrics import formation_metrics, tracking_metrics
    from formation_lib.studies import basins as studies
    from formation_lib.studies import experiments

    if notebook.startswith("single_robot"):
        return tracking_metrics(experiments.single_robot_run(
            initial_error=p["initial_error"], t_final=p["t_final"], radius=p["radius"],
            speed=p.get("speed", 0.5), controller=p["controller"])).table()
    if notebook == "formation":
        return formation_metrics(experiments.formation_run(
            initial_error=p["initial_error"], t_final=p["t_final"], radius=p["radius"],
            controller=p["controller"]))["robots"]
    if notebook == "pdc_design":
        return experiments.pdc_design_study(radius=p["radius"], alpha=p["alpha"],
                                            n_trajectories=p["n_trajectories"],
                                            t_final=p["t_final"])
    if notebook == "explore":
        from formation_lib.studies.explorer_live import Explorer

        return Explorer(t_final=p["t_final"]).update(
            0.0, p["e_y"], p["e_theta"], p["controller"], p["kx"], 16.0, 8.0).summary
    if notebook == "basins":
        return [b.summary() for b in studies.basin_study(
            p["controllers"], planes=p["planes"], n=p["n"], t_final=p["t_final"],
            compare_unlimited=False)]
    if notebook == "paper_calibration":
        from formation_lib.studies import calibration

        return calibration.search(n=p["n"], seed=p["seed"], refine=p["refine"], n_each=6,
                                  top=6, t_final=p["t_final"], dt=1e-3)
    if notebook == "paper_like":
        from formation_lib.analysis.metrics import tracking_metrics
        from formation_lib.studies import calibration

        runs = calibration.paper_like_runs(calibration.PAPER_LIKE, t_final=p["t_final"],
                                           dt=1e-3, experiments=[p["claims_key"]])
        return tracking_metrics(runs[p["claims_key"]]).table()
    if notebook == "larger_formations":
        from formation_lib.studies import larger_formations

        return larger_formations.formation_study(p["runs"], t_final=p["t_final"])
    from formation_lib.studies import robustness

    return robustness.robustness_study(
        p["controllers"], n_sample=p["n_sample"], sweep_points=p["sweep_points"],
        noise_levels=p["noise_levels"], control_periods=p["control_periods"],
        t_final=p["t_final"])


def _check_against_direct(notebook: str, p: dict, out: Path) -> None:
    direct = _direct(notebook, p)
    metrics = sorted((out / "metrics").glob("*.json")) if (out / "metrics").exists() else []
    if notebook == "explore":
        nb = json.loads((out / "explore.ipynb").read_text())
        printed = "".join("".join(o.get("text", "")) for c in nb["cells"]
                          for o in c.get("outputs", []) if o.get("name") == "stdout")
        assert direct in printed
        return
    assert len(metrics) == 1, metrics
    stored = json.loads(metrics[0].read_text())
    if notebook.startswith("single_robot") or notebook == "formation":
        assert stored["scenario"]["paper"] is False, "a non-default circle is another scenario"
        assert all(row["holds"] is None and row["judged"] is False for row in stored["claims"])
        for robot, values in direct.items():
            _same_metrics(stored["robots"][robot], values)
    elif notebook == "pdc_design":
        d = direct.design
        _same_metrics(stored["design"], dict(alpha_1_per_s=d.alpha, mu_m_per_s=d.mu,
                                             n_rules=d.rules.n_rules, status=d.status))
        assert stored["design"]["P"] == d.P.tolist()
        assert stored["design"]["rule_labels"] == list(d.rules.labels())
        assert stored["design"]["min_margin_by_family"] == d.min_margin_by_family()
        _same_metrics(stored["trajectories"], dict(
            decay_ratio=direct.decay_ratio, paper_start_certified=direct.paper_start_certified))
    elif notebook == "basins":
        for s_map, d_map in zip(stored["maps"], direct, strict=True):
            _same_metrics(s_map, d_map)  # every field of every map
    elif notebook == "paper_calibration":
        from formation_lib.studies import calibration

        assert stored["scenarios"] == len(direct)
        assert stored["joint"] == calibration.summarise(direct)["joint"]
    elif notebook == "paper_like":
        for robot, values in direct.items():
            _same_metrics(stored["robots"][robot], values)
    elif notebook == "larger_formations":
        for run in direct:
            row = stored["runs"][run.name]
            _same_metrics(row, {k: run.metrics[k] for k in ("min_inter_robot_distance_m",
                                                            "time_s")})
            assert list(row["pair"]) == list(run.metrics["pair"])
            for robot, values in run.metrics["robots"].items():
                _same_metrics(row["robots"][robot], values)
    else:
        for case in direct.cases:
            _same_metrics(stored["robots"][case.label], case.metrics)


@pytest.mark.notebook
@pytest.mark.parametrize("notebook", [  # a work unit each: the runs spread over the workers
    pytest.param(nb, marks=pytest.mark.xdist_group(f"run_command[{nb}]")) for nb in NOTEBOOKS])
def test_run_command_runs_a_scenario_into_its_folder_and_touches_nothing(notebook, tmp_path,
                                                                        repository_state, capfd,
                                                                        monkeypatch):
    assert notebook in SCENARIOS, f"add a non-default scenario for notebooks/{notebook}.ipynb"
    params = SCENARIOS[notebook]
    before = repository_state()
    out = tmp_path / "run"
    args = ["run", notebook, "--out", str(out)]
    for name, value in params.items():
        args += ["--set", f"{name}={json.dumps(value)}"]  # JSON is YAML
    done = _command(*args, cwd=tmp_path, capfd=capfd, monkeypatch=monkeypatch)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (out / f"{notebook}.ipynb").is_file(), "the executed notebook"
    assert (out / ".formation_lib-run").is_file()
    if notebook != "explore":
        assert list((out / "metrics").glob("*.json")), "the metrics JSON"
    assert [p for p in out.rglob("*") if p.suffix == ".png"], "the figures"
    assert f"wrote {len([p for p in out.rglob('*') if p.is_file()]) - 1} files" in done.stdout
    _check_against_direct(notebook, params, out)
    assert repository_state() == before, "the run changed a tracked file or figures/"
    assert not list(tmp_path.glob(".run.partial-*")), "a staging folder was left behind"


# --- the contract -------------------------------------------------------------------------------


def test_declared_parameters_match_papermill_and_carry_units_and_choices():
    declared = contract.declared_parameters("single_robot")
    assert list(declared)[:3] == ["run_name", "claims_key", "initial_error"]
    assert declared["t_final"].default == 60.0 and declared["t_final"].unit == "s"
    assert declared["initial_error"].default == [0.0, 0.0, 0.0]
    assert set(declared["controller"].accepted) >= {"pdc", "kanayama", "kanayama-lmi"}
    assert declared["output_dir"].default is None, "notebooks never default to figures/"


@pytest.mark.parametrize("notebook", NOTEBOOKS)
def test_no_notebook_writes_figures_by_default(notebook):
    declared = contract.declared_parameters(notebook)
    assert declared["output_dir"].default is None
    if "run_name" in declared:
        where = contract.resolve_output_dir(None, declared["run_name"].default)
        assert where.parent == ROOT / "runs"


def test_relative_output_dir_is_taken_from_the_repository_not_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert contract.resolve_output_dir("runs/x", "r") == ROOT / "runs" / "x"
    assert contract.resolve_output_dir(tmp_path / "abs", "r") == tmp_path / "abs"


@pytest.mark.parametrize("given,match", [
    (dict(t_fnial=5), "no parameter 't_fnial'; did you mean 't_final'"),
    (dict(initial_eror=[0, 0, 0]), "did you mean 'initial_error'"),
    (dict(run_name="../../x"), "run_name must be a plain file name"),
    (dict(run_name="a/b"), "run_name must be a plain file name"),
    (dict(run_name=".hidden"), "run_name must be a plain file name"),
    (dict(figure_names={"trajectry": "x"}), "no figure 'trajectry'; did you mean 'trajectory'"),
    (dict(figure_names={"trajectory": "../fig04"}), r"figure_names\['trajectory'\] must be"),
    (dict(initial_error="[0, -0.3, 0.2]"), '-y "initial_error: \\[0, -0.3, 0.2\\]"'),
    (dict(t_final="abc"), "t_final must be a number"),
])
def test_contract_refuses_with_the_name_and_what_is_accepted(given, match):
    with pytest.raises(contract.ParameterContractError, match=match):
        contract.check_parameters("single_robot.ipynb", given)


def test_contract_accepts_the_batch_runs():
    sys.path.insert(0, str(ROOT / "scripts"))
    from figures_batch import BATCHES

    for batch in BATCHES.values():
        for run in batch:
            contract.check_parameters(run.notebook, run.parameters)


def test_run_name_from_the_parameters_that_differ():
    declared = contract.declared_parameters("single_robot")
    assert runner.derive_run_name("single_robot.ipynb", declared, {}) == \
        "single_no_initial_error"
    assert runner.derive_run_name("single_robot.ipynb", declared, dict(t_final=60.0)) == \
        "single_no_initial_error", "a default value given explicitly is not a difference"
    name = runner.derive_run_name("single_robot.ipynb", declared,
                                  dict(radius=3, initial_error=[0, -0.3, 0.2]))
    assert name == "single_robot__initial_error=0,-0.3,0.2__radius=3"
    contract.check_file_name("run_name", name)
    long = runner.derive_run_name("single_robot.ipynb", declared, dict(controller="x" * 300))
    contract.check_file_name("run_name", long)


@pytest.mark.parametrize("args,match", [
    (["run", "single_robot", "--set", "t_fnial=5"], "did you mean 't_final'"),
    (["run", "single_robot", "--set", "run_name=../../x"], "plain file name"),
    (["run", "single_robot", "--set", "figure_names={trajectry: a}"], "did you mean 'trajectory'"),
    (["run", "single_robot", "--set", "initial_error='[0, -0.3, 0.2]'"], "-y"),
    (["run", "single_robot", "--set", "radius"], "name=value"),
    (["run", "single_robt"], "did you mean 'single_robot'"),
    (["run", "single_robot", "--set", "output_dir=/tmp"], "--out"),
])
def test_command_line_refuses_before_starting_a_kernel(args, match, tmp_path, capsys):
    assert runner.main([*args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert match in err
    assert not (tmp_path / "out").exists(), "nothing is written for refused parameters"


def test_params_file_and_set_merge(tmp_path, capsys):
    f = tmp_path / "p.yaml"
    f.write_text("t_fnial: 5\n")
    assert runner.main(["run", "single_robot", "--params", str(f)]) == 2
    assert "did you mean 't_final'" in capsys.readouterr().err
    f.write_text("- not a mapping\n")
    assert runner.main(["run", "single_robot", "--params", str(f)]) == 2
    assert "mapping" in capsys.readouterr().err


def test_a_valid_params_file_reaches_the_notebook_and_set_wins(tmp_path, monkeypatch):
    # the notebook run itself is replaced by a copy (no kernel): what is checked is what the
    # command hands papermill, after the contract's checks, and what it records in the folder
    import shutil

    import papermill

    handed = {}

    def execute(source, target, *, parameters, **kw):
        handed.update(parameters)
        shutil.copy(source, target)

    monkeypatch.setattr(papermill, "execute_notebook", execute)
    f = tmp_path / "p.yaml"
    f.write_text("t_final: 5\nradius: 2.5\ninitial_error: [0.0, -0.3, 0.2]\n")
    out = tmp_path / "out"
    assert runner.main(["run", "single_robot", "--params", str(f), "--set", "radius=3",
                        "--out", str(out)]) == 0
    # the file's values, the --set value over the file's, the run folder given by the command
    assert handed["t_final"] == 5 and handed["radius"] == 3
    assert handed["initial_error"] == [0.0, -0.3, 0.2]
    assert Path(handed["output_dir"]).parent == out.parent  # its staging folder, renamed after
    recorded = json.loads((out / runner._MARKER).read_text())["parameters"]
    assert recorded["radius"] == 3 and recorded["t_final"] == 5


def test_out_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("keep me")
    assert runner.main(["run", "single_robot", "--out", str(tmp_path)]) == 2
    assert "not a folder this command wrote" in capsys.readouterr().err
    assert (tmp_path / "mine.txt").read_text() == "keep me"


def test_list_shows_every_notebook_with_defaults_units_and_choices(capsys):
    assert runner.main(["--list"]) == 0
    out = capsys.readouterr().out
    for name in NOTEBOOKS:
        assert f"\n{name}: " in f"\n{out}"
    assert "t_final              = 60.0    # [s]" in out
    assert '"kanayama-lmi"' in out


@pytest.mark.notebook
def test_notebook_refuses_an_unknown_papermill_parameter_itself(tmp_path, repository_state):
    # plain papermill bypasses the command: the notebook's own check cell must refuse
    pm = pytest.importorskip("papermill")
    import _warm_kernel

    before = repository_state()
    with pytest.raises(pm.PapermillExecutionError) as info:
        _warm_kernel.execute_notebook(str(ROOT / "notebooks" / "single_robot.ipynb"),
                                      str(tmp_path / "out.ipynb"),
                                      parameters=dict(t_fnial=5, initial_error="[0, -0.3, 0.2]"),
                                      cwd=str(tmp_path))
    assert info.value.ename == "ParameterContractError"
    assert "t_fnial" in info.value.evalue and "t_final" in info.value.evalue
    assert info.value.exec_count <= 3, "refused in the cell after the parameters"
    assert repository_state() == before


@pytest.mark.notebook
def test_a_failing_run_keeps_the_previous_result_and_says_where_it_failed(tmp_path, capfd,
                                                                          monkeypatch):
    out = tmp_path / "run"
    done = _command("run", "single_robot", "--set", "t_final=1", "--out", str(out),
                    cwd=tmp_path, capfd=capfd, monkeypatch=monkeypatch)
    assert done.returncode == 0, done.stderr
    first = (out / "single_robot.ipynb").read_bytes()
    failed = _cli("run", "single_robot", "--set", "dt=-1", "--out", str(out), cwd=tmp_path)
    assert failed.returncode == 1
    assert "failed in cell" in failed.stderr and "dt" in failed.stderr
    assert (out / "single_robot.ipynb").read_bytes() == first, "the previous run is intact"
    assert (tmp_path / "run.failed" / "single_robot.ipynb").is_file()
    assert not list(tmp_path.glob(".run.partial-*"))
