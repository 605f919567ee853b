"""Problems found while reading a campaign, collected rather than raised one at a time.

A campaign is checked as a whole: every file is read and every problem is recorded with the file,
the line (data files) or the JSON path (``campaign.json``) and what was expected. Only when the list
is empty is anything returned, so nothing is ever half-imported.
"""

from __future__ import annotations

import bisect
import json
import re
from dataclasses import dataclass, replace

from ..errors import InvalidInputError


@dataclass(frozen=True)
class Problem:
    """One problem of a campaign.

    Parameters
    ----------
    file : str
        Path of the file inside the campaign (``"campaign.json"``, ``"frf/tcp_xx.csv"``).
    where : str
        Line (``"line 12"``), JSON path (``"cuts[3].axial_depth_mm"``) or ``""`` for the whole file.
    message : str
        What is wrong and what was expected.
    line : int or None
        For a JSON path: the line of ``campaign.json`` holding the offending key (or, for a
        missing key, the object that lacks it); None when unknown.
    """

    file: str
    where: str
    message: str
    line: int | None = None

    def __str__(self) -> str:
        details = []
        if self.line is not None and not self.where.startswith("line "):
            details.append(f"line {self.line}")
        if self.where:
            details.append(self.where)
        loc = f"{self.file}: {', '.join(details)}" if details else self.file
        return f"{loc}: {self.message}"


class CampaignError(InvalidInputError):
    """A campaign that cannot be imported; ``problems`` lists every problem found.

    Parameters
    ----------
    problems : list of Problem
        Every problem, in the order the files were read.
    """

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        first = self.problems[0] if self.problems else Problem("campaign", "", "invalid")
        super().__init__(
            f"{first.file}" + (f" {first.where}" if first.where else ""),
            f"{len(self.problems)} problem(s)",
            "a valid millstab.campaign/1",
        )

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.problems)


class FileProblems(Exception):
    """Raised by a single-file reader with every problem of that file."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


# ------------------------------------------------------------------------- JSON path -> line
_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|[{}\[\],:]|[^\s{}\[\],:"]+')
_PATH_PART = re.compile(r"\[(\d+)\]|\.?([^.\[\]]+)")


def json_line_index(text: str) -> dict[tuple, int]:
    """Line (1-based) of every member key and array element of a valid JSON document.

    Parameters
    ----------
    text : str
        A JSON document that :func:`json.loads` accepts.

    Returns
    -------
    dict of tuple to int
        Path (keys and indices, as pydantic's ``loc``) to the line where that member's key, or
        that element's value, starts; ``()`` maps to the document's first line.
    """
    newlines = [m.start() for m in re.finditer("\n", text)]
    index: dict[tuple, int] = {}
    # stack entries: [path, is_object, next array index, pending key]
    stack: list[list] = []
    expect_key = False

    def line_at(pos: int) -> int:
        return bisect.bisect_right(newlines, pos) + 1

    def value_path(pos: int) -> tuple:
        if not stack:
            index.setdefault((), line_at(pos))
            return ()
        top = stack[-1]
        if top[1]:
            return top[0] + (top[3],)
        path = top[0] + (top[2],)
        index.setdefault(path, line_at(pos))
        return path

    for m in _TOKEN.finditer(text):
        tok = m.group()
        if tok in ("{", "["):
            stack.append([value_path(m.start()), tok == "{", 0, None])
            expect_key = tok == "{"
        elif tok in ("}", "]"):
            stack.pop()
            expect_key = False
        elif tok == ",":
            if stack and stack[-1][1]:
                expect_key = True
            elif stack:
                stack[-1][2] += 1
        elif tok == ":":
            expect_key = False
        elif expect_key:
            key = json.loads(tok)
            stack[-1][3] = key
            index.setdefault(stack[-1][0] + (key,), line_at(m.start()))
            expect_key = False
        else:
            value_path(m.start())
    return index


def parse_json_path(path: str) -> tuple:
    """``"cuts[3].signals.file"`` -> ``("cuts", 3, "signals", "file")``."""
    out: list = []
    for m in _PATH_PART.finditer(path):
        out.append(int(m.group(1)) if m.group(1) is not None else m.group(2))
    return tuple(out)


def line_of(index: dict[tuple, int], loc: tuple) -> int | None:
    """Line of the deepest prefix of ``loc`` present in ``index`` (a missing key: its object)."""
    for k in range(len(loc), -1, -1):
        line = index.get(tuple(loc[:k]))
        if line is not None:
            return line
    return None


def with_lines(problems: list[Problem], file: str, text: str) -> list[Problem]:
    """``problems`` with the line of each JSON-path problem of ``file`` filled in from ``text``."""
    todo = [p for p in problems
            if p.file == file and p.line is None and p.where and not p.where.startswith(("line ", "("))]
    if not todo:
        return problems
    index = json_line_index(text)
    out = []
    for p in problems:
        if p in todo:
            p = replace(p, line=line_of(index, parse_json_path(p.where)))
        out.append(p)
    return out
