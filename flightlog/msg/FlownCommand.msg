# A command the vehicle really flew, taken off its command topics by a shadow flight
# (`cbl fly --source ros2:... --shadow`): the navigator that flew was not this one, whose own
# decisions are on /cbl/command. One message per command received, on /cbl/flown_command.

# stamp: when the command arrived, on the flight clock.
std_msgs/Header header

# The last camera frame received before the command arrived (0 before the first).
uint64 frame_seq

# True for a land (std_msgs/Empty on the land topic); twist is then all zero.
bool land

# The velocity command as received on the command topic, ardrone_autonomy's meaning:
# linear.x pitch forward, linear.y roll left, angular.z yaw left, each in [-1, 1]; all zero hovers.
geometry_msgs/Twist twist
