"""Diffs of mutants, as JSON: ``python mutation_diff.py PATH NAME...`` run in a mutmut directory.

A helper of :mod:`mavts_controller.tools.mutation`, run as a script in the
staging directory because mutmut reads its configuration from the working
directory when imported. Prints ``{name: diff}`` with only the changed lines
(mutmut's own diff of the original and the mutated function).
"""
from __future__ import annotations

import json
import sys


def changed_lines(diff: str) -> str:
    """The ``-``/``+`` lines of a unified diff, without the file headers."""
    return "\n".join(line for line in diff.splitlines()
                     if line[:1] in "+-" and not line.startswith(("+++", "---")))


def main(argv: list[str]) -> int:
    """Print the diffs of ``argv[1:]`` (mutant names) of the source ``argv[0]`` as JSON."""
    from mutmut.mutation.diff_apply import get_diff_for_mutant  # reads ./setup.cfg when imported

    path, names = argv[0], argv[1:]
    print(json.dumps({name: changed_lines(get_diff_for_mutant(name, path=path)) for name in names}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
