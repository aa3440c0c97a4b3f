"""Parameter validation errors a person can act on.

Pydantic reports a value that fails a union (a planar region: rectangle or annulus) once per
member, each under the member's class name. A member whose tag field (a Literal such as
``shape``) the input did not choose is noise: only the chosen member's errors are kept, and an
input that chose none gets one error naming the tags it may choose. An item that failed also
makes its tuple look short ("at least 1 item"): that consequence is dropped too.
"""

from collections import defaultdict

from pydantic import ValidationError
from pydantic_core import ErrorDetails

Loc = tuple[int | str, ...]


def field_errors(exc: ValidationError) -> list[dict[str, str]]:
    """[{"field": "regions.0.size_mm", "message": "Field required"}, ...]."""
    errors = _without_consequences(_chosen_members(exc.errors(include_url=False)))
    return [
        {"field": ".".join(str(p) for p in loc) or "params", "message": msg} for loc, msg in errors
    ]


def _member_at(loc: Loc) -> int | None:
    """Where a union member's class name stands in ``loc`` (field names are lower case)."""
    return next((i for i, p in enumerate(loc) if isinstance(p, str) and p[:1].isupper()), None)


def _chosen_members(errors: list[ErrorDetails]) -> list[tuple[Loc, str]]:
    by_union: dict[Loc, dict[str, list[ErrorDetails]]] = defaultdict(lambda: defaultdict(list))
    out: list[tuple[Loc, str]] = []
    for e in errors:
        i = _member_at(e["loc"])
        if i is None:
            out.append((e["loc"], e["msg"]))
        else:
            by_union[e["loc"][:i]][str(e["loc"][i])].append(e)
    for prefix, members in by_union.items():
        tag_errors = {
            name: [
                e for e in errs if e["type"] == "literal_error" and len(e["loc"]) == len(prefix) + 2
            ]
            for name, errs in members.items()
        }
        chosen = [name for name in members if not tag_errors[name]]
        if not chosen:  # the tag names no member
            tags = [e for errs in tag_errors.values() for e in errs]
            expected = " or ".join(str(e.get("ctx", {}).get("expected", "?")) for e in tags)
            out.append(((*prefix, tags[0]["loc"][-1]), f"Input should be {expected}"))
            continue
        for name in chosen:
            for e in members[name]:
                rest = e["loc"][len(prefix) + 1 :]
                loc = (*prefix, *rest) if len(chosen) == 1 else (*prefix, f"({name})", *rest)
                out.append((loc, e["msg"]))
    return out


def _without_consequences(errors: list[tuple[Loc, str]]) -> list[tuple[Loc, str]]:
    """Drop a container's length error where one of its items failed."""
    locs = [loc for loc, _ in errors]

    def is_consequence(loc: Loc, msg: str) -> bool:
        return "should have at least" in msg and any(
            len(other) > len(loc) and other[: len(loc)] == loc for other in locs
        )

    return [(loc, msg) for loc, msg in errors if not is_consequence(loc, msg)]
