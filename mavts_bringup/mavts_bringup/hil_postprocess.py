"""Metrics and plots of a HIL run directory recorded without ``scripts/mavts hil`` (e.g. by ``ros2 launch``).

``python -m mavts_bringup.hil_postprocess RUN_DIR --config ... --scenario ... --seed ... [--plots]`` writes
``RUN_DIR/metrics.json`` (and ``hil_*.png``) from the bag ``recording/`` and ``can.log``, as ``scripts/mavts hil``
does at the end of a run.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mavts_controller.airframe import load_airframe
from mavts_plant.scenario import load_scenario

from mavts_bringup.bag import METADATA_FILE
from mavts_bringup.hil_graph import RECORDING_DIR
from mavts_bringup.hil_metrics import compute_hil_metrics, format_summary, read_can_log, read_recording, targets_for
from mavts_bringup.hil_plots import write_hil_figures


def main(argv: list[str] | None = None) -> int:
    """Metrics (and plots) of a run directory recorded without ``scripts/mavts hil`` (e.g. ``ros2 launch``)."""
    parser = argparse.ArgumentParser(prog="python -m mavts_bringup.hil_postprocess", description=main.__doc__)
    parser.add_argument("run_dir", type=Path, help="directory with the bag recording/ (and can.log)")
    parser.add_argument("--config", default="prototype_3quad")
    parser.add_argument("--scenario", default="hil_demo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--namespace", default="/mavts")
    parser.add_argument("--plots", action="store_true")
    args = parser.parse_args(argv)
    try:
        airframe = load_airframe(args.config)
        realised = load_scenario(args.scenario).realise(args.seed)
        if not (args.run_dir / RECORDING_DIR / METADATA_FILE).is_file():
            raise ValueError(f"{args.run_dir / RECORDING_DIR / METADATA_FILE} does not exist")
    except ValueError as error:
        print(f"hil_postprocess: error: {error}", file=sys.stderr)
        return 2
    series = read_recording(args.run_dir / RECORDING_DIR, args.namespace)
    can_log = args.run_dir / "can.log"
    targets = targets_for(airframe, realised)
    metrics = {"seed": args.seed, "config": args.config, "scenario": realised.scenario.name,
               "can": "unknown", "domain_id": None, "namespace": args.namespace, "outcome": "post_processed",
               "operator_exit_code": None,
               **compute_hil_metrics(series, read_can_log(can_log) if can_log.is_file() else None, targets),
               "processes": {}, "max_node_cpu_percent": None}
    if args.plots:
        metrics["figures"] = [p.name for p in write_hil_figures(series, targets, args.run_dir)]
    tmp = args.run_dir / ".metrics.json.tmp"
    tmp.write_text(json.dumps(metrics, indent=2) + "\n")
    tmp.replace(args.run_dir / "metrics.json")  # atomic: never a half-written result
    print(format_summary(metrics))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
