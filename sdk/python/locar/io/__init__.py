"""File formats: recordings (CSV directories), protobuf logs, TUM trajectories."""
