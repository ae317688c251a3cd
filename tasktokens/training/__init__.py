"""Training loops the examples and the CLI call."""


def require_positive(config, names: tuple[str, ...]) -> None:
    """Refuse a config whose named fields are not >= 1, naming the field."""
    for name in names:
        if getattr(config, name) < 1:
            raise ValueError(f"{type(config).__name__}.{name} must be >= 1, got {getattr(config, name)}")
