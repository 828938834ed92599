"""The Python scenario classes are generated from the scenario format's one definition, the Rust
types (their JSON Schema, derived with schemars), by python/tools/gen_scenario.py: the committed
module must be what the generator makes of the installed extension's schema, so a field added
to, renamed in or removed from the Rust side fails here until the module is regenerated."""

from __future__ import annotations

import importlib.util
import inspect
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import jsonschema
import numpy as np
import pytest

import steadyhand as sh
from steadyhand import _scenario_types as types

ROOT = Path(__file__).resolve().parents[2]
GENERATOR = ROOT / "python" / "tools" / "gen_scenario.py"
GENERATED = ROOT / "python" / "steadyhand" / "_scenario_types.py"


def _schema() -> dict[str, Any]:
    schema: dict[str, Any] = json.loads(sh.scenario_schema_json())
    return schema


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("gen_scenario", GENERATOR)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_scenario"] = module  # its dataclasses look themselves up there
    spec.loader.exec_module(module)
    return module


def test_the_committed_classes_are_what_the_generator_makes_of_the_rust_schema() -> None:
    expected = _generator().render(_schema())
    committed = GENERATED.read_text(encoding="utf-8")
    assert committed == expected, (
        "python/steadyhand/_scenario_types.py is out of date with the Rust types: run "
        "`python python/tools/gen_scenario.py`"
    )
    # And the module in use is that file (not an older installed copy).
    assert Path(types.__file__).read_text(encoding="utf-8") == expected


def test_the_generator_command_checks_and_writes(tmp_path: Path) -> None:
    schema_file = tmp_path / "schema.json"
    schema_file.write_text(sh.scenario_schema_json(), encoding="utf-8")
    check = subprocess.run(
        [sys.executable, str(GENERATOR), "--check", "--schema", str(schema_file)],
        capture_output=True, text=True, timeout=60,
    )
    assert check.returncode == 0, check.stderr
    # A field the Rust side gains is a drift the check reports.
    grown = _schema()
    grown["$defs"]["MassDamperParams"]["properties"]["stiffness"] = {"type": "number"}
    schema_file.write_text(json.dumps(grown), encoding="utf-8")
    drift = subprocess.run(
        [sys.executable, str(GENERATOR), "--check", "--schema", str(schema_file)],
        capture_output=True, text=True, timeout=60,
    )
    assert drift.returncode == 1 and "out of date" in drift.stderr


def test_a_field_added_to_the_schema_becomes_a_typed_coerced_property(tmp_path: Path) -> None:
    grown = _schema()
    grown["$defs"]["MassDamperParams"]["properties"]["stiffness"] = {
        "description": "A spring to ground K (N/m).",
        "type": "number",
        "default": 0.0,
    }
    path = tmp_path / "grown_types.py"
    code = _generator().render(grown).replace("from ._scenario_base", "from steadyhand._scenario_base")
    path.write_text(code, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("grown_types", path)
    assert spec is not None and spec.loader is not None
    grown_types = importlib.util.module_from_spec(spec)
    sys.modules["grown_types"] = grown_types
    try:
        spec.loader.exec_module(grown_types)
    finally:
        del sys.modules["grown_types"]
    cls = grown_types.MassDamper
    m = cls(0.2, 3.0)
    assert m.stiffness == 0.0 and m.to_dict() == {"mass": 0.2, "friction": 3.0, "stiffness": 0.0}
    m.stiffness = 50
    assert m.stiffness == 50.0 and isinstance(m.stiffness, float)
    with pytest.raises(TypeError, match="MassDamper.stiffness must be a number"):
        m.stiffness = "stiff"
    assert cls.stiffness.__doc__ == "A spring to ground K (N/m)."
    assert inspect.signature(cls).parameters["stiffness"].default == 0.0


def _classes() -> dict[str, type[Any]]:
    return {
        n: c
        for n, c in vars(types).items()
        if isinstance(c, type) and issubclass(c, types._Node) and c.__module__ == types.__name__
    }


def _table_of(schema: dict[str, Any], cls: type[Any]) -> dict[str, Any]:
    """The schema of the table (or the kind of a tagged table) ``cls`` was generated from."""
    table = schema if cls._TABLE == "Scenario" else schema["$defs"][cls._TABLE]
    if cls._KIND is None:
        return table  # type: ignore[no-any-return]
    return next(v for v in table["oneOf"] if v["properties"]["kind"]["const"] == cls._KIND)


def test_every_table_and_kind_of_the_schema_has_a_class_with_exactly_its_fields() -> None:
    schema = _schema()
    classes = _classes()
    covered = set()
    for cls in classes.values():
        table = _table_of(schema, cls)
        assert set(cls._fields()) == set(table.get("properties", {})) - {"kind"}, cls.__name__
        covered.add((cls._TABLE, cls._KIND))
    expected = set()
    for name, table in [("Scenario", schema), *schema["$defs"].items()]:
        for v in table.get("oneOf", [table]):
            if v.get("type") == "object":  # (a string enum, Motion, is a Literal)
                expected.add((name, v["properties"]["kind"]["const"] if "kind" in v.get("properties", {}) else None))
    assert covered == expected


def test_python_constructors_need_no_more_than_the_format_requires() -> None:
    schema = _schema()
    for name, cls in _classes().items():
        if name == "_ScenarioFields":
            continue
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        required = {p.name for p in params if p.default is inspect.Parameter.empty}
        assert required <= set(_table_of(schema, cls).get("required", [])), name


def test_generated_classes_keep_the_ergonomics() -> None:
    s = sh.Scenario.preset("fig4")
    s.delays.tau1 = 0.5
    assert s.delays.tau1 == sh.ConstantDelay(0.5)
    s.delays.tau2 = np.full(s.steps, 0.25)
    assert isinstance(s.delays.tau2, sh.PerStepDelay) and s.delays.tau2.dt is None
    s.set_force(np.ones(s.steps))
    assert isinstance(s.operator, sh.ForceOperator)
    assert isinstance(s.operator.signal, sh.SampledSignal)
    s.environment = {"coupling": {"stiffness": 500.0, "damping": 5.0}, "probe": {"mass": 0.02, "damping": 0.5}}
    assert s.environment.coupling == sh.Coupling(500.0, 5.0) and s.environment.walls == []
    # Optional tables are classes too, built from dicts and defaulted field by field.
    s.baselines = {"smith": {"delay_estimate": 1.25}}
    assert isinstance(s.baselines, sh.Baselines) and s.baselines.smith.delay_estimate == 1.25
    assert s.baselines.tdpa.max_power == 100.0
    push = sh.Scenario.preset("shared-push")
    assert isinstance(push.world, sh.RigidWorld)
    assert push.world.solver.iterations == 8 and push.world.bodies[0].shape.kind == "ground"
    with pytest.raises(sh.Error, match=r"Body.motion must be one of 'static', 'dynamic'"):
        push.world.bodies[0].motion = "floating"  # type: ignore[assignment]
    with pytest.raises(sh.Error, match="unknown shape kind 'cone'"):
        push.world.bodies[0].shape = {"kind": "cone"}
    assert sh.Scenario.from_toml(push.to_toml()) == push


def test_the_schema_is_public_and_validates_every_preset() -> None:
    schema = sh.Scenario.json_schema()
    assert schema == _schema() and schema["title"] == "Scenario"
    validator = jsonschema.Draft202012Validator(schema)
    for name in sh.presets():
        validator.validate(sh.Scenario.preset(name).normalized().to_dict())
    # And it refuses what the core refuses structurally: an unknown field.
    bad = sh.Scenario.preset("fig4").to_dict()
    bad["device"]["weight"] = 1.0
    assert not validator.is_valid(bad)
