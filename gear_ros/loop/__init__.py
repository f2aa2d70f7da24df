"""ROS-free loop layer: step schedule, command queue, sensor/actuator/load chains."""
