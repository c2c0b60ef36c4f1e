"""Record the force-control graph to rosbag2 bags with MCAP storage."""
