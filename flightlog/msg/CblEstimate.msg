# What the two CBL regression networks said about one processed camera frame.
# One message per processed frame on /cbl/estimate; joins the other topics on frame_seq.

# stamp: capture time of the frame on the flight clock; frame_id: the camera frame.
std_msgs/Header header

# Sequence number of the camera frame this estimate was computed from.
uint64 frame_seq

# Angle theta of the central bisector line (CBL) with the bottom image edge, radians, in (0, pi).
# pi/2 when the UAV is on the CBL, acute when it is left of it, obtuse when right of it.
# NaN when the angle model gave no finite answer.
float64 angle_rad

# True when the distance model ran on this frame (by default only when theta is close to pi/2).
bool distance_evaluated

# Normalised horizontal image position d of the CBL's vanishing point, u / image width, in [0, 1].
# 0.5 when the UAV points along the corridor, below 0.5 when it is turned to the right.
# NaN when distance_evaluated is false.
float64 distance
