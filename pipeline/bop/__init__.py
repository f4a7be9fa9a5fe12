"""BOP format: reading, writing and checking datasets (:mod:`.validate`), models and results
(mm at this boundary only)."""
