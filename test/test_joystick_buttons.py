"""Joystick buttons: presses (not holds) become mode requests; emergency stop lands and latches until IDLE.

The core (mavts_controller.joystick_buttons) directly, then the decision node
fed by ``ros2 topic pub --once /t/joy sensor_msgs/msg/Joy ...`` (the fallback
CLI as a process) with a load state published by the test.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from mavts_controller.decision import FlightMode
from mavts_controller.joystick_buttons import ButtonMap, JoystickButtons


def buttons(*pressed: int, count: int = 11) -> list[int]:
    return [1 if k in pressed else 0 for k in range(count)]


def test_a_press_acts_once_and_a_held_button_does_not_repeat() -> None:
    joystick = JoystickButtons()
    assert joystick.pressed(buttons(0)) == ["takeoff"]
    assert joystick.pressed(buttons(0)) == []           # still held
    assert joystick.pressed(buttons()) == []            # released
    assert joystick.pressed(buttons(0)) == ["takeoff"]  # pressed again
    assert joystick.pressed(buttons(1, 2, 6)) == ["emergency_stop", "land", "hold"]  # emergency stop first
    assert joystick.pressed(buttons(count=3)) == []     # a shorter array: the missing buttons are released
    assert joystick.pressed([]) == []


def test_emergency_stop_lands_and_latches_take_off_and_hold_until_idle() -> None:
    joystick = JoystickButtons()
    assert joystick.request("takeoff", FlightMode.IDLE) == (FlightMode.TAKEOFF, "takeoff")
    target, reason = joystick.request("emergency_stop", FlightMode.FLIGHT)
    assert target == FlightMode.LANDING and "emergency" in reason and joystick.emergency_latched
    for action in ("hold", "takeoff"):
        target, reason = joystick.request(action, FlightMode.LANDING)
        assert target is None and "latched until the load is on the ground" in reason
    assert joystick.request("land", FlightMode.LANDING) == (FlightMode.LANDING, "land")
    assert joystick.request("takeoff", FlightMode.IDLE) == (FlightMode.TAKEOFF, "takeoff")  # landed: released
    assert not joystick.emergency_latched
    assert joystick.request("emergency_stop", FlightMode.IDLE)[0] is None


@pytest.mark.parametrize("mapping, message", [
    ({"takeoff": 1}, "button 1 is mapped twice: land and takeoff"),
    ({"hold": -2}, "hold must be an index >= 0 or -1"),
    ({"land": 1.5}, "land must be an index"),
])
def test_bad_button_maps_are_refused_by_name(mapping: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ButtonMap(**mapping)


def test_unmapped_buttons_do_nothing() -> None:
    joystick = JoystickButtons(ButtonMap(takeoff=-1, hold=-1))
    assert joystick.pressed(buttons(0, 2)) == []


@pytest.mark.ros
@pytest.mark.slow  # a decision node flown through take-off, hold and stop: ~6 s
def test_decision_node_takes_off_holds_and_stops_from_joy_buttons(ros_env: dict[str, str], tmp_path: Path) -> None:
    from ros_harness import node_under_test, spin_until
    from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS
    from std_msgs.msg import String
    from test_decision_node import load_state
    from test_ros2_fallback import ros2, with_fallback

    from mavts_msgs.msg import LoadReference

    env = with_fallback(ros_env)
    with node_under_test(env, tmp_path, "mavts_controller", "decision", "/t") as (process, log, node, executor):
        modes: list[int] = []
        events: list[str] = []
        node.create_subscription(LoadReference, "/t/reference", lambda m: modes.append(m.mode.mode), COMMAND_QOS)
        node.create_subscription(String, "/t/decision/events", lambda m: events.append(m.data), DIAGNOSTIC_QOS)
        state_pub = node.create_publisher(type(load_state(0.0)), "/t/load/state", CONTROL_QOS)
        height_z_m = [10.0]  # resting on the ground (z down); 1 m up once it took off, short of the 2 m pose
        node.create_timer(0.05, lambda: state_pub.publish(load_state(height_z_m[0])))
        assert spin_until(executor, lambda: bool(modes), 30.0), log.read_text()

        def press(*indices: int) -> None:
            values = f"{{axes: [0.0, 0.0, 0.0, 0.0, 0.0], buttons: {buttons(*indices)}}}"
            result = ros2(env, "topic", "pub", "--once", "/t/joy", "sensor_msgs/msg/Joy", values)
            assert result.returncode == 0, result.stderr

        def event(text: str) -> bool:
            return spin_until(executor, lambda: any(text in e for e in events), 20.0)

        press(0)
        assert event("joy takeoff: accepted: IDLE -> TAKEOFF"), events
        assert spin_until(executor, lambda: modes[-1] == FlightMode.TAKEOFF, 10.0)
        height_z_m[0] = 9.0
        press(2)
        assert event("joy hold: accepted: TAKEOFF -> HOLD"), events
        press(6)
        assert event("joy emergency_stop: accepted: emergency stop: landing now: HOLD -> LANDING"), events
        assert spin_until(executor, lambda: modes[-1] == FlightMode.LANDING, 10.0)
        press(2)
        assert event("joy hold: REFUSED: hold refused: emergency stop latched"), events
        spin_until(executor, lambda: False, 0.5)
        assert modes[-1] == FlightMode.LANDING, "a stray hold must not cancel the emergency landing"
