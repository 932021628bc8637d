"""The Chen-Guo design: the observer (Theorem 1), the composite law (Theorem 3), the derivation
that holds them, and the sampled-time updates."""
