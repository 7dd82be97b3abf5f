"""The world process: obstacles, the lockstep clock, the collision judge, joins, respawns."""
