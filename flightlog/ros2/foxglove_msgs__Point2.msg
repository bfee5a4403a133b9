# foxglove_msgs/msg/Point2 (ROS 2 foxglove_msgs 2.x): a point in 2D image coordinates, pixels
float64 x
float64 y
