"""Per-node sample clock recovery: counters and reception stamps -> sampling instants."""
