# Telemetry of all vehicles at one instant. frame_id of header: {E}.
std_msgs/Header header
VehicleTelemetry[] vehicles      # ordered by vehicle_id
