"""Simulated PILine stage, Hunt-Crossley membrane and FS1500NS force sensor (paper eq. 2) as a
pure core, and the membrane_sim node standing in for usm_driver and force_sensor."""
