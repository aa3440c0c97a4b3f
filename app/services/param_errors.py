"""Parameter validation errors a person can act on.

Pydantic reports a value that fails a union (a planar region: rectangle or annulus) once per
member, each under the member's class name. A member whose tag field (a Literal such as
``shape``) the input did not choose is noise: only the chosen member's errors are kept, and an
input that chose none gets one error naming the tags it may choose. An item that failed also
makes its tuple look short ("at least 1 item"): that consequence is dropped too.
"""

import re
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


CLASS_NAME = re.compile(r"^[A-Z][a-z]+(?:[A-Z][a-z]+)+$")  # RectangleRegion, not Bore1 or R_cam


def _member_at(loc: Loc) -> int | None:
    """Where a union member's class name may stand in ``loc``."""
    return next((i for i, p in enumerate(loc) if isinstance(p, str) and CLASS_NAME.match(p)), None)


def _refuses(e: ErrorDetails, at: int, field: str) -> bool:
    return e["type"] == "literal_error" and e["loc"][at:] == (field,)


def _tag_field(prefix: Loc, members: dict[str, list[ErrorDetails]]) -> str | None:
    """The Literal field the union's members are told apart by: one whose value all members
    but at most one refused (the one the input chose). Where two fields qualify (another
    Literal of the chosen member failed too), the one that leaves the members the input fits
    best: the fewest errors."""
    at = len(prefix) + 1
    candidates = {
        str(e["loc"][-1])
        for errs in members.values()
        for e in errs
        if e["type"] == "literal_error" and len(e["loc"]) == at + 1
    }

    def refusing(field: str) -> list[str]:
        return [n for n, errs in members.items() if any(_refuses(e, at, field) for e in errs)]

    def left(field: str) -> int:
        return sum(len(errs) for n, errs in members.items() if n not in refusing(field))

    qualified = [f for f in sorted(candidates) if len(refusing(f)) >= len(members) - 1]
    return min(qualified, key=left) if qualified else None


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
        tag = _tag_field(prefix, members) if len(members) > 1 else None
        if tag is None:  # one member, or no tag: every error as pydantic gave it
            out += [(e["loc"], e["msg"]) for errs in members.values() for e in errs]
            continue

        at = len(prefix) + 1
        chosen = [n for n, errs in members.items() if not any(_refuses(e, at, tag) for e in errs)]
        if not chosen:  # the tag names no member
            tags = [e for errs in members.values() for e in errs if _refuses(e, at, tag)]
            expected = " or ".join(str((e.get("ctx") or {}).get("expected", "?")) for e in tags)
            out.append(((*prefix, tag), f"Input should be {expected}"))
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
