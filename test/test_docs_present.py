"""Docs, docstrings, comments and YAML comments state the present.

No issue numbers, no times of day (hh:mm), no team roles (a role name followed by "engineer") and no "History" headings: the story of a change lives in git log. The scan reads Markdown
whole, Python docstrings and comments (not code or test data: slices like
``x[12:15]`` and candump timestamps are no times of day) and the comments of
YAML files.
"""
from __future__ import annotations

import ast
import io
import os
import re
import tokenize
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SKIP_DIRS = {".venv", "ros2_ws", "runs", ".git", ".cache", "build", "install", "log"}

ISSUE = re.compile(r"\bissues?\s*#?\s*\d+", re.I)
# hh:mm as a time of day: not part of a slice, a longer number, a timestamp or a ratio chain.
TIME_OF_DAY = re.compile(r"(?<![\w\[:.#/-])(?:[01]?\d|2[0-3]):[0-5]\d(?![\w:\]]|\.\d)")
# Who did what: the team's roles (a user persona such as "a controls engineer" is not one).
TEAM_ROLE = re.compile(r"\b(?:NMPC|model|plant|HIL|Swarmlink|test|CAN)[ -]engineer'?s?\b", re.I)
HISTORY_HEADING = re.compile(r"^[ \t]*#+[ \t]*history\b|^[ \t]*history[ \t]*\n[ \t]*-{3,}", re.I | re.M)


def project_files(*suffixes: str) -> list[Path]:
    """The project's files ending in ``suffixes``, outside virtual env, workspace and run output."""
    found = []
    for folder, dirs, files in os.walk(REPO):
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS]
        found += [Path(folder, f) for f in files if f.endswith(suffixes)]
    return sorted(found)


def python_prose(source: str) -> list[tuple[int, str]]:
    """(line, text) of every docstring and comment of a Python source."""
    found = []
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc is not None:
                found.append((node.body[0].lineno, doc))
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            found.append((token.start[0], token.string))
    return found


def yaml_comments(text: str) -> list[tuple[int, str]]:
    """(line, text) of the comments of a YAML file (``#`` at a line's start or after a space)."""
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        match = re.search(r"(^|\s)#(.*)$", line)
        if match:
            found.append((number, match.group(2)))
    return found


def offences(text: str) -> list[tuple[int, str]]:
    """(line within ``text``, match) of what tells history: issue numbers, times of day, team roles, History."""
    return sorted((text.count("\n", 0, m.start()), m.group(0))
                  for pattern in (ISSUE, TIME_OF_DAY, TEAM_ROLE, HISTORY_HEADING) for m in pattern.finditer(text))


def hits(text: str) -> list[str]:
    return [hit for _, hit in offences(text)]


def prose_of_the_project() -> list[tuple[str, int, str]]:
    items = []
    for path in project_files(".md"):
        items.append((str(path.relative_to(REPO)), 1, path.read_text()))
    for path in project_files(".py"):
        items += [(str(path.relative_to(REPO)), n, text) for n, text in python_prose(path.read_text())]
    for path in project_files(".yaml", ".yml"):
        items += [(str(path.relative_to(REPO)), n, text) for n, text in yaml_comments(path.read_text())]
    return items


@pytest.mark.parametrize("text, expected", [
    ("the controller of 14:45 refused it", ["14:45"]),
    ("see issue 3 for the measurement", ["issue 3"]),
    ("fixed in Issue #12", ["Issue #12"]),
    ("# History (morning)\n", ["# History"]),
    ("History\n-------\n", ["History\n-------"]),
    ("x[12:15] and x[0:3]", []),
    ("(1702483200.123456) vcan0 10F#0011", []),
    ("12:34:56.789 a log time stamp", []),
    ("the history of the rotor speeds (HistoryPolicy.KEEP_LAST)", []),
    ("a 3:1 ratio of 1.5:2 and the key tube.position_m:", []),
    ("owned and tuned by the NMPC engineer", ["NMPC engineer"]),
    ("the model engineer's modules", ["model engineer's"]),
    ("the margins a controls engineer watches", []),
])
def test_the_patterns_catch_history_and_spare_look_alikes(text, expected):
    assert hits(text) == expected


def test_python_prose_is_docstrings_and_comments_only():
    source = 'def f(x):\n    """Since 14:45."""\n    y = x[10:20]  # issue 4\n    return "12:30"\n'
    assert sorted(hits(" ".join(t for _, t in python_prose(source)))) == ["14:45", "issue 4"]


def test_no_doc_docstring_or_comment_tells_history():
    found = [f"{path}:{line + offset}: {hit!r}" for path, line, text in prose_of_the_project()
             for offset, hit in offences(text)]
    assert not found, "history belongs in git log:\n" + "\n".join(found)
