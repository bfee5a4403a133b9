# A compressed image.

# stamp: acquisition time of the image; frame_id: the optical frame of the camera.
std_msgs/Header header

# Image format: "jpeg" or "png".
string format

# The compressed image bytes.
uint8[] data
