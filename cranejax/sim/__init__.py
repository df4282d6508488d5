"""Simulation: scenarios, the integrators, the sampled-data rollout with failure
masking (``rollout``), fusion barriers and batch sharding."""
