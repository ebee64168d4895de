"""What runs the queued designs: a backend (the local worker pool or a Dask cluster) and the worker."""
