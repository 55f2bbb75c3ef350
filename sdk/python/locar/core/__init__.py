"""The numeric core: models, resampling and filters. Imports numpy and numba only (checked by
import-linter); no I/O, no protobuf, no logging configuration."""
