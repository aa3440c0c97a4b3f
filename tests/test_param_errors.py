"""Parameter errors name the fields of the union member the input chose."""

from dataclasses import dataclass
from typing import Literal

import pytest
from pydantic import TypeAdapter, ValidationError

from app.services.param_errors import field_errors


@dataclass
class AlphaThing:
    kind: Literal["a"]
    mode: Literal["x", "y"]


@dataclass
class BetaThing:
    kind: Literal["b"]
    size: int


@dataclass
class Params:
    items: list[AlphaThing | BetaThing]
    tol: dict[str, float]


@pytest.mark.parametrize(
    ("params", "errors"),
    [
        # the chosen member's other Literal failed too: still told by kind
        ({"items": [{"kind": "a", "mode": "z"}], "tol": {}}, {"items.0.mode": "'x' or 'y'"}),
        ({"items": [{"kind": "c"}], "tol": {}}, {"items.0.kind": "'a' or 'b'"}),
        ({"items": [{"kind": "b"}], "tol": {}}, {"items.0.size": "required"}),
        # a dict key that looks like a class name is a key, not a union member
        ({"items": [], "tol": {"BoreHole": "x"}}, {"tol.BoreHole": "valid number"}),
    ],
)
def test_union_errors_are_told_for_the_member_chosen(params: dict, errors: dict) -> None:
    with pytest.raises(ValidationError) as exc:
        TypeAdapter(Params).validate_python(params)
    got = {e["field"]: e["message"] for e in field_errors(exc.value)}
    assert set(got) == set(errors), got
    for field, says in errors.items():
        assert says in got[field]
