# foxglove_msgs/msg/ImageAnnotations (ROS 2 foxglove_msgs 2.x): shapes and text drawn over an
# image, each matched to the image by its timestamp
foxglove_msgs/CircleAnnotation[] circles
foxglove_msgs/PointsAnnotation[] points
foxglove_msgs/TextAnnotation[] texts
