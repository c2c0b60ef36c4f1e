"""Shared pure-Python pieces of the ear-surgery force-control graph: SI/paper unit conversion,
scalar-or-batch array operations, ROS 2 parameter-file loading."""
