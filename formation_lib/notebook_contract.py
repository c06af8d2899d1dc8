"""The notebooks' parameter contract: what a notebook declares, and refusing what it does not.

Every notebook of ``notebooks/`` has one cell tagged ``parameters``; papermill injects the
values it is given in a cell after it, *whatever their names* (an unknown name is only logged,
so ``t_fnial=5`` silently runs the default 60 s). This module is the one check that the run
command (``python -m formation_lib run``), ``scripts/figures_batch.py`` and the notebooks
themselves apply before any simulation runs:

* a name the notebook does not declare is refused, naming the closest declared one;
* ``run_name`` and the file stems of ``figure_names`` must be plain file names (no folder, no
  ``..``), so a run cannot write outside its ``output_dir``;
* ``figure_names`` keys must be among the notebook's declared figures (a typo would save
  nothing, silently);
* a list, mapping or number given as a string (``-p initial_error "[0, -0.3, 0.2]"``) is refused
  with papermill's YAML syntax (``-y``) in the message.

It also resolves where a notebook writes when it is not told: ``runs/<run_name>/`` under the
repository root (gitignored), found from this file's location, never from the working
directory, so running a notebook anywhere never writes into ``figures/``.
"""

from __future__ import annotations

import ast
import difflib
import io
import json
import os
import re
import tokenize
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "ParameterContractError",
    "NotebookParameter",
    "repository_root",
    "notebooks_dir",
    "find_notebook",
    "declared_parameters",
    "check_parameters",
    "check_file_name",
    "check_namespace",
    "resolve_output_dir",
]

_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.,=+-]{0,159}")
"""A plain file name: no folder separator, no leading dot (so no ``..``, no hidden file), at
most 160 characters (well under the 255 bytes of common file systems, with room for a suffix)."""


class ParameterContractError(ValueError):
    """A notebook parameter the notebook does not declare, or a value it cannot accept."""


@dataclass(frozen=True)
class NotebookParameter:
    """One assignment of a notebook's ``parameters`` cell.

    Attributes
    ----------
    name : str
    default : object
        The assigned value (a Python literal).
    help : str
        The comment on the assignment's line(s), as written.
    """

    name: str
    default: object
    help: str = ""

    @property
    def unit(self) -> str | None:
        """The first ``[...]`` of the comment (e.g. ``"s"`` for ``# [s]``), if any."""
        m = re.search(r"\[([^\]]+)\]", self.help)
        return m.group(1) if m else None

    @property
    def accepted(self) -> tuple[str, ...]:
        """The quoted words of the comment (e.g. ``("pdc", "kanayama")``): accepted values."""
        return tuple(dict.fromkeys(re.findall(r'"([^"]+)"', self.help)))


# --- where things are -------------------------------------------------------------------------


def repository_root() -> Path:
    """The checkout holding this package (the folder with ``pyproject.toml`` and
    ``notebooks/``), searched upwards from this file so it does not depend on the working
    directory; the working directory when the package is installed outside a checkout."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "pyproject.toml").is_file() and (parent / "notebooks").is_dir():
            return parent
    return Path.cwd()


def notebooks_dir() -> Path:
    """``notebooks/`` of :func:`repository_root`."""
    return repository_root() / "notebooks"


def find_notebook(notebook: str | os.PathLike) -> Path:
    """A notebook by path, file name or stem (``"single_robot"``), in ``notebooks/``."""
    path = Path(notebook)
    if path.suffix == ".ipynb" and path.is_file():
        return path.resolve()
    name = path.name if path.suffix == ".ipynb" else f"{path.name}.ipynb"
    candidate = notebooks_dir() / name
    if candidate.is_file():
        return candidate
    known = sorted(p.stem for p in notebooks_dir().glob("*.ipynb"))
    close = difflib.get_close_matches(path.stem, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ParameterContractError(
        f"notebook {str(notebook)!r} not found (looked for {candidate}); the notebooks are "
        f"{known}{hint}")


def resolve_output_dir(output_dir: str | os.PathLike | None, run_name: str) -> Path:
    """Where a notebook writes: ``output_dir`` when given (a relative one is taken from the
    repository root, not from the working directory, so the same value means the same place
    from papermill, JupyterLab or nbval), else ``runs/<run_name>`` of the repository root."""
    check_file_name("run_name", run_name)
    if output_dir is None or output_dir == "":
        return repository_root() / "runs" / run_name
    path = Path(output_dir).expanduser()
    return path if path.is_absolute() else repository_root() / path


# --- what a notebook declares -----------------------------------------------------------------


def _parameters_cell(nb: Mapping) -> str:
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "code" and "parameters" in cell.get("metadata", {}).get(
                "tags", []):
            src = cell.get("source", "")
            return "".join(src) if isinstance(src, list) else src
    raise ParameterContractError("the notebook has no cell tagged 'parameters'")


def _comments(source: str) -> dict[int, str]:
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            out[tok.start[0]] = tok.string.lstrip("#").strip()
    return out


def parse_assignments(source: str) -> dict[str, NotebookParameter]:
    """The ``name = literal  # comment`` assignments of a parameters cell, in order."""
    tree = ast.parse(source)
    comments = _comments(source)
    out: dict[str, NotebookParameter] = {}
    for node in tree.body:
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name)):
            continue
        try:
            value = ast.literal_eval(node.value)
        except ValueError:
            value = ast.get_source_segment(source, node.value)
        lines = range(node.lineno, (node.end_lineno or node.lineno) + 1)
        text = " ".join(comments[k] for k in lines if k in comments)
        out[node.targets[0].id] = NotebookParameter(node.targets[0].id, value, text)
    return out


def declared_parameters(notebook: str | os.PathLike, *, papermill: bool = True
                        ) -> dict[str, NotebookParameter]:
    """The parameters a notebook declares, with defaults and comments.

    Names come from ``papermill.inspect_notebook`` (what papermill itself sees); defaults are
    read from the cell as Python literals (papermill gives only their source text), comments
    as written (units in ``[...]``, accepted values quoted). ``papermill=False`` reads the
    cell alone, without that cross-check: inside a notebook's kernel, where importing papermill
    (nbformat, jsonschema and the grammars it compiles at import) would cost seconds of every
    run; the run command and the tests, which import papermill anyway, keep the cross-check.
    """
    path = find_notebook(notebook)
    assigned = parse_assignments(_parameters_cell(json.loads(path.read_text())))
    if not papermill:
        return assigned
    try:
        import papermill as pm
    except ImportError:  # the contract still holds without the notebooks extra
        return assigned
    names = list(pm.inspect_notebook(str(path)))
    missing = [n for n in names if n not in assigned]
    if missing:
        raise ParameterContractError(
            f"{path.name}: papermill sees parameters {missing} that are not literal "
            "assignments of the parameters cell")
    return {n: assigned[n] for n in names}


# --- the checks -------------------------------------------------------------------------------


def check_file_name(argument: str, value) -> str:
    """``value`` if it is a plain file name (no folder, no ``..``), else raise naming
    ``argument``."""
    if not isinstance(value, str) or not _PLAIN_NAME.fullmatch(value):
        raise ParameterContractError(
            f"{argument} must be a plain file name (letters, digits and _ . , = + -, not "
            f"starting with '.', at most 160 characters, no folder), got {value!r}")
    return value


def _closest(name: str, choices) -> str:
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def _yaml_hint(name: str, value: str) -> str:
    return (f"pass it as YAML: with papermill `-y \"{name}: {value}\"` (not -p, which passes "
            f"a string), with the run command `--set \"{name}={value}\"`")


def _check_kind(notebook: str, p: NotebookParameter, value) -> None:
    """Refuse a string where the default is a list, mapping or number (papermill's -p)."""
    default = p.default
    if not isinstance(value, str) or default is None or isinstance(default, str):
        return
    if isinstance(default, bool):
        kind = "true or false"
    elif isinstance(default, int | float):
        kind = "a number"
    elif isinstance(default, list | tuple):
        kind = "a list"
    elif isinstance(default, dict):
        kind = "a mapping"
    else:
        return
    raise ParameterContractError(
        f"{notebook}: parameter {p.name} must be {kind} (default {default!r}), got the string "
        f"{value!r}; {_yaml_hint(p.name, value)}")


def check_parameters(notebook: str | os.PathLike, given: Mapping[str, object], *,
                     declared: Mapping[str, NotebookParameter] | None = None) -> dict:
    """Check the parameters ``given`` to ``notebook`` against what it declares.

    Raises
    ------
    ParameterContractError
        For a name the notebook does not declare (naming the closest declared one), a
        ``run_name`` or figure file stem that is not a plain file name, a ``figure_names`` key
        the notebook does not draw, or a string where a list, mapping or number belongs.

    Returns
    -------
    dict
        ``given``, unchanged (a copy).
    """
    if declared is None:
        declared = declared_parameters(notebook)
    label = Path(notebook).name if str(notebook).endswith(".ipynb") else f"{notebook}.ipynb"
    for name in given:
        if name not in declared:
            raise ParameterContractError(
                f"{label} has no parameter {name!r}{_closest(name, declared)} "
                f"(it declares: {', '.join(declared)})")
    for name, value in given.items():
        _check_kind(label, declared[name], value)
    if "run_name" in given and given["run_name"] is not None:
        check_file_name("run_name", given["run_name"])
    if "figure_names" in given and given["figure_names"] is not None:
        figure_names = given["figure_names"]
        known = declared["figure_names"].default
        if not isinstance(figure_names, Mapping):
            raise ParameterContractError(
                f"{label}: figure_names must be a mapping figure -> file stem, got "
                f"{figure_names!r}")
        for key, stem in figure_names.items():
            if isinstance(known, Mapping) and key not in known:
                raise ParameterContractError(
                    f"{label}: figure_names has no figure {key!r}{_closest(key, known)} "
                    f"(the notebook draws: {', '.join(known)})")
            check_file_name(f"figure_names[{key!r}]", stem)
    return dict(given)


def _injected_names(namespace: Mapping) -> dict[str, object] | None:
    """The names papermill injected in this kernel (its ``# Parameters`` cell), if any."""
    history = namespace.get("In") or namespace.get("_ih") or []
    for source in reversed(history[:-1]):  # the last entry is the cell running the check
        if isinstance(source, str) and source.lstrip().startswith("# Parameters"):
            try:
                return {n: p.default for n, p in parse_assignments(source).items()}
            except SyntaxError:
                return None
    return None


def check_namespace(namespace: Mapping[str, object], notebook: str) -> None:
    """The contract inside a notebook, for runs that bypass the run command and the batch.

    Call it in the cell after the parameters cell with ``globals()``: it refuses the names
    papermill injected that ``notebook`` does not declare, and checks the values of the
    declared ones (``run_name``, ``figure_names``, strings for lists) as
    :func:`check_parameters` does.
    """
    declared = declared_parameters(notebook, papermill=False)  # in the kernel: no papermill
    injected = _injected_names(namespace) or {}
    check_parameters(notebook, injected, declared=declared)
    current = {n: namespace[n] for n in declared if n in namespace}
    check_parameters(notebook, current, declared=declared)
