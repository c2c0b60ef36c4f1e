"""Safety layer: limits, watchdogs, force-limit trip with retract, e-stop (pure core + supervisor node)."""
