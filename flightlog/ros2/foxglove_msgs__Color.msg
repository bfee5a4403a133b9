# foxglove_msgs/msg/Color (ROS 2 foxglove_msgs 2.x): red, green, blue, alpha in [0, 1]
float64 r
float64 g
float64 b
float64 a
