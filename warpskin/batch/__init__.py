"""Batch baking over Dask: jobs from a TOML file, chunked, stitched with USD value clips."""
