"""The Foxglove layout of the MAVTS view, built with the SDK's layout types.

``python -m mavts_plant.study.viz_layout [FILE]`` writes it (default ``docs/foxglove_layout.json``,
the file in the repository; a test checks that file is what this module builds). One layout
serves the live view of ``sim --viz`` and ``hil --viz`` and the MCAP files of ``sim --mcap``:
the 3D scene (display frame ``world``, z up, a 1 m grid) beside six plots (position error
against the tube, tilt against its band, joint angles against the limit, thrust per vehicle
against T_m, NMPC solve time and fallbacks, link health and failsafes).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from mavts_plant.study.scene import VIEW_FRAME
from mavts_plant.study.viz_sink import PLOT_TOPIC_PREFIX, SCENE_TOPIC, import_foxglove

LAYOUT_FILE = Path(__file__).resolve().parents[3] / "docs" / "foxglove_layout.json"
VEHICLES_PLOTTED = 6  # series per vehicle for the largest airframe (paper_6quad); missing ones stay empty
# (title, [(field path, label)]) per plot; paths are relative to the plot's channel.
PLOTS = (
    ("position_error", "position error [m]", [("error_goal_m", "|p0 - p0d|"), ("error_nominal_m", "|p0 - p_bar|"),
                                              ("tube_position_m", "position tube")]),
    ("tilt", "tilt e3'R0e3 against the band", [("tilt_cos", "e3'R0e3"), ("band_min_cos", "band a"),
                                               ("band_max_cos", "band b")]),
    ("joints", "joint angles [deg]", [(f"angle_deg[{i}]", f"joint {i + 1}") for i in range(VEHICLES_PLOTTED)]
     + [("limit_deg", "limit acos(L_c)")]),
    ("thrust", "thrust [N]", [(f"thrust_N[{i}]", f"T_{i + 1}") for i in range(VEHICLES_PLOTTED)]
     + [("max_thrust_N", "T_m")]),
    ("solver", "NMPC solve [ms] and fallback", [("solve_time_ms", "solve time"), ("fallback_code", "fallback"),
                                                ("failures", "failures")]),
    ("link", "link health and failsafes", [("vehicles_online", "vehicles online"),
                                           ("failsafes_active", "failsafes"), ("setpoint_age_s", "setpoint age [s]")]),
)


def build_layout() -> str:
    """The layout as Foxglove's JSON text."""
    import_foxglove()
    import foxglove.layouts as fl

    three_d = fl.ThreeDeePanel(title="MAVTS scene (world: z up = -z of {E})", config=fl.ThreeDeeConfig(
        follow_tf=VIEW_FRAME, follow_mode="follow-none",
        topics={SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id=VIEW_FRAME, size=10, divisions=10)}))
    plots = [fl.SplitItem(content=fl.PlotPanel(title=title, config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"{PLOT_TOPIC_PREFIX}{channel}.{path}", label=label, enabled=True,
                      timestamp_method="receiveTime") for path, label in series])))
        for channel, title, series in PLOTS]
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=plots))]))
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"  # one field a line: diffable


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else LAYOUT_FILE
    path.write_text(build_layout())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
