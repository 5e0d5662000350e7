"""``regsym sweep``: independent jobs on Dask, their folder and their table."""
