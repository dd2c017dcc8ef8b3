"""The material- and property-conditioned graph dynamics model: steps, graphs, network, training, rollout."""
