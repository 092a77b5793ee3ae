"""Learning: networks, adapters, SAC (issue 6)."""
