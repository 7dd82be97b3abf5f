"""One robot as one process: senses through cell keys, runs the controller, moves."""
