cmake_minimum_required(VERSION 3.8)
project(mavts_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

set(msg_files
  "msg/FlightMode.msg"
  "msg/LoadState.msg"
  "msg/LoadReference.msg"
  "msg/VehicleSetpoint.msg"
  "msg/VehicleSetpointArray.msg"
  "msg/VehicleTelemetry.msg"
  "msg/VehicleTelemetryArray.msg"
  "msg/TubeRadii.msg"
  "msg/NominalTrajectory.msg"
  "msg/ConstraintMargin.msg"
  "msg/ControllerStatus.msg"
  "msg/LinkHealth.msg"
  "msg/LinkHealthArray.msg"
  "msg/CanFrame.msg"
)
set(srv_files
  "srv/SetMode.srv"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
