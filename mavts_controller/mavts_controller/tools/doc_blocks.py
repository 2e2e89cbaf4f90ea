"""``scripts/mavts docs [--check] [FILE ...]``: regenerate the generated blocks of the docs.

A doc cites a figure of the model report or of a benchmark only inside a
block between two markers; this module writes the block's body from the code
(model report) or from the benchmark's ``--json`` output kept next to the doc,
so that no doc disagrees with ``scripts/mavts model``::

    <!-- generated: model paper_6quad tube.position_m tube.attitude_error -->
    (table written by model_report.markdown_table)
    <!-- end generated -->

    <!-- generated: bench docs/results/bench_mpc.json -->
    (table of the benchmark's figures: value, unit, target)
    <!-- end generated -->

The kinds are ``model CONFIG KEY...`` (dotted keys of ``model_report``; see
``model_report.LABELS``), ``bench FILE`` (a path relative to the repository
root), ``campaign FILE`` (a campaign's ``summary.json`` kept in the repository:
every tube per T_a), ``record FILE`` (the same file against the paper's record), ``compare FILE`` (a
``scripts/mavts compare`` result) and ``guarantee CONFIG FILE`` (design, worst-case and measured
tube side by side; ``guarantee_table``). ``--check`` writes nothing and exits 1 naming every stale block; without
FILE every ``*.md`` of the repository is visited. The node parameter tables
have their own generator (``mavts_controller.nodes.node_param_docs``, it needs
the ROS environment); ``scripts/mavts docs`` runs it too unless ``--no-nodes``.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable

from mavts_controller.tools import guarantee_table, model_report

REPO = Path(__file__).resolve().parents[3]
END = "<!-- end generated -->"
BLOCK = re.compile(r"(<!-- generated: (?P<spec>[^>]*?) -->\n)(?P<body>.*?)(" + re.escape(END) + ")", re.S)
SKIP_DIRS = {".venv", "ros2_ws", "runs", ".git", ".cache", "node_modules"}
NODE_DOC = "docs/nodes.md"


def repo_docs(root: Path = REPO) -> list[Path]:
    """Every ``*.md`` of the repository outside virtual env, workspace and run output."""
    found = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS]
        found += [Path(folder, f) for f in files if f.endswith(".md")]
    return sorted(found)


class Renderer:
    """Renders block bodies; caches one model report per airframe."""

    def __init__(self, root: Path = REPO) -> None:
        self.root = root
        self._reports: dict[str, dict[str, Any]] = {}
        self._kinds: dict[str, Callable[[list[str]], str]] = {"model": self.model, "bench": self.bench,
                                                              "campaign": self.campaign, "record": self.record,
                                                              "compare": self.compare,
                                                              "guarantee": self.guarantee}

    def render(self, spec: str) -> str:
        """The body for a marker's ``spec`` (``kind args...``); ValueError for a bad spec."""
        kind, *args = spec.split()
        if kind not in self._kinds:
            raise ValueError(f"generated block kind '{kind}' unknown; known: {sorted(self._kinds)}")
        return self._kinds[kind](args)

    def model(self, args: list[str]) -> str:
        """``model CONFIG KEY...``: the model report's figures at those keys."""
        if len(args) < 2:
            raise ValueError(f"a model block needs 'model CONFIG KEY...', got {args}")
        config, keys = args[0], args[1:]
        if config not in self._reports:
            self._reports[config] = model_report.build_report(config)
        try:
            table = model_report.markdown_table(self._reports[config], keys)
        except KeyError as exc:
            raise ValueError(str(exc.args[0])) from exc
        return f"{table}\n(`scripts/mavts model --config {config}`; regenerate with `scripts/mavts docs`)\n"

    def _json(self, kind: str, name: str) -> dict[str, Any]:
        path = self.root / name
        if not path.is_file():
            raise ValueError(f"{kind} block: no file {name}")
        return json.loads(path.read_text())

    def _file_table(self, kind: str, args: list[str], table) -> str:
        """``KIND FILE``: ``table`` of the JSON file, with where it came from."""
        if len(args) != 1:
            raise ValueError(f"a {kind} block needs '{kind} FILE', got {args}")
        return f"{table(self._json(kind, args[0]))}\n(from `{args[0]}`; regenerate with `scripts/mavts docs`)\n"

    def campaign(self, args: list[str]) -> str:
        """``campaign FILE``: every tube per T_a of a campaign summary."""
        return self._file_table("campaign", args, guarantee_table.campaign_table)

    def record(self, args: list[str]) -> str:
        """``record FILE``: a campaign summary against the paper's record, with its wall time."""
        return self._file_table("record", args, guarantee_table.record_table)

    def compare(self, args: list[str]) -> str:
        """``compare FILE``: a ``scripts/mavts compare`` result, one column per controller."""
        return self._file_table("compare", args, guarantee_table.compare_table)

    def guarantee(self, args: list[str]) -> str:
        """``guarantee CONFIG FILE``: design, worst-case and measured tube of a campaign summary."""
        if len(args) != 2:
            raise ValueError(f"a guarantee block needs 'guarantee CONFIG FILE', got {args}")
        table = guarantee_table.guarantee_table(args[0], self._json("guarantee", args[1]))
        return f"{table}\n(`scripts/mavts model --config {args[0]}` and `{args[1]}`; regenerate with " \
               "`scripts/mavts docs`)\n"

    def bench(self, args: list[str]) -> str:
        """``bench FILE``: the figures of a benchmark's ``--json`` output (with every run's, when repeated)."""
        if len(args) != 1:
            raise ValueError(f"a bench block needs 'bench FILE', got {args}")
        doc = self._json("bench", args[0])
        if any("runs" in fig for fig in doc["figures"].values()):  # repeated: the median and every run
            lines = ["| figure | median | runs | unit | target |", "| --- | --- | --- | --- | --- |"]
            for name, fig in doc["figures"].items():
                runs = ", ".join(_number(v) for v in fig.get("runs", []))
                lines.append(f"| `{name}` | {_number(fig['value'])} | {runs} | {fig.get('unit', '')} "
                             f"| {fig.get('target', '')} |")
        else:
            lines = ["| figure | measured | unit | target |", "| --- | --- | --- | --- |"]
            for name, fig in doc["figures"].items():
                lines.append(f"| `{name}` | {_number(fig['value'])} | {fig.get('unit', '')} | {fig.get('target', '')} |")
        setting = {k: v for k, v in doc.items() if not isinstance(v, (dict, list))}
        details = {k: v for section in ("extra", "details") for k, v in doc.get(section, {}).items()
                   if not isinstance(v, (dict, list))}
        text = "\n".join(lines) + f"\n\nFrom `{args[0]}`"
        text += "".join(f", {k} {_number(v)}" for k, v in setting.items()) + ".\n"
        if details:
            text += "Details: " + ", ".join(f"{k} {_number(v)}" for k, v in details.items()) + ".\n"
        return text


def _number(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def updated(text: str, renderer: Renderer) -> str:
    """``text`` with every generated block's body rendered anew."""
    return BLOCK.sub(lambda m: m.group(1) + renderer.render(m.group("spec")) + m.group(4), text)


def stale_blocks(text: str, renderer: Renderer) -> list[str]:
    """Specs of the blocks whose body differs from what the code gives now."""
    return [m.group("spec") for m in BLOCK.finditer(text) if m.group("body") != renderer.render(m.group("spec"))]


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see module docstring)."""
    parser = argparse.ArgumentParser(prog="mavts docs", description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path, help="docs to visit (default: every *.md of the repository)")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a block is stale")
    parser.add_argument("--no-nodes", action="store_true", help="skip the node parameter tables")
    args = parser.parse_args(argv)
    renderer = Renderer()
    stale = []
    for path in args.files or repo_docs():
        text = path.read_text(encoding="utf-8")
        try:
            if args.check:
                stale += [f"{path}: {spec}" for spec in stale_blocks(text, renderer)]
            elif (new := updated(text, renderer)) != text:
                path.write_text(new, encoding="utf-8")
                print(f"updated {path}")
        except ValueError as exc:
            print(f"error: {path}: {exc}", file=sys.stderr)
            return 2
    if not args.no_nodes:
        node_args = ["--check"] if args.check else []
        proc = subprocess.run([sys.executable, "-m", "mavts_controller.nodes.node_param_docs", *node_args,
                               "--write", str(REPO / NODE_DOC)], check=False)
        if proc.returncode:
            stale.append(f"{NODE_DOC}: node parameters")
    for item in stale:
        print(f"stale: {item}", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
