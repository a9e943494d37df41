"""Synthetic scenes with exact truth: particle fields, KAT experiments, RICM contacts."""
