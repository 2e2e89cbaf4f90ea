# Flight mode of the MAVTS, as the Decision node's state machine knows it.
uint8 IDLE=0      # on the ground, disarmed: no thrust
uint8 TAKEOFF=1   # climbing to the take-off pose
uint8 FLIGHT=2    # tracking the operator's goal with the tube-MPC
uint8 HOLD=3      # holding the pose where HOLD was entered
uint8 LANDING=4   # descending to the ground pose, then IDLE

uint8 mode        # one of the constants above
