"""The modules ``scripts/mavts mutation`` mutates, and the ROS-free tests that cover each.

A file is named as mutmut sees it, by the inner package folder
(``mavts_controller/decision.py`` is ``REPO/mavts_controller/mavts_controller/decision.py``).
``functions`` narrows a large file to the functions that make the decision
the module stands for (``Class.method`` or ``function``); without it every
function of the file is mutated. A test is a file of ``test/`` or one test in it
(``file.py::name``): the metrics take the simulator's tests that judge a run,
not those that write figures or run the CLI (seconds per mutant). Only tests without the ``ros``, ``slow`` or
``vcan`` marker run (the command adds ``-m "not slow and not ros and not vcan"``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]


@dataclass(frozen=True)
class MutationTarget:
    """One module of the mutation run: the files mutated and the test files run against them."""

    name: str
    files: tuple[str, ...]
    tests: tuple[str, ...]
    functions: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.functions) - set(self.files))
        if unknown:
            raise ValueError(f"MutationTarget {self.name}: functions name files not in files: {unknown}")


_TABLE = (
    # name                   files mutated                                    tests (in test/)
    ("swarmlink_integrity", ("mavts_swarmlink/integrity.py",),
     ("test_swarmlink_integrity.py", "test_blind_spots_swarmlink.py")),
    ("swarmlink_framing", ("mavts_swarmlink/frames.py", "mavts_swarmlink/codec.py"),
     ("test_swarmlink_codec.py", "test_swarmlink_integrity.py", "test_blind_spots_framing.py")),
    ("swarmlink_endpoints", ("mavts_swarmlink/endpoint_base.py", "mavts_swarmlink/load_link.py",
                             "mavts_swarmlink/vehicle_endpoint.py"),
     ("test_swarmlink_endpoints.py", "test_swarmlink_integrity.py", "test_blind_spots_endpoints.py",
      "test_blind_spots_vehicle_endpoint.py", "test_failsafe_descent.py")),
    ("allocation", ("mavts_controller/allocation.py",),
     ("test_allocation.py", "test_blind_spots_allocation.py", "test_blind_spots_allocation_solver.py")),
    ("feedback", ("mavts_controller/feedback.py",), ("test_feedback.py", "test_blind_spots_feedback.py")),
    ("tube", ("mavts_controller/tube.py", "mavts_controller/wrench_set.py"),
     ("test_tube.py", "test_wrench_set.py", "test_blind_spots_tube.py", "test_blind_spots_wrench_set.py")),
    ("terminal", ("mavts_controller/mpc/terminal.py", "mavts_controller/terminal.py"),
     ("test_terminal.py", "test_blind_spots_terminal.py", "test_nmpc.py::test_saturation_projects_each_factor")),
    ("nmpc_acceptance", ("mavts_controller/mpc/nominal_mpc.py",),
     ("test_nmpc.py", "test_blind_spots_nmpc.py")),
    ("attitude", ("mavts_controller/attitude_control.py",), ("test_attitude_control.py", "test_blind_spots_attitude.py")),
    ("decision", ("mavts_controller/decision.py",), ("test_decision.py", "test_blind_spots_decision.py")),
    ("metrics", ("mavts_plant/study/metrics.py",),
     ("test_blind_spots_metrics.py", "test_blind_spots_metrics_tubes.py", *(f"test_simulator.py::{t}" for t in (
         "test_static_balance_metrics_are_exact", "test_disturbed_open_loop_is_not_stable_and_is_seeded",
         "test_attitude_tracking_metrics_measure_lemma_3", "test_baseline_crosses_the_paper_obstacle")))),
    ("campaign", ("mavts_plant/study/campaign_results.py", "mavts_plant/study/campaign.py"),
     ("test_campaign.py", "test_blind_spots_campaign.py")),
)
_FUNCTIONS = {
    # The endpoints' decisions: which frames are accepted and applied, when a vehicle falls back to the
    # failsafe and what it then commands (their frame builders are the framing module's).
    "swarmlink_endpoints": {
        "mavts_swarmlink/endpoint_base.py": ("receive_time_s", "EndpointBase.receive_all",
                                             "EndpointBase.poll_collected"),
        "mavts_swarmlink/load_link.py": ("LoadLink.handle", "LoadLink._checked_part", "LoadLink._apply",
                                         "LoadLink.update", "LoadLink.online"),
        "mavts_swarmlink/vehicle_endpoint.py": (
            "VehicleEndpoint.handle", "VehicleEndpoint._apply", "VehicleEndpoint._tick",
            "VehicleEndpoint._setpoint_part", "VehicleEndpoint._deliver", "VehicleEndpoint._estop",
            "VehicleEndpoint._command", "VehicleEndpoint._fresh", "VehicleEndpoint._streak_ok",
            "VehicleEndpoint.update", "VehicleEndpoint.output", "VehicleEndpoint._ramped",
            "VehicleEndpoint.failsafe_phase", "VehicleEndpoint.failsafe_setpoint", "VehicleEndpoint.load_online"),
    },
    "nmpc_acceptance": {"mavts_controller/mpc/nominal_mpc.py": (
        "NominalMpc.solve", "NominalMpc._candidate", "NominalMpc.check_admissible")},
    "campaign": {"mavts_plant/study/campaign_results.py": ("summarise", "_worst", "_total", "leaf"),
                 "mavts_plant/study/campaign.py": ("Campaign.rows", "_first_unstable")},
}

TARGETS: dict[str, MutationTarget] = {
    name: MutationTarget(name, files, tests, _FUNCTIONS.get(name, {})) for name, files, tests in _TABLE}
"""Module name -> target, in the order they run."""
