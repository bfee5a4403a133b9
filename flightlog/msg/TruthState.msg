# Exact state of the simulated vehicle when a frame was captured, on /sim/truth.
# Corridor frame (REP-103): x forward along the CBL from the corridor start, y to the left, z up.

# stamp: capture time of the frame on the flight clock; frame_id: "corridor".
std_msgs/Header header

# Sequence number of the camera frame this state belongs to.
uint64 frame_seq

# Camera position in the corridor frame, metres. y_m > 0: left of the CBL.
float64 x_m
float64 y_m
float64 z_m

# Heading, radians; > 0: turned counter-clockwise (to the left) seen from above.
float64 yaw_rad

# Velocity in the corridor frame, m/s, and yaw rate, rad/s.
float64 vx_mps
float64 vy_mps
float64 yaw_rate_radps

# Corridor geometry at this x.
float64 corridor_width_m
float64 corridor_length_m

# Exact labels for this pose (see CblEstimate): theta in radians and d, NaN when undefined.
float64 angle_rad
float64 distance
