"""The truncation detector: d_C from PSDs before and after, verdicts, Gamma by Eq. 12."""
