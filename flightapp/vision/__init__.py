"""Camera sources and the boat detector."""
