"""The Python scenario classes hold exactly the fields of the scenario format, whose one
definition is the Rust types (their JSON Schema, derived with schemars): a field added to,
renamed in or removed from the Rust side fails here until the Python class follows."""

from __future__ import annotations

import inspect
import json
from typing import Any

import pytest

import steadyhand as sh
from steadyhand import _scenario as scn


def _schema() -> dict[str, Any]:
    schema: dict[str, Any] = json.loads(sh.scenario_schema_json())
    return schema


def _resolve(schema: dict[str, Any], node: dict[str, Any]) -> dict[str, Any]:
    ref = node.get("$ref")
    if ref is None:
        return node
    name = ref.removeprefix("#/$defs/")
    return _resolve(schema, schema["$defs"][name])


def _object(schema: dict[str, Any], name: str) -> dict[str, Any]:
    return _resolve(schema, schema["$defs"][name]) if name != "Scenario" else schema


def _variants(schema: dict[str, Any], name: str) -> dict[str, dict[str, Any]]:
    """A tagged enum's variants by their `kind`."""
    out = {}
    for v in _object(schema, name)["oneOf"]:
        out[v["properties"]["kind"]["const"]] = v
    return out


def _python_fields(cls: type[Any]) -> set[str]:
    return set(cls._fields())


def _python_required(cls: type[Any]) -> set[str]:
    """The arguments a Python constructor cannot do without."""
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    return {p.name for p in params if p.default is inspect.Parameter.empty}


PLAIN = {
    "MassDamperParams": scn.MassDamper,
    "CouplingParams": scn.Coupling,
    "ProbeParams": scn.Probe,
    "WallParams": scn.Wall,
    "EnvironmentConfig": scn.Environment,
    "Delays": scn.Delays,
    "UserConfig": scn.User,
    "Scenario": scn.Scenario,
}
TAGGED = {
    "DelayProfile": scn._DELAY_KINDS,
    "Signal": scn._SIGNAL_KINDS,
    "OperatorConfig": scn._OPERATOR_KINDS,
}


@pytest.mark.parametrize("rust", sorted(PLAIN))
def test_a_plain_table_has_the_rust_types_fields(rust: str) -> None:
    obj = _object(_schema(), rust)
    cls = PLAIN[rust]
    assert _python_fields(cls) == set(obj["properties"]), cls.__name__
    # Python may default more than the file format does (an Environment's coupling), never
    # demand what the format lets out.
    assert _python_required(cls) <= set(obj.get("required", [])), f"{cls.__name__}: required"


@pytest.mark.parametrize("rust", sorted(TAGGED))
def test_a_tagged_table_has_the_rust_types_kinds_and_each_kinds_fields(rust: str) -> None:
    variants = _variants(_schema(), rust)
    kinds = TAGGED[rust]
    assert set(kinds) == set(variants), f"{rust}: kinds"
    for kind, cls in kinds.items():
        schema_fields = set(variants[kind]["properties"]) - {"kind"}
        assert _python_fields(cls) == schema_fields, f"{rust} kind {kind!r}"
        assert _python_required(cls) <= set(variants[kind]["required"]), f"{rust} {kind!r}"
        assert cls._KIND == kind


def test_the_schema_is_public_and_validates_every_preset() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = sh.Scenario.json_schema()
    assert schema == _schema() and schema["title"] == "Scenario"
    validator = jsonschema.Draft202012Validator(schema)
    for name in sh.presets():
        validator.validate(sh.Scenario.preset(name).normalized().to_dict())
    # And it refuses what the core refuses structurally: an unknown field.
    bad = sh.Scenario.preset("fig4").to_dict()
    bad["device"]["weight"] = 1.0
    assert not validator.is_valid(bad)
