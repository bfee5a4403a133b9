# ROS 2 interface package for the cbl flight-log messages. This directory is also the Rust crate
# `flightlog`; colcon builds it as the ament package `cbl_msgs` (`colcon build --paths flightlog`).
cmake_minimum_required(VERSION 3.8)
project(cbl_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CblEstimate.msg"
  "msg/ControlCommand.msg"
  "msg/StageTiming.msg"
  "msg/FlightEvent.msg"
  "msg/TruthState.msg"
  "msg/FlownCommand.msg"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_package()
