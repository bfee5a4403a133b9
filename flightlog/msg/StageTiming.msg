# When each stage of the flight loop finished for one processed frame.
# One message per processed frame on /cbl/timing.
# All *_ns stamps are on the flight clock (nanoseconds, the same clock as every header.stamp);
# -1 means the stage did not run for this frame.
# measured_*_ns are compute durations measured on the host's monotonic clock; -1 when not measured
# (virtual-time flights may leave them out so the file stays deterministic).

# stamp: time the command was sent.
std_msgs/Header header

# Sequence number of the camera frame.
uint64 frame_seq

int64 capture_ns
int64 receive_ns
int64 decode_done_ns
int64 preprocess_done_ns
int64 angle_done_ns
int64 distance_done_ns
int64 decided_ns
int64 sent_ns

int64 measured_decode_ns
int64 measured_preprocess_ns
int64 measured_angle_ns
int64 measured_distance_ns
int64 measured_control_ns
