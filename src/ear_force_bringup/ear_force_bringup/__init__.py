"""Start the force-control graph, run an experiment to its end, shut down cleanly."""
