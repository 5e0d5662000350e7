"""Classical solvers of the regulator equations, each a Solution producer (one file each)."""
