"""The campaign runner: the stages in dependency order, incremental, locally or on a Dask cluster."""
