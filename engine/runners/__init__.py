"""What runs the tests: in this process, in a process pool, on a Dask cluster."""
