"""Ground floor shared by every layer: the pytree dataclass, value checks, and
(from the config kit) the one error type for user input."""
