"""Training loops the examples and the CLI call."""


def require_at_least(config, names: tuple[str, ...], minimum: int = 1) -> None:
    """Refuse a config whose named fields are below `minimum`, naming the field."""
    for name in names:
        if getattr(config, name) < minimum:
            raise ValueError(f"{type(config).__name__}.{name} must be >= {minimum}, got {getattr(config, name)}")
