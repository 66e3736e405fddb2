"""Results on disk: the run directory, typed records and schema, its lock, frame results, the export."""
