"""``python -m formation_lib run NOTEBOOK``: one of the notebooks with your own parameters.

    python -m formation_lib --list                       # every notebook and its parameters
    python -m formation_lib --list single_robot          # one notebook's parameters
    python -m formation_lib run single_robot --set radius=3 --set "initial_error=[0, -0.3, 0.2]"
    python -m formation_lib run formation --params my_scenario.yaml --out /tmp/my_run

Values are YAML (``3``, ``[0, -0.3, 0.2]``, ``kanayama``, ``null``), so lists and numbers arrive
as lists and numbers. Names are checked against the parameters the notebook declares
(:mod:`formation_lib.notebook_contract`) before any cell runs. The executed notebook, its
figures and its metrics JSON go to ``runs/<run_name>/`` under the repository root (gitignored)
unless ``--out`` says otherwise; ``run_name``, when not given, is built from the parameters that
differ from the notebook's defaults. The run executes in a staging folder beside its destination
and replaces it only when the whole notebook succeeded, so a failed or interrupted run never
leaves half a result where a finished one is read.

This module imports nothing of the library at import time (it is the command-line application
on top of the library).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

__all__ = ["main", "run_notebook", "derive_run_name", "parse_assignment", "list_notebooks"]

_MARKER = ".formation_lib-run"
"""File in every folder the run command writes, so it only ever replaces its own folders."""


def _contract():
    from formation_lib import notebook_contract

    return notebook_contract


def parse_value(text: str):
    """A ``--set`` value as YAML (``3`` -> 3, ``[0, 1]`` -> [0, 1], ``pdc`` -> 'pdc')."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise _contract().ParameterContractError(
            f"--set value {text!r} is not valid YAML ({exc.problem}); quote strings, write "
            "lists as [a, b, c]") from None


def parse_assignment(text: str) -> tuple[str, object]:
    """``name=value`` -> ``(name, YAML value)``."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise _contract().ParameterContractError(
            f"--set expects name=value (e.g. --set t_final=20), got {text!r}")
    return name.strip(), parse_value(value)


def _read_params_file(path: Path) -> dict:
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise _contract().ParameterContractError(f"--params {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise _contract().ParameterContractError(
            f"--params {path}: not valid YAML ({exc})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise _contract().ParameterContractError(
            f"--params {path} must hold a mapping name: value, got {type(data).__name__}")
    return data


def _slug(value) -> str:
    if isinstance(value, bool) or value is None:
        text = str(value).lower()
    elif isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, list | tuple):
        text = ",".join(_slug(v) for v in value)
    elif isinstance(value, dict):
        text = ",".join(f"{k}={_slug(v)}" for k, v in value.items())
    else:
        text = str(value)
    return re.sub(r"[^A-Za-z0-9_.,=+-]", "_", text)


def derive_run_name(notebook: str, declared: Mapping, given: Mapping) -> str:
    """The notebook's default ``run_name`` when no parameter differs from its default, else
    ``<notebook>__name=value__...`` for every one that differs (in the notebook's order).

    ``output_dir`` and ``figure_names`` say where results go, not what is run, and are left out.
    A name longer than the file-name limit keeps its start and ends with a hash of the rest.
    """
    import hashlib

    parts = [f"{name}={_slug(given[name])}" for name in declared
             if name in given and name not in ("run_name", "output_dir", "figure_names")
             and given[name] != declared[name].default]
    if not parts and "run_name" in declared:
        return str(declared["run_name"].default)
    name = "__".join([Path(notebook).stem, *parts])
    if len(name) > 150:
        digest = hashlib.sha256(name.encode()).hexdigest()[:10]
        name = f"{name[:138]}__{digest}"
    return name


def _replace_dir(staging: Path, target: Path) -> None:
    """Move ``staging`` to ``target``, replacing a previous run folder (never anything else)."""
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        os.replace(target, old)
        os.replace(staging, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, target)


def _check_target(target: Path) -> None:
    if target.exists() and (not target.is_dir() or (any(target.iterdir())
                                                    and not (target / _MARKER).exists())):
        raise _contract().ParameterContractError(
            f"--out {target} exists and is not a folder this command wrote (no {_MARKER}); "
            "give a new or empty folder")


def _summary(out_nb: Path, out_dir: Path) -> str:
    """The notebook's printed lines (summaries, claims tables) and the files written."""
    nb = json.loads(out_nb.read_text())
    texts = []
    for cell in nb.get("cells", []):
        for output in cell.get("outputs", []):
            if output.get("output_type") == "stream" and output.get("name") == "stdout":
                text = output.get("text", "")
                texts.append("".join(text) if isinstance(text, list) else text)
    files = sorted(p.relative_to(out_dir).as_posix() for p in out_dir.rglob("*")
                   if p.is_file() and p.name != _MARKER)
    lines = ["".join(texts).rstrip(), "", f"wrote {len(files)} files into {out_dir}:"]
    lines += [f"  {f}" for f in files]
    return "\n".join(lines)


def _kernel_env() -> None:
    """What the kernels inherit, and the compile line said here once (not in the notebook)."""
    # the kernel's own compile line would land in the executed notebook; say it here instead
    os.environ["FORMATION_LIB_COMPILE_NOTICE"] = "0"
    try:
        from formation_lib.sim._compile_notice import kernel_cached
        from formation_lib.sim.engine import compiled_module

        _kernel = compiled_module("_kernel")
    except ImportError:  # numba missing: the library runs its numpy engine, nothing to compile
        return
    if not kernel_cached(_kernel.kernel):
        print("formation_lib: the notebook's first run compiles the simulation kernel, once per "
              "machine (5-15 s; cached on disk afterwards)", flush=True)


def kernel_manager_class():
    """A kernel manager on the IPC transport: local sockets, no TCP warning from ipykernel.

    Each kernel gets its own folder for its sockets (``<tmp>/formation_lib-ipc-*/kernel-<n>``,
    removed when the kernel is cleaned up): jupyter_client numbers IPC sockets by the first free
    ``<ip>-<n>`` path, and two kernels starting at once with the default ``ip`` (``kernel-ipc``
    in the working folder) could both pick the same numbers. The connection file already has a
    unique name (``kernel-<uuid>.json``). The folder is in the temporary directory because a
    socket path is limited to ~107 bytes.
    """
    import tempfile

    from jupyter_client.manager import KernelManager

    class IpcKernelManager(KernelManager):
        def __init__(self, **kwargs):
            kwargs.setdefault("transport", "ipc")
            if kwargs["transport"] == "ipc" and "ip" not in kwargs:
                self._ipc_dir = tempfile.mkdtemp(prefix="formation_lib-ipc-")
                kwargs["ip"] = os.path.join(self._ipc_dir, "kernel")
            super().__init__(**kwargs)

        # the coroutine behind cleanup_resources, which shutdown_kernel awaits directly
        async def _async_cleanup_resources(self, restart: bool = False) -> None:
            await super()._async_cleanup_resources(restart=restart)
            folder = getattr(self, "_ipc_dir", None)
            if folder is not None and not restart:
                shutil.rmtree(folder, ignore_errors=True)

    return IpcKernelManager


def run_notebook(notebook: str | os.PathLike, parameters: Mapping[str, object] | None = None,
                 *, out: str | os.PathLike | None = None, quiet: bool = False) -> Path:
    """Execute ``notebook`` with ``parameters`` into a run folder; returns the folder.

    Parameters
    ----------
    notebook : str or path
        ``"single_robot"``, ``"single_robot.ipynb"`` or a path.
    parameters : mapping
        Values by name (checked by :func:`formation_lib.notebook_contract.check_parameters`).
    out : path, optional
        The run folder (default ``runs/<run_name>/`` of the repository root). A folder that
        exists must be empty or one this function wrote.
    quiet : bool
        Do not print the summary.
    """
    import papermill as pm

    contract = _contract()
    path = contract.find_notebook(notebook)
    declared = contract.declared_parameters(path)
    given = contract.check_parameters(path, dict(parameters or {}), declared=declared)
    if "output_dir" in given:
        raise contract.ParameterContractError(
            "output_dir is set by the run command; use --out DIR (or out=...) instead")
    run_name = given.get("run_name") or derive_run_name(path.name, declared, given)
    contract.check_file_name("run_name", run_name)
    target = (Path(out).expanduser().resolve() if out is not None
              else contract.repository_root() / "runs" / run_name)
    _check_target(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    params = dict(given)
    if "run_name" in declared:
        params["run_name"] = run_name
    _kernel_env()
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    out_nb = staging / path.name
    started = time.perf_counter()
    try:
        if "output_dir" in declared:
            params["output_dir"] = str(staging)
        if not quiet:
            shown = {k: v for k, v in params.items() if k != "output_dir"}
            print(f"running notebooks/{path.name} with {shown or 'its defaults'}", flush=True)
        try:
            pm.execute_notebook(str(path), str(out_nb), parameters=params, cwd=str(staging),
                                progress_bar=False, kernel_name="python3",
                                kernel_manager_class=kernel_manager_class())
        except pm.PapermillExecutionError as exc:
            failed = target.with_name(f"{target.name}.failed")
            shutil.rmtree(failed, ignore_errors=True)
            os.replace(staging, failed)
            raise RuntimeError(
                f"notebooks/{path.name} failed in cell {exc.cell_index}: {exc.ename}: "
                f"{exc.evalue}\n  executed notebook: {failed / path.name}") from None
        (staging / _MARKER).write_text(json.dumps(dict(notebook=path.name, parameters=params),
                                                  default=str) + "\n")
        if "output_dir" in declared:  # the executed notebook names the final folder
            _relabel(out_nb, str(staging), str(target))
        _replace_dir(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if not quiet:
        print(_summary(target / path.name, target))
        print(f"done in {time.perf_counter() - started:.1f} s")
    return target


def _relabel(out_nb: Path, old: str, new: str) -> None:
    text = out_nb.read_text()
    out_nb.write_text(text.replace(json.dumps(old)[1:-1], json.dumps(new)[1:-1]))


def _format_default(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def list_notebooks(names: Sequence[str] = ()) -> str:
    """The notebooks and their parameters: default, unit and accepted values (from the
    notebooks' parameters cells)."""
    contract = _contract()
    paths = ([contract.find_notebook(n) for n in names] if names
             else sorted(contract.notebooks_dir().glob("*.ipynb")))
    lines = []
    for path in paths:
        nb = json.loads(path.read_text())
        title = next((("".join(c["source"]).splitlines() or [""])[0].lstrip("# ")
                      for c in nb["cells"] if c["cell_type"] == "markdown"), "")
        lines.append(f"{path.stem}: {title}")
        declared = contract.declared_parameters(path)
        width = max(len(n) for n in declared)
        for p in declared.values():
            # the comment as written holds the unit ([s]) and the accepted values ("pdc")
            lines.append(f"  {p.name:{width}s} = {_format_default(p.default)}"
                         + (f"    # {p.help}" if p.help else ""))
        lines.append("")
    return "\n".join(lines).rstrip()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m formation_lib",
        description="Run one of the notebooks with your own parameters; outputs go to "
                    "runs/<run_name>/ (gitignored).")
    parser.add_argument("--list", nargs="*", metavar="NOTEBOOK",
                        help="list the notebooks (or the named ones) and their parameters")
    sub = parser.add_subparsers(dest="command")
    run = sub.add_parser("run", help="execute a notebook with parameters")
    run.add_argument("notebook", help="notebook name (single_robot) or path")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="a parameter, value as YAML (repeatable)")
    run.add_argument("--params", type=Path, metavar="FILE.yaml",
                     help="parameters from a YAML mapping (--set wins)")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="run folder (default: runs/<run_name>/ of the repository)")
    return parser


def skip_iri_grammar() -> None:
    """Keep jsonschema from building its IRI grammar when papermill imports nbformat (~2.5 s of
    CPU in every process: ``rfc3987_syntax`` compiles a Lark parser at import).

    jsonschema registers its ``iri`` / ``iri-reference`` format checkers only when
    ``rfc3987_syntax`` imports; the notebook schemas nbformat validates against use no
    ``format`` keyword, so nothing a notebook run checks changes. For the command-line
    processes only (the run command, ``make figures``) and the test processes
    (``tests/conftest.py``): a library call leaves the caller's interpreter alone. A no-op
    once the module is imported.
    """
    sys.modules.setdefault("rfc3987_syntax", None)  # None in sys.modules: its import fails


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (2: bad parameters, 1: the run failed)."""
    skip_iri_grammar()
    parser = _parser()
    args = parser.parse_args(argv)
    contract = _contract()
    try:
        if args.list is not None:
            print(list_notebooks(args.list))
            return 0
        if args.command != "run":
            parser.print_help()
            return 2
        params = _read_params_file(args.params) if args.params else {}
        for item in args.set:
            name, value = parse_assignment(item)
            params[name] = value
        run_notebook(args.notebook, params, out=args.out)
    except contract.ParameterContractError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0
