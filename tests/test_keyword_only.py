"""Arguments that could be swapped silently are keyword-only (issue 19, item 3).

A parameter dataclass is one whose fields declare a unit and bounds
(:func:`formation_lib.checks.quantity`); every such class of the package, found by walking it,
must refuse positional arguments.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import pytest

import formation_lib
from formation_lib.reference.curves import line
from formation_lib.reference.formation import FormationChange, FormationSpec


def _modules():
    for info in pkgutil.walk_packages(formation_lib.__path__, "formation_lib."):
        if info.name.endswith("__main__"):
            continue
        yield importlib.import_module(info.name)


def _parameter_dataclasses():
    found = {}
    for module in _modules():
        for name, obj in vars(module).items():
            if (inspect.isclass(obj) and dataclasses.is_dataclass(obj)
                    and obj.__module__ == module.__name__ and not name.startswith("_")
                    and any("bounds" in f.metadata for f in dataclasses.fields(obj))):
                found[f"{module.__name__}.{name}"] = obj
    return found


PARAMETER_CLASSES = _parameter_dataclasses()


def test_the_walk_finds_the_three_parameter_dataclasses():
    # the walk must see the classes the issue names, or the test below checks nothing
    names = {cls.__name__ for cls in PARAMETER_CLASSES.values()}
    assert {"RobotParams", "PidGains", "KanayamaGains"} <= names


@pytest.mark.parametrize("qualname", sorted(PARAMETER_CLASSES))
def test_parameter_dataclass_refuses_positional_arguments(qualname):
    cls = PARAMETER_CLASSES[qualname]
    defaults = [f.default for f in dataclasses.fields(cls) if f.init]
    with pytest.raises(TypeError):
        cls(*defaults)
    by_name = {f.name: f.default for f in dataclasses.fields(cls) if f.init}
    assert cls(**by_name) == cls()  # the same values by keyword are accepted


@pytest.mark.parametrize("qualname", sorted(PARAMETER_CLASSES))
def test_every_parameter_field_declares_a_unit_and_bounds(qualname):
    cls = PARAMETER_CLASSES[qualname]
    for f in dataclasses.fields(cls):
        assert f.metadata.get("unit"), f"{qualname}.{f.name} declares no unit"
        assert "bounds" in f.metadata, f"{qualname}.{f.name} declares no bounds"


def test_formation_change_times_are_keyword_only():
    spec = FormationSpec()
    with pytest.raises(TypeError):
        FormationChange(spec, spec, 1.0, 2.0)
    assert FormationChange(spec, spec, t_start=1.0, duration=2.0).duration == 2.0


def test_line_speed_and_heading_are_keyword_only():
    with pytest.raises(TypeError):
        line((0.0, 0.0), 0.5)
    assert float(line((0.0, 0.0), speed=0.7)(0.0).v[0]) == pytest.approx(0.7)


def _study_functions():
    import formation_lib.studies as studies

    for info in pkgutil.walk_packages(studies.__path__, "formation_lib.studies."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if inspect.isfunction(obj) and obj.__module__ == module.__name__ \
                    and not name.startswith("_"):
                yield f"{module.__name__}.{name}", obj


# kept positional on purpose: three arguments of different kinds that cannot be swapped
# unnoticed (a string, a reference object, a tuple), and the report of the PDC design
# notebook, whose source another change owns
POSITIONAL_EXCEPTIONS = {
    "formation_lib.studies.paper_scenario.certification_line": 3,
    "formation_lib.studies.experiments.pdc_report": 4,
}


@pytest.mark.parametrize("qualname,func", sorted(_study_functions()))
def test_study_functions_take_at_most_two_positional_arguments(qualname, func):
    positional = [p for p in inspect.signature(func).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    assert len(positional) <= POSITIONAL_EXCEPTIONS.get(qualname, 2), (
        f"{qualname} takes {[p.name for p in positional]} positionally")
