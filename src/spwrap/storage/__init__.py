"""A run directory on disk: run.db (store), the hashed archive of versions, the writer lock."""
