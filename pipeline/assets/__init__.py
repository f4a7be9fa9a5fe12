"""Asset ingestion: loading, canonical frames, symmetry proposals, the catalog."""
