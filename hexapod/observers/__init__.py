"""Observer block: metrics and run outputs (timeseries, recordings)."""
