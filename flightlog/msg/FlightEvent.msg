# Something that happened once during a flight, on /cbl/event.

uint8 TAKEOFF=1
uint8 LAND=2
uint8 CRASH=3
uint8 FRAME_DROPPED=4
uint8 END_OF_CORRIDOR=5
uint8 TIMEOUT=6
uint8 SOURCE_ENDED=7
uint8 INTERRUPTED=8
uint8 WARNING=9
uint8 LINK_LOST=10
uint8 LINK_RESTORED=11

# stamp: when the event happened, on the flight clock.
std_msgs/Header header

# One of the kind constants above.
uint8 kind

# The camera frame the event belongs to, when has_frame_seq is true.
bool has_frame_seq
uint64 frame_seq

# Free text for people: why, where, how much. May be empty.
string detail
