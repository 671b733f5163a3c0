"""The analyses beyond the model: statistics and verdicts, ablations, sweeps, dark pairs, tables and figures."""
