# The decision Algorithm 1 took for one processed frame, and the setpoints sent to the vehicle.
# One message per decision on /cbl/command.

# Actions of Algorithm 1 (plus HOVER: no usable estimate yet, hold position).
uint8 HOVER=0
uint8 FORWARD=1
uint8 YAW_LEFT=2
uint8 YAW_RIGHT=3
uint8 ROLL_LEFT=4
uint8 ROLL_RIGHT=5
uint8 LAND=6

# stamp: time the decision was taken, on the flight clock.
std_msgs/Header header

# Sequence number of the camera frame the decision was taken on.
uint64 frame_seq

# One of the action constants above.
uint8 action

# Setpoints in [-1, 1], as ROS cmd_vel for the AR.Drone:
# pitch + forward, roll + left, yaw + counter-clockwise (to the left, seen from above).
float32 pitch
float32 roll
float32 yaw

# How long theta had been continuously out of bounds when the decision was taken, seconds
# (the land timer of Algorithm 1; 0 while theta is in bounds).
float64 out_of_bounds_s
