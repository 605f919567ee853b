"""Validation errors as users read them: one entry per field, named by its real dotted path.

Pydantic reports a cross-field check (a ``model_validator``) at the location of the model that
runs it, and the spec models start such messages with the field they are about
(``"operation.radial_depth_mm: got 12, expected at most ..."``); the field is moved from the
message into the path. A value that fails every branch of a union is reported once per branch, at
locations that name the branch (``literal['x','y','z']``, ``list[float]``, the tag of a tagged
union): the branch names are dropped and the branches' messages joined. An unknown tag of a
tagged union is reported at the field that holds it, as the choice of the known tags. The CLI and
the API both build their messages here.
"""

from __future__ import annotations

import json
import re
from typing import Any

#: a message that starts with the field it is about: ``name[.name...][/name]: rest``
_LEADING_FIELD = re.compile(r"^(?P<field>[A-Za-z_]\w*(?:\.\w+)*(?:/[A-Za-z_]\w*)*): (?P<rest>.+)$", re.S)
#: a location step that is a field name or a list index (not a union branch)
_FIELD_STEP = re.compile(r"^[A-Za-z_]\w*$")
_MAX_VALUE_CHARS = 120


def _is_branch(step: Any, tags: set[str]) -> bool:
    if isinstance(step, int):
        return False
    return not _FIELD_STEP.match(str(step)) or str(step) in tags


def _shown_value(error: dict) -> tuple[bool, Any]:
    """(show it?, value) of the offending input: a missing field has none, a container only
    when short."""
    got = error.get("input")
    if error.get("type") == "missing" or got is _ABSENT:
        return False, None
    if isinstance(got, (str, int, float, bool, type(None))):
        return True, got
    try:
        text = json.dumps(got)
    except (TypeError, ValueError):
        return True, str(got)[:_MAX_VALUE_CHARS]
    return (len(text) <= _MAX_VALUE_CHARS), got


_ABSENT = object()


def _unknown_tag(error: dict) -> tuple[dict, list[str]]:
    """A tagged union's unknown tag as a choice at the field that holds it (``geometry.kind:
    Input should be 't_bar', 'block' or 'mesh'``), without the discriminator's Python name;
    returns the error and the steps to add to its path."""
    ctx = error.get("ctx") or {}
    tags = [t.strip() for t in str(ctx.get("expected_tags", "")).split(",") if t.strip()]
    choice = tags[0] if len(tags) == 1 else ", ".join(tags[:-1]) + " or " + tags[-1]
    got = error.get("input")
    keys = [k for k, v in got.items() if v == ctx.get("tag")] if isinstance(got, dict) else []
    error = {**error, "msg": f"Input should be {choice}"}
    if len(keys) == 1:
        return {**error, "input": got[keys[0]]}, keys
    return error, []


def _walk(data: Any, steps: list[str]) -> Any:
    """``data[steps[0]][steps[1]]...``, or ``_ABSENT`` where a step is not there (a field left
    to its default, or a message naming several fields, ``a/b``)."""
    for step in steps:
        if not isinstance(data, dict) or step not in data:
            return _ABSENT
        data = data[step]
    return data


def field_errors(errors: list[dict], skip_prefix: tuple[str, ...] = ()) -> list[dict]:
    """Pydantic's ``errors()`` as ``[{"field", "message", "value"?}]``, one per field.

    Parameters
    ----------
    errors : list of dict
        ``ValidationError.errors()`` (or FastAPI's ``RequestValidationError.errors()``).
    skip_prefix : tuple of str
        Leading location steps to drop (the API's ``"body"``).
    """
    # the tags of tagged unions appear as location steps right after the union field; a tag is a
    # known literal value of the discriminator, found in the errors' own context
    tags = {str(t).strip("'") for e in errors for t in str((e.get("ctx") or {}).get("expected_tags", "")).split(", ")
            if t}
    merged: dict[str, dict] = {}
    for e in errors:
        loc = list(e.get("loc", ()))
        if loc[: len(skip_prefix)] == list(skip_prefix):
            loc = loc[len(skip_prefix):]
        branch = any(_is_branch(step, tags) for step in loc)
        path = [str(step) for step in loc if not _is_branch(step, tags)]
        if e.get("type") == "union_tag_invalid":
            e, steps = _unknown_tag(e)
            path += steps
        message = str(e.get("msg", "")).removeprefix("Value error, ")
        m = _LEADING_FIELD.match(message)
        if m and e.get("type") == "value_error":
            named = m["field"].split(".")
            if path and named[0] == path[-1]:  # "machine: ..." raised by the machine itself
                named = named[1:]
            path += named
            message = m["rest"]
            e = {**e, "input": _walk(e.get("input"), named)}
        field = ".".join(path) or "(request)"
        show, value = _shown_value(e)
        entry = merged.get(field)
        if entry is None:
            entry = merged[field] = {"field": field, "message": message, "branches": [message] if branch else []}
            if show:
                entry["value"] = value
        elif branch and message not in entry["branches"]:
            entry["branches"].append(message)
            first, *rest = entry["branches"]
            entry["message"] = first + "".join(f", or {b.removeprefix('Input should be ')}" for b in rest)
        elif message not in entry["message"]:
            entry["message"] += f"; {message}"
    out = []
    for entry in merged.values():
        entry.pop("branches")
        out.append(entry)
    return out


def format_errors(errors: list[dict]) -> str:
    """One line per field: ``path: message (got value)``."""
    lines = []
    for e in errors:
        shown = "value" in e and not e["message"].startswith("got ")
        got = f" (got {json.dumps(e['value'])[:80]})" if shown else ""
        lines.append(f"{e['field']}: {e['message']}{got}")
    return "\n".join(lines)
