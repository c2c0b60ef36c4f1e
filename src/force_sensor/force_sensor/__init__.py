"""Driver node for the Honeywell FS1500NS force sensor behind an ADC (publishes
geometry_msgs/WrenchStamped)."""
