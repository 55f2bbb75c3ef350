"""Range-model config fragments fitted on real data (see docs/estimator.md); package data."""
