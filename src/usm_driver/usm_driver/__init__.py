"""Driver node for the PI C-867 controller and PILine M-663 ultrasonic motor stage (publishes
sensor_msgs/JointState, takes voltage commands)."""
