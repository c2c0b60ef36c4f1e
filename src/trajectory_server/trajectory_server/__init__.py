"""Desired contact-force profiles (S-curve eqs. 51-52, raised-cosine sine eq. 53, step, ramp,
hold, CSV, sequence) as a pure core, and the trajectory_server node."""
