"""BOP format: reading and writing datasets, models and results (mm at this boundary only)."""
