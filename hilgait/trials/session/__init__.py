"""A session: one settings schema, the crash-safe journal, the resumable evolution loop."""
