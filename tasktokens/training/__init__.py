"""Training loops the examples and the CLI call."""
