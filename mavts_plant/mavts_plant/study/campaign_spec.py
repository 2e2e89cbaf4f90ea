"""What a campaign runs: its inputs, its ``--set`` sweeps, its trials and the manifest that pins them.

A campaign is fully defined by a :class:`CampaignSpec` (airframe and scenario documents after
the ``--set`` overrides, controller, T_a values, seeds, plant options). The spec is written to
``DIR/campaign.json``; a later run into the same ``DIR`` must bring the same spec, so finished
trials can be trusted and skipped. Trials are identified by a readable id (T_a, swept values,
seed) that is also their file name under ``DIR/trials/``.
"""
from __future__ import annotations

import copy
import hashlib
import importlib.resources
import itertools
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

MANIFEST_FILE = "campaign.json"
MANIFEST_VERSION = 1
# Keys that name a document or that have their own option: a --set on them is refused.
_RESERVED = {("scenario", "name"): "the scenario's name identifies it",
             ("airframe", "name"): "the airframe's name identifies it",
             ("airframe", "vehicle.actuator_time_constant_s"): "T_a is swept with --actuator-tau"}
_SAFE_ID = re.compile(r"[^A-Za-z0-9._=+-]")


def load_document(kind: str, name_or_path: str) -> dict[str, Any]:
    """The parsed YAML of an airframe or a scenario (packaged name or file path), or ValueError."""
    if kind == "airframe":
        from mavts_controller.airframe import AIRFRAME_NAMES as names
        package, folder = "mavts_controller", "airframes"
    else:
        from mavts_plant.scenario import SCENARIO_NAMES as names
        package, folder = "mavts_plant", "scenarios"
    if name_or_path in names:
        text = importlib.resources.files(package).joinpath(folder, f"{name_or_path}.yaml").read_text()
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(f"{kind} {name_or_path!r} is neither one of {list(names)} nor a file")
        text = path.read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{kind} {name_or_path}: malformed YAML: {exc}") from None
    if not isinstance(data, Mapping):
        raise ValueError(f"{kind} {name_or_path}: top level must be a mapping")
    return dict(data)


def build_inputs(airframe_data: Mapping[str, Any], scenario_data: Mapping[str, Any], config: str, scenario: str):
    """(airframe, scenario) from their documents, as ``load_airframe``/``load_scenario`` build them."""
    from mavts_controller.airframe import airframe_from_dict

    from mavts_plant.scenario import scenario_from_dict

    return airframe_from_dict(airframe_data, config), scenario_from_dict(scenario_data, scenario)


def split_values(text: str) -> list[str]:
    """``"0.5,1,[1,2,3]"`` -> ``["0.5", "1", "[1,2,3]"]``: commas inside brackets belong to a value."""
    items, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += {"[": 1, "]": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [s.strip() for s in items]


@dataclass(frozen=True)
class Sweep:
    """One ``--set``: the document (``scenario`` or ``airframe``), the key path in it, the values."""

    document: str
    path: str
    values: tuple[Any, ...]

    @property
    def name(self) -> str:
        """The column name of the swept value in rows and tables."""
        return f"{self.document}.{self.path}"


def _child_key(node: Any, key: str) -> Any:
    """``key`` as it indexes ``node`` (a list takes an index: ``obstacles.0.radius_m``), or None."""
    if isinstance(node, Mapping):
        return key if key in node else None
    if isinstance(node, list) and key.isdigit() and int(key) < len(node):
        return int(key)
    return None


def _lookup(data: Any, path: str, document: str) -> Any:
    node = data
    for depth, key in enumerate(path.split(".")):
        index = _child_key(node, key)
        if index is None:
            where = ".".join(path.split(".")[:depth]) or "the top level"
            known = sorted(node) if isinstance(node, Mapping) else \
                f"indices 0..{len(node) - 1}" if isinstance(node, list) else "none (not a section)"
            raise ValueError(f"--set {path}: no key {key!r} at {where} of the {document}; keys there: {known}")
        node = node[index]
    return node


def _assign(data: dict[str, Any], path: str, value: Any) -> None:
    *parents, last = path.split(".")
    node: Any = data
    for key in parents:
        node = node[_child_key(node, key)]
    node[_child_key(node, last)] = value


def _check_kind(name: str, old: Any, new: Any) -> None:
    """A swept value must have the shape of the value it replaces (a number for a number, ...)."""
    def is_number(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool)
    if is_number(old) and not is_number(new):
        raise ValueError(f"--set {name}={new!r}: must be a number (the file has {old!r})")
    if isinstance(old, list) and (not isinstance(new, list) or len(new) != len(old)):
        raise ValueError(f"--set {name}={new!r}: must be a list of {len(old)} like {old!r}")
    if isinstance(old, Mapping):
        raise ValueError(f"--set {name}: is a section ({sorted(old)}); name one of its keys")


def parse_set(text: str, airframe_data: Mapping[str, Any], scenario_data: Mapping[str, Any]) -> Sweep:
    """One ``--set NAME=v1,v2,...``; NAME is a YAML path, optionally prefixed ``scenario.``/``airframe.``."""
    name, sep, values_text = text.partition("=")
    name = name.strip()
    if not sep or not name or not values_text.strip():
        raise ValueError(f"--set {text!r} must be NAME=v1,v2,... (NAME a YAML path such as disturbance.load_m_s2)")
    docs = {"scenario": scenario_data, "airframe": airframe_data}
    head, _, rest = name.partition(".")
    if head in docs and rest:
        document, path = head, rest
    else:
        owners = [d for d, data in docs.items() if head in data]
        if len(owners) != 1:
            hint = "in both documents: prefix it with scenario. or airframe." if owners else \
                f"in neither document; scenario keys: {sorted(scenario_data)}, airframe keys: {sorted(airframe_data)}"
            raise ValueError(f"--set {name}: {head!r} is {hint}")
        document, path = owners[0], name
    if (document, path) in _RESERVED:
        raise ValueError(f"--set {name}: not sweepable ({_RESERVED[(document, path)]})")
    old = _lookup(docs[document], path, document)
    values = []
    for item in split_values(values_text):
        try:
            value = yaml.safe_load(item) if item else None
        except yaml.YAMLError:
            raise ValueError(f"--set {name}: value {item!r} is not a number or a [list]") from None
        _check_kind(name, old, value)
        values.append(value)
    if len(set(json.dumps(v) for v in values)) != len(values):
        raise ValueError(f"--set {name}: the values {values} repeat one")
    return Sweep(document, path, tuple(values))


@dataclass(frozen=True)
class Combination:
    """One point of the ``--set`` grid: the documents with its values in place."""

    values: tuple[tuple[str, Any], ...]  # (sweep name, value) in --set order
    airframe_data: dict[str, Any] = field(compare=False)
    scenario_data: dict[str, Any] = field(compare=False)

    def label(self) -> str:
        return "".join(f"__{_SAFE_ID.sub('_', n)}={_SAFE_ID.sub('_', json.dumps(v, separators=(',', ':')))}"
                       for n, v in self.values)


def combinations(airframe_data: Mapping[str, Any], scenario_data: Mapping[str, Any],
                 sweeps: list[Sweep]) -> list[Combination]:
    """Every combination of the sweeps' values (the first ``--set`` varies slowest)."""
    names = [s.name for s in sweeps]
    if len(set(names)) != len(names):
        raise ValueError(f"--set names one key twice: {names}")
    combos = []
    for point in itertools.product(*(s.values for s in sweeps)):
        docs = {"airframe": copy.deepcopy(dict(airframe_data)), "scenario": copy.deepcopy(dict(scenario_data))}
        for sweep, value in zip(sweeps, point):
            _assign(docs[sweep.document], sweep.path, copy.deepcopy(value))
        combos.append(Combination(tuple(zip(names, point)), docs["airframe"], docs["scenario"]))
    return combos


@dataclass(frozen=True)
class Trial:
    """One run of a campaign: T_a, a ``--set`` combination and a seed."""

    actuator_time_constant_s: float
    combination: Combination
    seed: int

    @property
    def trial_id(self) -> str:
        return f"Ta_{self.actuator_time_constant_s:g}{self.combination.label()}__seed_{self.seed:05d}"

    def swept(self) -> dict[str, Any]:
        """The values that key this trial's row: T_a and every swept value."""
        return {"actuator_time_constant_s": self.actuator_time_constant_s, **dict(self.combination.values)}


def document_digest(data: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def manifest(arguments: Mapping[str, Any], airframe_data: Mapping[str, Any],
             scenario_data: Mapping[str, Any]) -> dict[str, Any]:
    """``DIR/campaign.json``: the arguments that define the results and the content of both documents."""
    return {"manifest_version": MANIFEST_VERSION, **arguments,
            "airframe_sha256": document_digest(airframe_data), "scenario_sha256": document_digest(scenario_data)}


def check_manifest(out_dir: Path, wanted: Mapping[str, Any]) -> bool:
    """True when ``out_dir`` holds this campaign already; ValueError naming every difference to another one."""
    path = out_dir / MANIFEST_FILE
    if not path.is_file():
        if any((out_dir / "trials").glob("*.json")):
            raise ValueError(f"--out {out_dir} holds trials but no {MANIFEST_FILE}: not a campaign this "
                             f"command can resume; use another --out")
        return False
    found = json.loads(path.read_text())
    found = json.loads(json.dumps(found))
    wanted = json.loads(json.dumps(wanted))  # the JSON round trip: tuples and lists compare alike
    diffs = [f"{k}: {found.get(k)!r} there, {wanted.get(k)!r} now" for k in sorted(set(found) | set(wanted))
             if found.get(k) != wanted.get(k)]
    if diffs:
        raise ValueError(f"--out {out_dir} holds a campaign with other arguments ({'; '.join(diffs)}); "
                         f"re-run with the same arguments to resume it, or use another --out")
    return True
