"""A campaign's results: rows of ``summary.json``, the per-trial table ``trials.parquet``, the printed table.

Row handling is generic over the metric keys: ``trials.parquet`` has a column for every
scalar leaf of every trial's metrics (nested keys joined by ``.``), so a metric added to
:mod:`mavts_plant.study.metrics` appears there without a change here; a summary column
is one line of :data:`SUMMARY_COLUMNS`.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

TRIALS_TABLE = "trials.parquet"
_MARGINS = ("load_tilt", "joint_range", "thrust", "angular_rate")
_TRACKING = ("delta_R_p99", "delta_R_max", "force_error_window_max_N", "torque_error_window_max_Nm",
             "delta_R_equivalent_force", "delta_R_equivalent_torque")


def _worst(values: list, fn: Callable) -> float | None:
    vals = [v for v in values if v is not None and np.isfinite(v)]
    return float(fn(vals)) if vals else None


def _total(values: list) -> int:
    return int(sum(v for v in values if v is not None))


def leaf(metrics: dict[str, Any], path: str) -> Any:
    """The value at a dotted ``path`` of a metrics dictionary (None where a key is missing or null)."""
    node: Any = metrics
    for key in path.split("."):
        if not isinstance(node, dict):
            return None
        node = node.get(key)
    return node


# Per-trial tube and input-set figures (dotted = nested) a row keeps as ``worst_<key>`` (max over the
# trials) and ``p99_<key>`` (99th percentile over the trials), under those flat names.
TUBE_KEYS = ("max_tube_excursion_ratio", "max_attitude_tube_excursion_ratio", "max_velocity_tube_excursion_ratio",
             "max_angular_velocity_tube_excursion_ratio", "wrench_outside_admissible_fraction",
             "max_wrench_outside_admissible.force_N", "max_wrench_outside_admissible.torque_Nm")
WRENCH_FORCE, WRENCH_TORQUE = (f"worst_max_wrench_outside_admissible.{k}" for k in ("force_N", "torque_Nm"))

# (row key, dotted metric path, reduction over the trials that ran without error)
SUMMARY_COLUMNS: tuple[tuple[str, str, Callable[[list], Any]], ...] = (
    ("worst_min_obstacle_clearance_m", "min_obstacle_clearance_m", lambda v: _worst(v, min)),
    ("worst_final_position_error_m", "final_position_error_m", lambda v: _worst(v, max)),
    ("worst_final_attitude_error_rad", "final_attitude_error_rad", lambda v: _worst(v, max)),
    ("worst_position_overshoot_m", "position_overshoot_m", lambda v: _worst(v, max)),
    *((f"worst_margins.{name}", f"constraints.{name}.min_margin", lambda v: _worst(v, min)) for name in _MARGINS),
    ("mpc_median_solve_ms", "mpc.median_solve_ms", lambda v: _worst(v, np.median)),
    ("mpc_worst_p99_solve_ms", "mpc.p99_solve_ms", lambda v: _worst(v, max)),
    ("mpc_worst_max_solve_ms", "mpc.max_solve_ms", lambda v: _worst(v, max)),
    ("mpc_failures", "mpc.failures", _total),
    ("mpc_fallbacks", "mpc.fallbacks", _total),
    *((f"attitude_tracking.worst_{k}", f"attitude_tracking.{k}", lambda v: _worst(v, max)) for k in _TRACKING),
)


def _put(row: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node = row
    for key in parents:
        node = node.setdefault(key, {})
    node[last] = value


def summarise(key: dict[str, Any] | float, trials: list[dict[str, Any]]) -> dict[str, Any]:
    """One row of ``summary.json`` over ``trials``; ``key`` holds T_a and every swept value of the row."""
    key = {"actuator_time_constant_s": key} if not isinstance(key, dict) else key
    ok = [m for m in trials if "error" not in m]
    row: dict[str, Any] = {
        **key,
        "trials": len(trials),
        "stable": int(sum(bool(m.get("stable")) for m in trials)),
        "constraints_fulfilled": int(sum(bool(m.get("constraints_fulfilled")) for m in trials)),
        "stable_and_fulfilled": int(sum(bool(m.get("stable")) and bool(m.get("constraints_fulfilled"))
                                        for m in trials)),
        "errors": int(len(trials) - len(ok)),
    }
    for name, path, reduce in SUMMARY_COLUMNS:
        _put(row, name, reduce([leaf(m, path) for m in ok]))
    for key in TUBE_KEYS:
        values = [leaf(m, key) for m in ok]
        row[f"worst_{key}"] = _worst(values, max)
        row[f"p99_{key}"] = _worst(values, lambda v: np.percentile(v, 99))
    row["unstable_seeds"] = sorted(int(m["seed"]) for m in trials if not m.get("stable"))
    tracked = [m["attitude_tracking"] for m in ok if m.get("attitude_tracking")]
    if tracked:
        row["attitude_tracking"]["delta_R_configured"] = tracked[0].get("delta_R_configured")
    else:
        row["attitude_tracking"] = None
    return row


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Every scalar leaf (number, bool, string, null) of nested dictionaries, keys joined by ``.``; lists skipped."""
    flat: dict[str, Any] = {}
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(flatten(v, name + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            flat[name] = v
    return flat


def write_trials_table(path: Path, records: list[dict[str, Any]]) -> None:
    """``records`` (flat dictionaries, one per trial) as a Parquet table, written atomically.

    A column that mixes integers and floats is stored as float; one that mixes other types
    (a number in one trial, text in another) as text, so no trial's row is dropped.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    names: list[str] = []
    for record in records:
        names += [n for n in record if n not in names]
    columns = {}
    for name in names:
        values = [r.get(name) for r in records]
        kinds = {type(v) for v in values if v is not None}
        if kinds == {int, float}:
            values = [None if v is None else float(v) for v in values]
        elif len(kinds) > 1:
            values = [None if v is None else str(v) for v in values]
        columns[name] = pa.array(values)
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(pa.table(columns), tmp)
    os.replace(tmp, path)


def format_table(rows: list[dict[str, Any]], swept: tuple[str, ...] = ()) -> str:
    """The printed table: one line per row, the swept values (``row["set"][name]``) first."""
    def f(x, fmt):
        return "n/a" if x is None else format(x, fmt)
    widths = [max(len(n), 8) for n in swept]
    head = (" ".join(f"{n:>{w}}" for n, w in zip(swept, widths)) + (" " if swept else "")
            + f"{'T_a [s]':>8} {'trials':>6} {'stable':>6} {'constr.':>7} {'clear. [m]':>10} {'tube':>6} "
              f"{'|p-pd| [m]':>10} {'|e_R| [rad]':>11} {'MPC med/p99/max [ms]':>22} {'Delta_R p99':>11} "
              f"{'att.':>5} {'vel.':>5} {'rate':>5} {'u out':>6} {'u out F/tau [N, N m]':>20}")
    lines = [head, "-" * len(head)]
    for r in rows:
        mpc = f"{f(r['mpc_median_solve_ms'], '.1f')}/{f(r['mpc_worst_p99_solve_ms'], '.1f')}/" \
              f"{f(r['mpc_worst_max_solve_ms'], '.1f')}"
        keys = " ".join(f"{str((r.get('set') or {}).get(n)):>{w}}" for n, w in zip(swept, widths)) \
            + (" " if swept else "")
        lines.append(f"{keys}{r['actuator_time_constant_s']:>8.3f} {r['trials']:>6} {r['stable']:>6} "
                     f"{r['constraints_fulfilled']:>7} {f(r['worst_min_obstacle_clearance_m'], '10.3f'):>10} "
                     f"{f(r['worst_max_tube_excursion_ratio'], '6.2f'):>6} "
                     f"{f(r['worst_final_position_error_m'], '10.3f'):>10} "
                     f"{f(r['worst_final_attitude_error_rad'], '11.3f'):>11} {mpc:>22} "
                     f"{f((r.get('attitude_tracking') or {}).get('worst_delta_R_p99'), '11.3f'):>11} "
                     f"{f(r.get('worst_max_attitude_tube_excursion_ratio'), '5.2f'):>5} "
                     f"{f(r.get('worst_max_velocity_tube_excursion_ratio'), '5.2f'):>5} "
                     f"{f(r.get('worst_max_angular_velocity_tube_excursion_ratio'), '5.2f'):>5} "
                     f"{f(r.get('worst_wrench_outside_admissible_fraction'), '6.3f'):>6} "
                     f"{f(r.get(WRENCH_FORCE), '.2f') + '/' + f(r.get(WRENCH_TORQUE), '.2f'):>20}")
    return "\n".join(lines)
